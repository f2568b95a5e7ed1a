"""The shape of the code: layers that point down, no cycles, small modules, a README for users.

The import contracts live in ``pyproject.toml`` (``[tool.importlinter]``) and are checked by
``lint-imports``; the second test shows that they would catch a cycle or an upward import.
"""

from __future__ import annotations

import ast
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("linn_bench", "tasks", "baselines")
LINT = Path(sys.executable).with_name("lint-imports")
#: Function-local imports of the project's own modules that defer a heavy dependency on purpose.
DEFERRED = {("linn_bench/cli.py", "linn_bench.viewer")}  # Rerun, about 0.4 s to import, only for replay
MAX_LINES = 500


def _modules():
    for package in PACKAGES:
        yield from sorted((ROOT / package).rglob("*.py"))


def _lint(cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(LINT), "--no-cache"], cwd=cwd, capture_output=True, text=True, timeout=300,
                          env={"PATH": "/usr/bin:/bin", "PYTHONPATH": str(cwd)})


def test_the_import_contracts_hold():
    proc = _lint(ROOT)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "Layers point down KEPT" in proc.stdout
    assert "No import cycle between sibling modules or packages KEPT" in proc.stdout


@pytest.mark.parametrize("where, line", [
    ("linn_bench/core/errors.py", "import linn_bench.cli  # an upward import\n"),
    ("linn_bench/sim/runner.py", "from linn_bench.training import train  # the loop reaching up into training\n"),
    ("linn_bench/core/text.py", "from linn_bench.core import checks  # with the one below: a cycle\n"),
])
def test_the_contracts_would_catch_an_upward_import_or_a_cycle(tmp_path, where, line):
    for package in PACKAGES:
        shutil.copytree(ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__", "*.npz"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / where
    target.write_text(line + target.read_text())
    if where.endswith("text.py"):
        checks = tmp_path / "linn_bench/core/checks.py"
        checks.write_text("from linn_bench.core import text  # noqa: F401\n" + checks.read_text())
    proc = _lint(tmp_path)
    assert proc.returncode != 0 and "BROKEN" in proc.stdout, proc.stdout[-2000:]


def test_no_module_is_over_the_size_limit():
    long = {str(p.relative_to(ROOT)): n for p in _modules() if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines: {long}"


def test_the_project_imports_its_own_modules_at_module_level():
    local = []
    for path in _modules():
        rel = str(path.relative_to(ROOT))
        for fn in ast.walk(ast.parse(path.read_text())):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            for node in ast.walk(fn):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0:
                    names = [node.module or ""]
                else:
                    continue
                for name in names:
                    if name.split(".")[0] in PACKAGES and (rel, name) not in DEFERRED:
                        local.append(f"{rel}:{node.lineno} {name}")
    assert not local, "function-local imports of the project's own modules:\n" + "\n".join(local)


def test_the_readme_is_short_and_nothing_a_user_reads_points_outside_the_repository():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 150
    pages = [ROOT / "README.md", ROOT / "CHANGELOG.md", *sorted((ROOT / "docs").glob("*.md"))]
    for page in pages:
        text = page.read_text()
        assert "DESIGN.md" not in text and "../shared" not in text, page
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
            if "://" in target or target.startswith("mailto:"):
                continue
            assert (page.parent / target).exists(), f"{page.relative_to(ROOT)} links to a missing {target}"


@pytest.mark.slow
def test_the_api_example_runs(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "examples" / "api_example.py"), str(tmp_path)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = proc.stdout
    assert "pd: ok" in out and "oracle: ok" in out and "linn: ok" in out
    assert "linn episode: 300 samples of q" in out  # 3 s at the 10 ms control period
    rows = [line.split() for line in out.splitlines() if line.strip().startswith("two_joint ")]
    assert sorted(r[1] for r in rows) == ["linn", "oracle", "pd"]
    rmse = {r[1]: float(r[3]) for r in rows}
    assert rmse["oracle"] < rmse["linn"] < rmse["pd"]  # the bounds bracket the learned controller


def _graph() -> dict[str, set[str]]:
    """Every import of the project's modules, a ``from pkg import x`` counted as importing ``pkg`` too
    (it runs ``pkg/__init__.py``), with imports inside functions."""
    mods = {}
    for path in _modules():
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        mods[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path

    def owner(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph = {m: set() for m in mods}
    for m, path in mods.items():
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                targets = [node.module, *(f"{node.module}.{a.name}" for a in node.names)]
            else:
                continue
            graph[m] |= {t for t in map(owner, targets) if t and t != m}
    return graph


def test_no_import_cycle_even_through_a_package_init():
    graph, index, low, stack, on, cycles = _graph(), {}, {}, [], set(), []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                cycles.append(sorted(group))

    sys.setrecursionlimit(10_000)
    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, cycles
