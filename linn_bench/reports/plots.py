"""The paper's figures for one recorded episode, as PNG files.

- ``tracking.png`` — Fig. 3 / Fig. 5: each joint's position q against the reference q_d (left) and the
  control input tau (right), one row per joint.
- ``simulation.png`` — Fig. 4 / Fig. 6: the fine-tuned model's forward simulation of qd under the
  episode's torques (``/simulation``) against the plant's qd (``/joint_state``), one panel per joint,
  with the best-fit rate BFR = 100 % · max(1 − ||x − x̂|| / ||x − mean(x)||, 0) in each legend.
  Written only when the episode has a ``/simulation`` channel.

Each panel's y-range is set by the plant's data, so a diverging model cannot flatten the plant's
curve: the model is clipped at the frame and a marker shows where it leaves it. A simulation that
failed is drawn up to its last state, marked by a line at the failure time, and its BFR reads
``failed at 3.58 s (singular Ĥ)`` — never a number. Failure time, reason and BFR come from the run's
``result.json`` beside the episode when it is there (the numbers the run summary and the leaderboard
show); for a lone episode file they are recomputed from the recorded series the same way.
"""

from __future__ import annotations

import io
import json
import textwrap
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from linn_bench.core.errors import UsageError
from linn_bench.core.failures import Failure, describe, first_failure, metric_failures
from linn_bench.core.fileio import write_all_or_none
from linn_bench.core.overwrite import refuse_existing
from linn_bench.metrics.scores import bfr
from linn_bench.sim.actuation import command_torque
from linn_bench.sim.recording import Episode, find_episode, read_episode, write_bytes_atomically

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


def _pyplot():
    """matplotlib's pyplot on the Agg backend, imported on first use (it costs about 0.25 s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt

PLANT_STYLE = {"color": "tab:blue", "linewidth": 1.4}
MODEL_STYLE = {"color": "tab:red", "linestyle": "--", "linewidth": 1.4}
TAU_STYLE = {"color": "tab:green", "linewidth": 1.0}
FAIL_STYLE = {"color": "0.35", "linestyle": ":", "linewidth": 1.2}
DPI = 120
TITLE_SIZE = 11.0
MIN_TITLE_SIZE = 7.0
# fraction of the plant's range added above and below it
MARGIN = 0.12


def _title(episode: Episode) -> str:
    meta = episode.metadata
    parts = [str(meta[k]) for k in ("task", "method") if k in meta]
    if "seed" in meta:
        parts.append(f"seed {meta['seed']}")
    return ", ".join(parts) or episode.path.name


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    _pyplot().close(fig)
    return buf.getvalue()


def _save(fig: Figure, path: Path) -> Path:
    return write_bytes_atomically(path, _png(fig))


#: Every figure :func:`plot` may write; one it does not write this time is removed as stale.
FIGURES = ("tracking.png", "simulation.png")


def load_result(episode_path: Path) -> dict[str, Any] | None:
    """The ``result.json`` beside an episode, or None when there is none (or it is not readable)."""
    path = Path(episode_path).parent / "result.json"
    try:
        result = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return result if isinstance(result, dict) else None


def fit_suptitle(fig: Figure, text: str) -> None:
    """Set the figure's title, shrinking its font until it fits the figure's width.

    A figure made with ``layout="constrained"`` keeps the title inside the figure vertically; this
    keeps it inside horizontally (a centred title wider than the figure is clipped at both ends).
    """
    size = TITLE_SIZE
    title = fig.suptitle(text, fontsize=size)
    renderer = fig.canvas.get_renderer()
    width = fig.bbox.width * 0.98
    while size > MIN_TITLE_SIZE and title.get_window_extent(renderer).width > width:
        size -= 0.5
        title.set_fontsize(size)
    wide = title.get_window_extent(renderer).width
    if wide > width:  # still too wide at the smallest font: wrap it
        lines = text.split("\n")
        chars = max(10, int(max(len(line) for line in lines) * width / wide) - 1)
        title.set_text("\n".join(part for line in lines for part in textwrap.wrap(line, chars) or [""]))


def _plant_limits(x: np.ndarray) -> tuple[float, float]:
    """The y-range of a panel: the plant's finite data plus a margin (never empty)."""
    finite = x[np.isfinite(x)]
    if finite.size == 0:
        return -1.0, 1.0
    lo, hi = float(finite.min()), float(finite.max())
    span = hi - lo
    pad = MARGIN * span if span > 0 else max(abs(hi) * 0.1, 1e-3)
    return lo - pad, hi + pad


