"""A sweep's spec: the TOML that names its tasks, methods, seeds, overrides and grid, read and checked.

A spec (TOML; a file or a built-in name from ``linn_bench/sweeps/``)::

    name = "tiny"
    tasks = ["two_joint"]
    methods = ["pd", "oracle", "linn"]
    seeds = [0, 1]
    [set]                        # applied to every job
    "episode.duration" = 5.0
    [grid]                       # the product of these
    "plant.payload_kg" = [0.0, 0.5]

``grid`` may also be an array of tables (``[[grid]]``): the jobs are then the union of each table's
product (one axis at a time, say), and a table may name the ``tasks`` it applies to (a reference
frequency differs per arm). Jobs = tasks × methods × seeds × grid points, each with ``[set]`` and its
grid point as overrides; jobs that resolve to the same configuration are one job. With
``seed_independent_once = true`` a method whose runs ignore the seed (pd, oracle, slotine-li) runs at
the first seed only (its other seeds give the same numbers; the leaderboard shows one value for it).

:func:`linn_bench.sweeps.jobs.expand` turns a spec into its jobs.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

import tasks as task_registry
from linn_bench.core.errors import UsageError
from linn_bench.methods.registry import all_methods, get_method

#: The keys a spec may have.
SPEC_KEYS = ("name", "description", "tasks", "methods", "seeds", "set", "grid", "leaderboard", "seed_independent_once")
#: What a sweep's name may look like (it names the folder of its table).
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
#: The fields of a spec that decide its jobs: two specs equal in these are the same sweep (a re-run
#: resumes it); the name, description, source and leaderboard flag do not count.
IDENTITY_FIELDS = ("tasks", "methods", "seeds", "set", "grid", "seed_independent_once")


def spec_identity(spec_json: dict[str, Any]) -> str:
    """What identifies a sweep's spec (given as :meth:`SweepSpec.to_json`, e.g. from ``sweep.json``):
    the SHA-256 of its :data:`IDENTITY_FIELDS` as canonical JSON, 16 hex digits."""
    fields = {k: spec_json.get(k) for k in IDENTITY_FIELDS}
    fields["seed_independent_once"] = bool(fields["seed_independent_once"])  # absent in early sweep.json
    text = json.dumps(fields, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclasses.dataclass(frozen=True)
class GridBlock:
    """One product of grid axes, for some tasks.

    Attributes:
        axes: each grid key (dotted) and the values it takes.
        tasks: the tasks the block applies to; None: every task of the spec.
    """

    axes: dict[str, list[Any]]
    tasks: tuple[str, ...] | None = None


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A validated sweep spec (see the module docstring): what :func:`linn_bench.sweeps.jobs.expand` expands."""

    name: str
    tasks: tuple[str, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    set: dict[str, Any]
    grid: tuple[GridBlock, ...]
    description: str = ""
    leaderboard: bool = False
    source: str = ""
    #: methods whose runs ignore the seed (``Method.seed_independent``: pd, oracle, slotine-li) run at
    #: the first seed only: their other seeds would repeat the same numbers
    seed_independent_once: bool = False

    @property
    def grid_keys(self) -> list[str]:
        """Every grid key, in spec order."""
        keys: list[str] = []
        for block in self.grid:
            keys += [k for k in block.axes if k not in keys]
        return keys

    @property
    def override_keys(self) -> list[str]:
        """The ``[set]`` keys then the grid keys: one table column each."""
        return list(self.set) + [k for k in self.grid_keys if k not in self.set]

    @property
    def identity(self) -> str:
        """:func:`spec_identity` of this spec (stored in ``sweep.json`` as ``spec_sha256``)."""
        return spec_identity(self.to_json())

    def to_json(self) -> dict[str, Any]:
        """A JSON form of the spec (``sweep.json``)."""
        return {"name": self.name, "description": self.description, "tasks": list(self.tasks),
                "methods": list(self.methods), "seeds": list(self.seeds), "set": self.set,
                "grid": [{"tasks": None if b.tasks is None else list(b.tasks), "axes": b.axes} for b in self.grid],
                "leaderboard": self.leaderboard, "seed_independent_once": self.seed_independent_once,
                "source": self.source}


def builtin_specs() -> list[str]:
    """Names of the built-in sweeps (``linn_bench/sweeps/*.toml``)."""
    folder = resources.files("linn_bench") / "sweeps"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_spec(spec: str | Path) -> SweepSpec:
    """Read a spec from a TOML file or a built-in name.

    Args:
        spec: a path to a TOML file, or the name of a built-in sweep (:func:`builtin_specs`).

    Returns:
        The validated spec; its ``source`` names the file or the built-in.

    Raises:
        UsageError: when the file is missing or unreadable, or the spec is invalid.
    """
    text_spec = str(spec)
    path = Path(text_spec)
    if path.is_file():
        source, label = path.read_bytes(), str(path)
    elif text_spec.endswith(".toml") or os.sep in text_spec:
        raise UsageError(f"sweep spec {text_spec!r} is not a file; built-in sweeps: {', '.join(builtin_specs())}")
    elif text_spec in builtin_specs():
        source = (resources.files("linn_bench") / "sweeps" / f"{text_spec}.toml").read_bytes()
        label = f"built-in {text_spec}"
    else:
        raise UsageError(f"unknown sweep {text_spec!r}: not a file and not a built-in sweep "
                         f"({', '.join(builtin_specs())})")
    try:
        data = tomllib.loads(source.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise UsageError(f"sweep spec {label} is not valid TOML: {err}") from None
    return parse_spec(data, label)


def parse_spec(data: dict[str, Any], label: str = "sweep spec") -> SweepSpec:
    """Validate a spec given as a dict (the parsed TOML).

    Args:
        data: the parsed TOML.
        label: what the spec is called in error messages (and its ``source``).

    Returns:
        The validated spec, ``[set]`` and grid keys flattened to dotted keys.

    Raises:
        UsageError: naming the first thing wrong and what is allowed.
    """
    where = f"sweep spec {label}"
    unknown = sorted(set(data) - set(SPEC_KEYS))
    if unknown:
        raise UsageError(f"{where}: unknown key(s) {', '.join(unknown)}; allowed: {', '.join(SPEC_KEYS)}")
    name = data.get("name")
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise UsageError(f"{where}: name must be a string of letters, digits, '_', '.', '-' (a folder name), "
                         f"got {name!r}")
    names_tasks = _str_list(data, "tasks", where, list(task_registry.DOMAINS))
    refs = [v for v in data.get("methods") or [] if isinstance(v, str) and ":" in v]
    names_methods = _str_list(data, "methods", where, [*all_methods(), *refs])
    names_methods = [get_method(m).name for m in names_methods]  # a plugin's module:attribute -> its name
    seeds = data.get("seeds", [0])
    if (not isinstance(seeds, list) or not seeds
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)):
        raise UsageError(f"{where}: seeds must be a non-empty list of whole numbers >= 0, got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise UsageError(f"{where}: seeds repeat: {seeds!r}")
    overrides = data.get("set", {})
    if not isinstance(overrides, dict):
        raise UsageError(f"{where}: [set] must be a table of KEY = VALUE, got {overrides!r}")
    overrides = _flatten(overrides)
    grid = data.get("grid", {})
    tables = [grid] if isinstance(grid, dict) else grid
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise UsageError(f"{where}: grid must be a table ([grid]) or an array of tables ([[grid]]) of KEY = [values]")
    blocks = []
    for i, table in enumerate(tables):
        label_i = "[grid]" if isinstance(grid, dict) else f"[[grid]] #{i + 1}"
        table = dict(table)
        block_tasks = table.pop("tasks", None)
        if block_tasks is not None:
            if not isinstance(block_tasks, list) or not block_tasks or not all(t in names_tasks for t in block_tasks):
                raise UsageError(f"{where}: {label_i} tasks must be a non-empty list of the spec's tasks "
                                 f"({', '.join(names_tasks)}), got {block_tasks!r}")
            block_tasks = tuple(block_tasks)
        axes = _flatten(table)
        for key, values in axes.items():
            if not isinstance(values, list) or not values:
                raise UsageError(f"{where}: {label_i} {key} must be a non-empty list of values, got {values!r}")
            if key in overrides:
                raise UsageError(f"{where}: {key} is both in [set] and in {label_i}; keep it in one")
        if axes or block_tasks is not None:
            blocks.append(GridBlock(axes, block_tasks))
    if not blocks:
        blocks = [GridBlock({})]
    description = data.get("description", "")
    if not isinstance(description, str):
        raise UsageError(f"{where}: description must be a string")
    leaderboard = data.get("leaderboard", False)
    if not isinstance(leaderboard, bool):
        raise UsageError(f"{where}: leaderboard must be true or false, got {leaderboard!r}")
    once = data.get("seed_independent_once", False)
    if not isinstance(once, bool):
        raise UsageError(f"{where}: seed_independent_once must be true or false, got {once!r}")
    return SweepSpec(name=name, tasks=tuple(names_tasks), methods=tuple(names_methods), seeds=tuple(seeds),
                     set=overrides, grid=tuple(blocks), description=description, leaderboard=leaderboard,
                     source=label, seed_independent_once=once)


def _str_list(data: dict[str, Any], key: str, where: str, allowed: list[str]) -> list[str]:
    """``data[key]``, checked to be a non-empty list of distinct names from ``allowed``.

    Raises:
        UsageError: naming ``key`` (at ``where``) and what is allowed.
    """
    value = data.get(key)
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise UsageError(f"{where}: {key} must be a non-empty list of names from: {', '.join(allowed)}; got {value!r}")
    bad = [v for v in value if v not in allowed]
    if bad:
        raise UsageError(f"{where}: unknown {key[:-1]} {bad[0]!r}; choose from: {', '.join(allowed)}")
    if len(set(value)) != len(value):
        raise UsageError(f"{where}: {key} repeat: {value!r}")
    return list(value)


def _flatten(table: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"plant": {"payload_kg": x}}`` and ``{"plant.payload_kg": x}`` alike to dotted keys."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        full = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, f"{full}."))
        else:
            out[full] = value
    return out

