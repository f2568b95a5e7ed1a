"""What the report's figures share: saving with the title in the file, reading a run's recording and
final model, and an axis range that a start-up transient or a burst does not set.

matplotlib is imported when a figure is drawn (a heavy dependency the rest of the CLI does not need).
Every figure is saved with its title and its panels' titles in the PNG's text chunks (``Title``,
``Description``), so a test (or a reader's tool) can check the numbers a title quotes.
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from linn_bench.core.fileio import write_bytes_atomically
from linn_bench.experiment.run import EPISODE_FILE
from linn_bench.sim.recording import read_episode
from linn_bench.training import checkpoint, warmstart

#: The start of an episode left out of an axis range (s): the start-up transient from the initial error.
T_CUT = 1.0


def save(fig: Any, path: Path, title: str) -> Path:
    """Write a figure as PNG (atomically) with ``title`` and its axes' titles in the file, and close it."""
    import matplotlib.pyplot as plt

    panels = [ax.get_title() for ax in fig.axes if ax.get_title()]
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Title": title, "Description": "\n".join(panels)})
    plt.close(fig)
    return write_bytes_atomically(path, buf.getvalue())


def png_text(path: Path) -> str:
    """The title and panel titles a figure was saved with (:func:`save`)."""
    from PIL import Image

    with Image.open(path) as im:
        text = dict(getattr(im, "text", {}) or {})
    return text.get("Title", "") + "\n" + text.get("Description", "")


def episode(result: dict | None) -> Any:
    """A run's recorded episode, or None if it has none."""
    path = Path((result or {}).get("_run_dir", "")) / EPISODE_FILE
    return read_episode(path) if result and path.is_file() else None


def final_control_model(result: dict | None) -> Any:
    """The control model of a run's final (fine-tuned) weights, or None if it saved none."""
    final = Path((result or {}).get("_run_dir", "")) / warmstart.FINAL_MODEL_DIR
    return checkpoint.load(final).control_model() if result and final.is_dir() else None


def robust_limits(t: np.ndarray, x: np.ndarray, margin: float = 0.25) -> tuple[float, float]:
    """A y range for ``x`` that neither the start-up transient (``t < T_CUT``) nor a short burst sets: the
    0.5–99.5 % range of ``x`` after :data:`T_CUT`, widened by ``margin`` of itself on each side; the
    whole range of ``x`` when that is less than twice as wide (nothing worth clipping)."""
    x = np.asarray(x, dtype=float)
    finite = np.isfinite(x)
    keep = (np.asarray(t) >= T_CUT) & finite
    if keep.sum() < 10:
        keep = finite
    if not keep.any():
        return -1.0, 1.0
    lo, hi = np.percentile(x[keep], [0.5, 99.5])
    span = max(hi - lo, 1e-9)
    lo, hi = lo - margin * span, hi + margin * span
    full_lo, full_hi = float(np.min(x[finite])), float(np.max(x[finite]))
    if full_hi - full_lo < 2 * (hi - lo):
        pad = 0.05 * max(full_hi - full_lo, 1e-9)
        return full_lo - pad, full_hi + pad
    return float(lo), float(hi)


def clipped_spans(t: np.ndarray, x: np.ndarray, lo: float, hi: float, gap: float = 0.1) -> list[tuple[float, float]]:
    """The time spans where ``x`` leaves ``[lo, hi]`` (samples closer than ``gap`` seconds joined)."""
    out = np.flatnonzero((np.asarray(x) < lo) | (np.asarray(x) > hi))
    if not len(out):
        return []
    t = np.asarray(t)
    groups = np.split(out, np.flatnonzero(np.diff(t[out]) > gap) + 1)
    return [(float(t[g[0]]), float(t[g[-1]])) for g in groups]


def mark_clipped(ax: Any, t: np.ndarray, series: list[np.ndarray], lo: float, hi: float, label: str,
                 unit: str) -> list[tuple[float, float]]:
    """Set the y range and the y label; shade where any of ``series`` leaves the range and give its peak in
    the label (off the curves); the spans shaded."""
    ax.set_ylim(lo, hi)
    spans = sorted(set(s for x in series for s in clipped_spans(t, x, lo, hi)))
    for a, b in spans:
        ax.axvspan(a, max(b, a + 0.03), color="tab:red", alpha=0.2, linewidth=0, zorder=3)
    if spans:
        peak = max(float(np.nanmax(np.abs(x))) for x in series if np.isfinite(x).any())
        ax.set_ylabel(f"{label}\n(red: clipped, peak {peak:.3g} {unit})", fontsize="small")
    else:
        ax.set_ylabel(label)
    return spans


def seed0(c: Any, task: str, method: str, key: str, period: float | None = None, cols: slice | None = None) -> str:
    """The first seed's value of a metric as ``a / b`` (what a figure draws), ``—`` if missing."""
    runs = c.get("paper", task, method, period)
    r = runs.get(min(runs)) if runs else None
    value = ((r or {}).get("metrics") or {}).get(key)
    if value is None:
        return "—"
    x = np.asarray(value, dtype=float)
    if cols is not None and x.size >= (cols.stop or 0):
        x = x[cols]
    return " / ".join(f"{v:.3g}" for v in x)
