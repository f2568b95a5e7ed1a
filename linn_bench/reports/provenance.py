"""Where a leaderboard row comes from: the reference or your runs, what its configuration overrides, and
the machine its timings were measured on.

A row of yours is shown beside the reference's with what it changes in words (``duration 5 s``,
``plant.payload_kg = 1.0``, ``named heavy``): the leaves of its resolved configuration that differ from
the task × method's default (:func:`linn_bench.experiment.config.resolve` with no overrides), cosmetic
keys (:data:`linn_bench.core.paths.COSMETIC`) left out. A run records its machine in ``result.json``
(``machine``); the reference's runs that predate that record are described by
``reference/machine.json``.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from linn_bench.core import paths
from linn_bench.core.errors import UsageError
from linn_bench.experiment import config
from linn_bench.experiment.summary import describe_machine

#: The most overridden keys a label lists before it says how many more there are.
MAX_WORDS = 6


def _leaves(node: Any, prefix: str = "") -> dict[str, Any]:
    """A configuration's leaves by dotted key (a list is one leaf)."""
    if isinstance(node, Mapping):
        out: dict[str, Any] = {}
        for key, value in node.items():
            out.update(_leaves(value, f"{prefix}{key}."))
        return out
    return {prefix[:-1]: node}


def _short(value: Any) -> Any:
    """Floats to 4 significant digits, inside lists too (a label, not the stored configuration)."""
    if isinstance(value, float):
        return float(f"{value:.4g}")
    if isinstance(value, list):
        return [_short(v) for v in value]
    return value


def _value(value: Any) -> str:
    """A leaf's value for a label: JSON, floats shortened, a list of one repeated value as ``[v] × n``."""
    value = _short(value)
    if isinstance(value, list) and len(value) > 2 and all(v == value[0] for v in value):
        return f"[{json.dumps(value[0], ensure_ascii=False)}] × {len(value)}"
    return json.dumps(value, separators=(", ", ": "), ensure_ascii=False)


def default_config(task: str, method: str) -> dict | None:
    """The resolved configuration of ``task`` × ``method`` with no overrides; None if they are not registered."""
    try:
        return config.resolve(task, method, build_model=False)
    except (UsageError, KeyError):
        return None


def overrides(cfg: Mapping[str, Any] | None, default: Mapping[str, Any] | None) -> list[str]:
    """What ``cfg`` changes against ``default``, in words, sorted by key: ``duration 5 s`` for
    ``episode.duration``, ``key = value`` for any other leaf, ``key removed`` for one it lacks."""
    if not isinstance(cfg, Mapping) or not cfg or not isinstance(default, Mapping):
        return []  # a result without its configuration: its hash is all there is to show
    mine, base = _leaves(paths.identity(dict(cfg))), _leaves(paths.identity(dict(default)))
    words = []
    for key in sorted(set(mine) | set(base)):
        if key in mine and key in base and mine[key] == base[key]:
            continue
        if key not in mine:
            words.append(f"{key} removed")
        elif key == "episode.duration" and isinstance(mine[key], (int, float)):
            words.append(f"duration {mine[key]:g} s")
        else:
            words.append(f"{key} = {_value(mine[key])}")
    return words


def in_words(words: Sequence[str], names: Iterable[str] = ()) -> str:
    """A row's overrides and ``--name`` labels as one phrase (``duration 5 s; named heavy``), or "defaults"."""
    shown = list(words[:MAX_WORDS])
    if len(words) > MAX_WORDS:
        shown.append(f"and {len(words) - MAX_WORDS} more keys")
    shown += [f"named {n}" for n in names]
    return "; ".join(shown) if shown else "defaults"


def reference_machine(results_dir: Path) -> dict[str, Any] | None:
    """The machine ``reference/machine.json`` names, or None when there is none (or it is unreadable)."""
    try:
        record = json.loads(paths.reference_machine_file(results_dir).read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def machine_of(result: Mapping[str, Any], origin: str, fallback: Mapping[str, Any] | None) -> str:
    """The machine of one run's timings, in words: its own record, else (a reference run) ``fallback``."""
    record = result.get("machine")
    if isinstance(record, Mapping) and record:
        return describe_machine(record)
    return describe_machine(fallback) if origin == "reference" else "not recorded"
