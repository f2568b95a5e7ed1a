"""The paper-style figures are valid PNG files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from linn_bench.errors import UsageError
from linn_bench.plots import bfr, plot
from linn_bench.recording import EpisodeRecorder

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _episode(run_dir: Path, simulation: bool = True, steps: int = 400) -> Path:
    t = np.arange(steps) * 0.01
    qd_ref = np.stack([0.1 * np.cos(t), 0.1 * np.cos(t)], axis=1)
    q = np.stack([0.09 + 0.1 * np.sin(t), -0.09 + 0.1 * np.sin(t)], axis=1)
    qd = qd_ref + 0.01 * np.exp(-t)[:, None]
    path = run_dir / "episode.mcap"
    with EpisodeRecorder(path, {"task": "two_joint", "method": "linn", "seed": 0}) as rec:
        for k in range(steps):
            rec.record("/joint_state", t[k], {"q": q[k], "qd": qd[k]})
            rec.record("/reference", t[k], {"q": 0.1 * np.sin([t[k], t[k]]), "qd": qd_ref[k], "qdd": -q[k]})
            rec.record("/command", t[k], {"tau": 20 * q[k]})
        if simulation:
            rec.record_columns("/simulation", t, {"q": q, "qd": qd + 0.002 * np.sin(5 * t)[:, None]})
    return path


def _assert_png(path: Path) -> None:
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert path.stat().st_size > 10_000
    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size[0] > 400 and im.size[1] > 200


def test_plots_are_valid_pngs(tmp_path: Path) -> None:
    _episode(tmp_path)
    written = plot(tmp_path)
    assert [p.name for p in written] == ["tracking.png", "simulation.png"]
    for p in written:
        assert p.parent == tmp_path
        _assert_png(p)
    assert not list(tmp_path.glob("*.tmp"))


def test_without_simulation_only_tracking(tmp_path: Path) -> None:
    path = _episode(tmp_path / "run", simulation=False)
    out = tmp_path / "figures"
    written = plot(path, out_dir=out)
    assert [p.name for p in written] == ["tracking.png"] and written[0].parent == out
    _assert_png(written[0])


def test_bfr_matches_definition() -> None:
    x = np.sin(np.linspace(0, 6, 200))[:, None]
    x_hat = x + 0.1
    expected = 100 * (1 - np.linalg.norm(x - x_hat) / np.linalg.norm(x - x.mean()))
    assert bfr(x, x_hat)[0] == pytest.approx(expected)
    assert bfr(x, x)[0] == pytest.approx(100.0)
    assert bfr(x, -10 * x)[0] == 0.0


def test_bad_path_is_usage_error(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="episode.mcap"):
        plot(tmp_path)
