"""The Foxglove layout shipped with linn-bench: the arm in 3-D beside q vs q_d, τ, s and p̂ vs p.

``foxglove_layout.json`` (beside this module) is a Foxglove layout (Layouts → Import from file): a 3-D
panel showing ``/scene`` (the arm's shapes) posed by ``/tf`` (the link frames), and four time-series
plots: ``/joint_state.q[j]`` with ``/reference.q[j]``, ``/command.tau[j]``, ``/sliding.s[j]`` and
``/model.p_hat[j]`` with ``/model.p[j]``, for joints ``j`` = 0..6 (the largest arm has seven; an arm
with fewer joints leaves the extra series empty). docs/recordings.md says how to open a recording
with it.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

LAYOUT_FILE = "foxglove_layout.json"


def layout_path() -> Path:
    """Where the installed Foxglove layout file is."""
    return Path(str(resources.files("linn_bench.viewer") / LAYOUT_FILE))


def layout() -> dict:
    """The Foxglove layout, parsed."""
    return json.loads(layout_path().read_text(encoding="utf-8"))


def plotted_paths(data: dict | None = None) -> list[str]:
    """Every message path the layout's plots show (``/topic.field[j]``)."""
    data = layout() if data is None else data
    return [path["value"] for panel_id, config in data["configById"].items() if panel_id.startswith("Plot!")
            for path in config.get("paths", [])]
