"""Resolve the configuration of a run: task defaults, per-method hyperparameters, ``--set`` overrides.

The resolved configuration is a plain JSON dict with the sections ``reference``, ``initial``,
``plant``, ``data``, ``model``, ``train``, ``control``, ``episode``; it is stored in every
``result.json`` and MCAP file, and identifies cached datasets and models.
"""

from __future__ import annotations

import copy
import json
import tomllib
from functools import cache
from importlib import resources
from typing import Any

import numpy as np

import tasks
from linn_bench.data.collect import resolve_data_config
from linn_bench.errors import UsageError
from linn_bench.methods import get_method

#: Keys whose value may be one number for all joints or a list with one number per joint.
PER_JOINT = {"reference.offset", "reference.amplitude", "reference.omega", "reference.phase",
             "initial.q", "initial.qd", "control.Lambda", "control.Kv", "control.eps_N"}
LEAK_MODES = ("zero", "offline")


@cache
def _toml(name: str) -> dict:
    path = resources.files("linn_bench") / "hyperparams" / f"{name}.toml"
    if not path.is_file():
        return {}
    return tomllib.loads(path.read_text())


def hyperparams(method: str, section: str, task: str) -> dict:
    """The ``[task.section]`` table of a method's TOML file (empty if it has none)."""
    spec = get_method(method)
    table = _toml(spec.hyperparams or spec.name).get(task, {})
    if not table and task == "delan_character":
        table = _toml(spec.hyperparams or spec.name).get("two_joint", {})
    return copy.deepcopy(table.get(section, {}))


def control_defaults(task: str, method: str) -> dict:
    """The controller table of ``control.toml`` for this task and method."""
    table = _toml("control")[task]
    spec = get_method(method)
    own = table.get(spec.name, table.get(spec.model_method, {}))
    return {**copy.deepcopy(table["default"]), **copy.deepcopy(own), "adapt": spec.adaptive}


def task_defaults(task: str) -> dict:
    """Reference, initial state, plant and episode defaults of a task (the paper's)."""
    module = tasks.DOMAINS[task]
    n = module.N_JOINTS
    ref = tasks.SinusoidReference.build(n, **module.DEFAULT_REFERENCE)
    return {
        "reference": {"offset": list(ref.offset), "amplitude": list(ref.amplitude), "omega": list(ref.omega),
                      "phase": list(ref.phase)},
        "initial": {"q": list(module.DEFAULT_Q0), "qd": [0.0] * n},
        "plant": {"payload_kg": 0.0, "mass_scale": 1.0, "friction_scale": 1.0},
        "episode": {"duration": tasks.DEFAULT_DURATION, "q_bound": 2 * np.pi, "record": True, "sim_window_s": 0.25},
    }


def resolve(task: str, method: str, overrides: dict[str, Any] | None = None) -> dict:
    """The full configuration of a run of ``method`` on ``task``.

    Args:
        task: a registered arm.
        method: a registered method.
        overrides: dotted keys to values, as given by ``--set``.

    Raises:
        UsageError: for an unknown task, method or key, or a value of the wrong type.
    """
    if task not in tasks.DOMAINS:
        raise UsageError(f"unknown task {task!r}; choose from: {', '.join(tasks.DOMAINS)}")
    spec = get_method(method)
    n = tasks.DOMAINS[task].N_JOINTS
    cfg = task_defaults(task)
    cfg["data"] = resolve_data_config(task, {"preset": "paper"})
    cfg["model"] = hyperparams(spec.model_method, "model", task) if spec.learned else {}
    cfg["train"] = hyperparams(spec.model_method, "train", task) if spec.learned else {}
    cfg["control"] = control_defaults(task, method)
    overrides = dict(overrides or {})
    preset = overrides.pop("data.preset", None)
    if preset is not None:
        cfg["data"] = resolve_data_config(task, {"preset": preset})
        if spec.learned:  # a method's per-preset table, e.g. [three_joint.preset.identifiable.train]
            for section, table in hyperparams(spec.model_method, "preset", task).get(preset, {}).items():
                cfg[section] = {**cfg[section], **table}
    for key, value in overrides.items():
        _set(cfg, key, value, n)
    cfg["data"] = resolve_data_config(task, cfg["data"])
    _check_plant(cfg["plant"])
    _check_period(cfg["control"])
    if cfg["control"]["leak"] not in LEAK_MODES:
        raise UsageError(f"control.leak must be one of: {', '.join(LEAK_MODES)}; got {cfg['control']['leak']!r}")
    return cfg


def _check_plant(plant: dict) -> None:
    try:
        tasks.PlantPerturbation(**plant)
    except ValueError as err:
        raise UsageError(str(err)) from None


def _check_period(control: dict) -> None:
    try:
        tasks.control_substeps(control["period"])
    except ValueError as err:
        raise UsageError(str(err)) from None
    control["period"] = float(control["period"])


def parse_set(items: list[str]) -> dict[str, Any]:
    """Parse ``KEY=VALUE`` strings; VALUE is JSON, or a bare string when it is not valid JSON.

    Raises:
        UsageError: for an item without ``=``.
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise UsageError(f"--set takes KEY=VALUE (VALUE as JSON), got {item!r}")
        try:
            out[key.strip()] = json.loads(raw)
        except json.JSONDecodeError:
            out[key.strip()] = raw
    return out


def _set(cfg: dict, key: str, value: Any, n: int) -> None:
    parts = key.split(".")
    node = cfg
    for depth, part in enumerate(parts[:-1]):
        if not isinstance(node.get(part), dict):
            raise UsageError(f"unknown config key {key!r}; top-level sections: {', '.join(cfg)}")
        node = node[part]
    leaf = parts[-1]
    if leaf not in node:
        where = ".".join(parts[:-1]) or "(top)"
        raise UsageError(f"unknown config key {key!r}; keys of {where}: {', '.join(sorted(node)) or 'none'}")
    node[leaf] = _coerce(key, node[leaf], value, n)


def _coerce(key: str, old: Any, new: Any, n: int) -> Any:
    """Check ``new`` against the type of ``old`` and return it in the stored form."""
    def is_num(x: Any) -> bool:
        return isinstance(x, (int, float)) and not isinstance(x, bool)

    if key in PER_JOINT:
        values = new if isinstance(new, list) else [new]
        if not all(is_num(v) for v in values) or len(values) not in (1, n):
            raise UsageError(f"{key} takes one number or a list of {n} numbers, got {json.dumps(new)}")
        return [float(v) for v in values] * (n if len(values) == 1 else 1)
    if isinstance(old, bool):
        if not isinstance(new, bool):
            raise UsageError(f"{key} takes true or false, got {json.dumps(new)}")
        return new
    if is_num(old):
        if not is_num(new):
            raise UsageError(f"{key} takes a number, got {json.dumps(new)}")
        return int(new) if isinstance(old, int) and float(new).is_integer() else float(new) if isinstance(old, float) else new
    if isinstance(old, str):
        if not isinstance(new, str):
            raise UsageError(f"{key} takes a string, got {json.dumps(new)}")
        return new
    if isinstance(old, list):
        if not isinstance(new, list) or (old and all(is_num(v) for v in _flat(old)) and not all(is_num(v) for v in _flat(new))):
            raise UsageError(f"{key} takes a list like {json.dumps(old)}, got {json.dumps(new)}")
        return new
    if old is None:
        return new
    raise UsageError(f"{key} cannot be set from the command line")


def _flat(x: Any) -> list:
    return [y for v in x for y in _flat(v)] if isinstance(x, list) else [x]