def mark_clipping(ax: Axes, t: np.ndarray, y: np.ndarray, limits: tuple[float, float], color: str) -> int:
    """Mark where ``y`` first leaves the frame ``limits``: a triangle on the edge and the time.

    Returns:
        How many times the curve leaves the frame (0: it stays inside).
    """
    lo, hi = limits
    finite = np.isfinite(y)
    above, below = finite & (y > hi), finite & (y < lo)
    outside = above | below
    exits = np.flatnonzero(outside & ~np.concatenate([[False], outside[:-1]]))
    if exits.size:
        k = int(exits[0])
        top = bool(above[k])
        edge = hi if top else lo
        ax.plot([t[k]], [edge], marker="^" if top else "v", color=color, markersize=7, clip_on=False,
                zorder=5, linestyle="none")
        ax.annotate(f"model leaves the frame at {t[k]:.2f} s", xy=(t[k], edge), xytext=(6, -12 if top else 6),
                    textcoords="offset points", fontsize="x-small", color=color)
    return int(exits.size)


def _mark_failure(ax: Axes, failure: Failure, t_end: float, label: bool) -> None:
    """A vertical line at the failure time and the span after it shaded: no model there."""
    if failure.at_s is None:
        return
    ax.axvline(failure.at_s, **FAIL_STYLE, label=describe(failure) if label else None)
    ax.axvspan(failure.at_s, t_end, color="0.5", alpha=0.08, linewidth=0)


def _sim_failure(result: dict[str, Any] | None, t_start: np.ndarray, qd_hat: np.ndarray) -> Failure | None:
    """The simulation's failure: from ``result.json`` when there, else from the recorded series."""
    if result is not None:
        failures = metric_failures(result)
        for key in ("bfr_qd_openloop_episode", "bfr_q_openloop_episode", "bfr_qd_sim", "bfr_q_sim"):
            if key in failures:
                return failures[key]
        if "metrics" in result:
            return None
    return first_failure(t_start, qd_hat, "the recorded simulation stops (non-finite state)")


