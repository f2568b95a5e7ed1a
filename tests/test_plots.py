"""The paper-style figures: valid PNG files that read at a glance, a failed simulation shown as one."""

from __future__ import annotations

import json
import re
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from PIL import Image

from linn_bench.core.errors import UsageError
from linn_bench.reports.plots import bfr, load_result, plot, simulation_figure, tracking_figure
from linn_bench.sim.recording import EpisodeRecorder, read_episode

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


def _failed_episode(run_dir: Path, fail_at: int = 200, steps: int = 400, with_result: bool = True) -> float:
    """An episode whose model simulation diverges (to ±50 rad/s) and fails after sample ``fail_at``.

    Returns:
        The failure time: the start of the failing step.
    """
    dt = 0.01
    t = np.arange(steps) * dt
    qd = np.stack([0.1 * np.cos(t), 0.1 * np.sin(t)], axis=1)
    qd_hat = qd + np.exp(t)[:, None] * 1e-6 * np.array([[50.0, -50.0]]) * np.exp(8)
    qd_hat[fail_at:] = np.nan
    with EpisodeRecorder(run_dir / "episode.mcap", {"task": "two_joint", "method": "linn", "seed": 0}) as rec:
        for k in range(steps):
            rec.record("/joint_state", t[k], {"q": np.sin(t[k]) * np.ones(2), "qd": qd[k]})
            rec.record("/command", t[k], {"tau": np.ones(2)})
        # as experiment.run records it: sample k (the step from t[k]) is stamped at its end, t[k] + dt
        rec.record_columns("/simulation", t[:-1] + dt, {"q": qd_hat[:-1], "qd": qd_hat[:-1]})
    at = float(t[fail_at])  # the step from t[fail_at] failed: its sample, stamped t[fail_at] + dt, is NaN
    if with_result:
        failure = {"at_s": at, "reason": "forward model failed: learned H is singular at q = [1e145, 2e146]"}
        (run_dir / "result.json").write_text(json.dumps({
            "task": "two_joint", "method": "linn", "seed": 0, "status": "ok",
            "metrics": {"bfr_qd_sim": None, "bfr_q_sim": None,
                        "failures": {"bfr_qd_sim": failure, "bfr_q_sim": failure}}}))
    return at


def _texts(fig) -> list[str]:
    texts = [fig._suptitle.get_text()]
    for ax in fig.axes:
        texts += [ax.get_title()] + [t.get_text() for t in ax.get_legend().get_texts()]
    return texts


@pytest.mark.parametrize("with_result", [True, False])
def test_failed_simulation_is_never_a_number(tmp_path: Path, with_result: bool) -> None:
    at = _failed_episode(tmp_path, with_result=with_result)
    episode = read_episode(tmp_path / "episode.mcap")
    fig, fits = simulation_figure(episode, load_result(tmp_path / "episode.mcap"))
    assert fits is None
    title = fig._suptitle.get_text()
    assert f"failed at {at:.2f} s" in title and "%" not in title and "BFR =" not in title
    if with_result:
        assert "(singular Ĥ)" in title
    for text in _texts(fig):
        assert "BFR =" not in text and "%" not in text
    for ax in fig.axes:  # the y-range is the plant's (±0.1 rad/s plus a margin), not the model's ±50
        lo, hi = ax.get_ylim()
        assert -0.13 < lo < -0.09 and 0.09 < hi < 0.13
        assert any("leaves the frame at" in t.get_text() for t in ax.texts)
    plt.close(fig)


def test_titles_fit_and_every_panel_has_units_and_a_legend(tmp_path: Path) -> None:
    _failed_episode(tmp_path)
    episode = read_episode(tmp_path / "episode.mcap")
    result = load_result(tmp_path / "episode.mcap")
    episode.metadata["task"] = "a_task_with_a_long_name_to_push_the_title_past_the_figure_edge" * 2
    for fig in (simulation_figure(episode, result)[0], tracking_figure(episode, result)):
        fig.canvas.draw()
        box = fig._suptitle.get_window_extent(fig.canvas.get_renderer())
        assert box.x0 >= 0 and box.x1 <= fig.bbox.width and box.y1 <= fig.bbox.height
        for ax in fig.axes:
            assert ax.get_legend() is not None
            assert re.search(r"\((rad|rad/s|N m)\)", ax.get_ylabel())
            if ax.get_subplotspec().is_last_row():
                assert ax.get_xlabel() == "t (s)"
        plt.close(fig)
