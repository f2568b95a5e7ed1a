"""The paper's figures for one recorded episode, as PNG files.

- ``tracking.png`` — Fig. 3 / Fig. 5: each joint's position q against the reference q_d (left) and the
  control input tau (right), one row per joint.
- ``simulation.png`` — Fig. 4 / Fig. 6: the fine-tuned model's forward simulation of qd under the
  episode's torques (``/simulation``) against the plant's qd (``/joint_state``), one panel per joint,
  with the best-fit rate BFR = 100 % · max(1 − ||x − x̂|| / ||x − mean(x)||, 0) in each legend.
  Written only when the episode has a ``/simulation`` channel.
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from linn_bench.errors import UsageError  # noqa: E402
from linn_bench.metrics import bfr  # noqa: E402
from linn_bench.fileio import write_all_or_none  # noqa: E402
from linn_bench.recording import Episode, find_episode, read_episode, write_bytes_atomically  # noqa: E402

PLANT_STYLE = {"color": "tab:blue", "linewidth": 1.4}
MODEL_STYLE = {"color": "tab:red", "linestyle": "--", "linewidth": 1.4}


def _title(episode: Episode) -> str:
    meta = episode.metadata
    parts = [str(meta[k]) for k in ("task", "method") if k in meta]
    if "seed" in meta:
        parts.append(f"seed {meta['seed']}")
    return ", ".join(parts) or episode.path.name


def _png(fig: Figure) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    return buf.getvalue()


def _save(fig: Figure, path: Path) -> Path:
    return write_bytes_atomically(path, _png(fig))


#: Every figure :func:`plot` may write; one it does not write this time is removed as stale.
FIGURES = ("tracking.png", "simulation.png")


def tracking_figure(episode: Episode) -> Figure:
    """Fig. 3 / 5: q against q_d and tau, one row per joint."""
    js = episode.channel("/joint_state")
    ref = episode.channels.get("/reference")
    cmd = episode.channels.get("/command")
    n = js["q"].shape[1]
    fig, axes = plt.subplots(n, 2, figsize=(10, 2.3 * n + 0.8), sharex=True, squeeze=False)
    for j in range(n):
        ax_q, ax_tau = axes[j]
        ax_q.plot(js["t"], js["q"][:, j], label=f"$q_{j + 1}$", **PLANT_STYLE)
        if ref is not None and "q" in ref:
            ax_q.plot(ref["t"], ref["q"][:, j], label=f"$q_{{d,{j + 1}}}$", **MODEL_STYLE)
        ax_q.set_ylabel(f"$q_{j + 1}$ (rad)")
        ax_q.legend(loc="upper right", fontsize="small")
        if cmd is not None and "tau" in cmd:
            ax_tau.plot(cmd["t"], cmd["tau"][:, j], color="tab:green", linewidth=1.0)
        ax_tau.set_ylabel(f"$\\tau_{j + 1}$ (N m)")
        for ax in (ax_q, ax_tau):
            ax.grid(True, alpha=0.3)
    axes[0, 0].set_title("tracking")
    axes[0, 1].set_title("control input")
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle(_title(episode))
    fig.tight_layout()
    return fig


def simulation_figure(episode: Episode) -> tuple[Figure, np.ndarray]:
    """Fig. 4 / 6: the model's simulated qd against the plant's, with the BFR per joint.

    Returns:
        The figure and the BFR per joint (%).
    """
    js = episode.channel("/joint_state")
    sim = episode.channel("/simulation")
    common, i_plant, i_sim = np.intersect1d(np.round(js["t"] * 1e9), np.round(sim["t"] * 1e9), return_indices=True)
    if common.size == 0:
        raise UsageError(f"{episode.path}: /simulation shares no timestamps with /joint_state")
    t = js["t"][i_plant]
    qd, qd_hat = js["qd"][i_plant], sim["qd"][i_sim]
    fits = bfr(qd, qd_hat)  # as in result.json: a simulation that failed scores 0
    bad = ~np.all(np.isfinite(qd_hat), axis=1)
    failed = f", simulation failed at t = {t[np.argmax(bad)]:.2f} s" if bad.any() else ""
    n = qd.shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.3 * n + 0.8), sharex=True, squeeze=False)
    for j, ax in enumerate(axes[:, 0]):
        ax.plot(t, qd[:, j], label=f"$\\dot q_{j + 1}$ (plant)", **PLANT_STYLE)
        fit = f"{fits[j]:.2f} %"
        ax.plot(t, qd_hat[:, j], label=f"$\\dot{{\\hat q}}_{j + 1}$ (model), BFR = {fit}", **MODEL_STYLE)
        ax.set_ylabel(f"$\\dot q_{j + 1}$ (rad/s)")
        ax.legend(loc="upper right", fontsize="small")
        ax.grid(True, alpha=0.3)
    axes[-1, 0].set_xlabel("t (s)")
    summary = ", ".join(f"{f:.2f} %" for f in fits)
    fig.suptitle(f"{_title(episode)}: simulated $\\dot{{\\hat q}}$ vs plant, BFR = [{summary}]{failed}")
    fig.tight_layout()
    return fig, fits


def plot(path: Path, out_dir: Path | None = None) -> list[Path]:
    """Write the episode's figures as PNG files (atomically).

    Args:
        path: an ``episode.mcap`` or a run directory holding one.
        out_dir: where to write; the episode's folder by default.

    Returns:
        The files written: ``tracking.png``, and ``simulation.png`` when the episode has a
        ``/simulation`` channel.

    Raises:
        UsageError: when ``path`` is not an episode, or it has no ``/joint_state``.
    """
    episode_path = find_episode(path)
    episode = read_episode(episode_path)
    out = Path(out_dir) if out_dir is not None else episode_path.parent
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out} is a file, but --out-dir needs a directory")
    figures = {out / "tracking.png": _png(tracking_figure(episode))}
    if "/simulation" in episode.channels and len(episode.channels["/simulation"]["t"]):
        fig, _ = simulation_figure(episode)
        figures[out / "simulation.png"] = _png(fig)
    out.mkdir(parents=True, exist_ok=True)
    # all figures or none, and none left from an earlier episode
    return write_all_or_none(figures, stale=tuple(out / name for name in FIGURES))