def tracking_figure(episode: Episode, result: dict[str, Any] | None = None) -> Figure:
    """Fig. 3 / 5: q against q_d and tau, one row per joint; a divergence is marked."""
    js = episode.channel("/joint_state")
    ref = episode.channels.get("/reference")
    cmd = episode.channels.get("/command")
    n = js["q"].shape[1]
    fig, axes = _pyplot().subplots(n, 2, figsize=(10, 2.3 * n + 1.0), sharex=True, squeeze=False, layout="constrained")
    diverged = None
    if result is not None and result.get("status") == "diverged" and result.get("diverged_at_s") is not None:
        diverged = float(result["diverged_at_s"])
    for j in range(n):
        ax_q, ax_tau = axes[j]
        ax_q.plot(js["t"], js["q"][:, j], label=f"$q_{j + 1}$ (plant)", **PLANT_STYLE)
        if ref is not None and "q" in ref:
            ax_q.plot(ref["t"], ref["q"][:, j], label=f"$q_{{d,{j + 1}}}$ (reference)", **MODEL_STYLE)
        ax_q.set_ylabel(f"$q_{j + 1}$ (rad)")
        if cmd is not None and "tau" in cmd:  # the torque the arm got (an older recording: the command)
            ax_tau.plot(cmd["t"], command_torque(episode).applied[:, j], label=f"$\\tau_{j + 1}$", **TAU_STYLE)
        else:
            ax_tau.text(0.5, 0.5, "no /command recorded", transform=ax_tau.transAxes, ha="center", va="center")
        ax_tau.set_ylabel(f"$\\tau_{j + 1}$ (N m)")
        for ax in (ax_q, ax_tau):
            if diverged is not None:
                ax.axvline(diverged, **FAIL_STYLE, label=f"diverged at {diverged:.2f} s")
            ax.grid(True, alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(loc="upper right", fontsize="small")
    axes[0, 0].set_title("tracking", fontsize="medium")
    axes[0, 1].set_title("control input", fontsize="medium")
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    head = _title(episode)
    if diverged is not None:
        head += f" — diverged at {diverged:.2f} s ({result.get('diverge_reason')})"
    fit_suptitle(fig, head)
    return fig


def simulation_figure(episode: Episode, result: dict[str, Any] | None = None) -> tuple[Figure, np.ndarray | None]:
    """Fig. 4 / 6: the model's simulated qd against the plant's, with the BFR per joint.

    Args:
        episode: the recorded episode (needs ``/joint_state`` and ``/simulation``).
        result: the run's ``result.json``, when known: its failure time, reason and BFR are shown.

    Returns:
        The figure and the BFR per joint (%), or None when the simulation failed (no BFR exists).
    """
    js = episode.channel("/joint_state")
    sim = episode.channel("/simulation")
    common, i_plant, i_sim = np.intersect1d(np.round(js["t"] * 1e9), np.round(sim["t"] * 1e9), return_indices=True)
    if common.size == 0:
        raise UsageError(f"{episode.path}: /simulation shares no timestamps with /joint_state")
    t = js["t"][i_plant]
    qd, qd_hat = js["qd"][i_plant], sim["qd"][i_sim]
    # a /simulation sample is stamped at the end of its step; the step starts one period earlier
    dt = float(np.median(np.diff(sim["t"]))) if len(sim["t"]) > 1 else 0.0
    failure = _sim_failure(result, t - dt, qd_hat)
    fits: np.ndarray | None = None
    if failure is None:
        metrics = (result or {}).get("metrics", {})
        recorded = metrics.get("bfr_qd_openloop_episode", metrics.get("bfr_qd_sim"))
        fits = np.asarray(recorded, dtype=float) if recorded is not None else bfr(qd, qd_hat)
    n = qd.shape[1]
    fig, axes = _pyplot().subplots(n, 1, figsize=(8, 2.3 * n + 1.1), sharex=True, squeeze=False, layout="constrained")
    t_end = float(t[-1])
    for j, ax in enumerate(axes[:, 0]):
        limits = _plant_limits(qd[:, j])
        ax.plot(t, qd[:, j], label=f"$\\dot q_{j + 1}$ (plant)", **PLANT_STYLE)
        fit = describe(failure) if failure is not None else f"BFR = {fits[j]:.2f} %"
        ax.plot(t, qd_hat[:, j], label=f"$\\dot{{\\hat q}}_{j + 1}$ (model), {fit}", **MODEL_STYLE)
        ax.set_ylim(*limits)
        mark_clipping(ax, t, qd_hat[:, j], limits, MODEL_STYLE["color"])
        if failure is not None:
            _mark_failure(ax, failure, t_end, label=False)
        ax.set_ylabel(f"$\\dot q_{j + 1}$ (rad/s)")
        ax.legend(loc="best", fontsize="small", framealpha=0.85)
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("t (s)")
    if failure is not None:
        score = f"simulation {describe(failure)}"
    else:
        score = "BFR = " + ", ".join(f"{f:.2f} %" for f in fits)
    fit_suptitle(fig, f"{_title(episode)}: simulated $\\dot{{\\hat q}}$ vs plant\n{score}")
    return fig, fits


def plot(path: Path, out_dir: Path | None = None, force: bool = False) -> list[Path]:
    """Write the episode's figures as PNG files (atomically).

    Args:
        path: an ``episode.mcap`` or a run directory holding one.
        out_dir: where to write; the episode's folder by default.
        force: replace figures that are there already (by default that is refused, nothing written).

    Returns:
        The files written: ``tracking.png``, and ``simulation.png`` when the episode has a
        ``/simulation`` channel.

    Raises:
        UsageError: when ``path`` is not an episode, it has no ``/joint_state``, or a figure is
            there already and ``force`` is False.
    """
    episode_path = find_episode(path)
    out = Path(out_dir) if out_dir is not None else episode_path.parent
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out} is a file, but --out-dir needs a directory")
    refuse_existing([out / name for name in FIGURES], force)  # written or, when stale, removed
    episode = read_episode(episode_path)
    result = load_result(episode_path)
    figures = {out / "tracking.png": _png(tracking_figure(episode, result))}
    if "/simulation" in episode.channels and len(episode.channels["/simulation"]["t"]):
        fig, _ = simulation_figure(episode, result)
        figures[out / "simulation.png"] = _png(fig)
    out.mkdir(parents=True, exist_ok=True)
    # all figures or none, and none left from an earlier episode
    return write_all_or_none(figures, stale=tuple(out / name for name in FIGURES))
