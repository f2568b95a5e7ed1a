"""The installed package finds its MJCF assets, editable or from a built wheel."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_editable_install_finds_the_assets():
    from linn_bench.core.assets import mjcf_dir, mjcf_path

    assert mjcf_path("two_joint").is_file() and mjcf_path("three_joint").is_file()
    assert mjcf_dir().name == "mjcf"


@pytest.mark.slow
def test_built_wheel_carries_and_finds_the_assets(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-w",
                           str(tmp_path / "dist"), str(ROOT)], capture_output=True, text=True, timeout=300)
    if proc.returncode != 0 and "hatchling" in proc.stderr:  # no build backend in this venv: isolated build
        proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(tmp_path / "dist"),
                               str(ROOT)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    wheel = next((tmp_path / "dist").glob("linn_bench-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for required in ("linn_bench/_assets/mjcf/two_joint.xml", "linn_bench/_assets/mjcf/three_joint.xml",
                     "tasks/two_joint.py", "baselines/__init__.py", "linn_bench/hyperparams/control.toml",
                     "linn_bench/sweeps/benchmark.toml", "linn_bench/sweeps/robustness.toml",
                     "linn_bench/data/external/delan_character.npz", "linn_bench/data/external/LICENSE.delan",
                     "linn_bench/viewer/foxglove_layout.json", "linn_bench/sweeps/realism.toml"):
        assert required in names, required
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    # Run from an empty folder with only the unpacked wheel ahead of the installed packages.
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import linn_bench.core.assets as a, tasks; "
            "print(a.mjcf_dir()); env = tasks.load('two_joint', 'track'); env.reset(); print('ok')")
    out = subprocess.run([sys.executable, "-c", code, str(site)], capture_output=True, text=True, cwd=tmp_path,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.split()
    assert Path(lines[0]) == site / "linn_bench" / "_assets" / "mjcf" and lines[1] == "ok"
