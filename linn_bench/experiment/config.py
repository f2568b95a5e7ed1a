"""Resolve the configuration of a run: task defaults, per-method hyperparameters, ``--set`` overrides.

The resolved configuration is a plain JSON dict with the sections ``reference``, ``initial``,
``plant``, ``data``, ``model``, ``train``, ``control``, ``episode`` (and ``sensor`` when a run sets a
sensor option); it is stored in every ``result.json`` and MCAP file, and identifies cached datasets
and models. The keys of a real arm's sensors, actuators and disturbances
(:mod:`linn_bench.sim.plant_options`) appear in it only where they differ from their defaults.
"""

from __future__ import annotations

import copy
import json
import math
import tomllib
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

import tasks
from linn_bench.core.checks import check_joints, check_range
from linn_bench.core.checks import is_num as _is_num
from linn_bench.core.checks import show as _show
from linn_bench.core.errors import UsageError
from linn_bench.data.collect import resolve_data_config
from linn_bench.data.presets import default_data_config
from linn_bench.experiment import applies
from linn_bench.methods.protocol import Method
from linn_bench.methods.registry import all_methods, get_method
from linn_bench.models.base import AdaptiveControlModel
from linn_bench.sim import plant_options
from linn_bench.training import warmstart
from linn_bench.training.train import resolve_train_config
from tasks.arm import Arm

#: Keys whose value may be one number for all joints or a list with one number per joint.
PER_JOINT = {"reference.offset", "reference.amplitude", "reference.omega", "reference.phase",
             "initial.q", "initial.qd", "control.Lambda", "control.Kv", "control.eps_N",
             *plant_options.PER_JOINT_KEYS}
LEAK_MODES = ("zero", "offline")


@cache
def _toml(name: str) -> dict:
    path = resources.files("linn_bench") / "hyperparams" / f"{name}.toml"
    if not path.is_file():
        return {}
    return tomllib.loads(path.read_text())


@cache
def _toml_file(path: Path) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as err:
        raise UsageError(f"cannot read the hyperparams file {path} ({err})") from None


def method_defaults(spec: Method) -> dict:
    """The whole TOML document of a method's defaults: its own file (a plugin) or a built-in one."""
    path = spec.hyperparams_path
    return _toml_file(path) if path is not None else _toml(str(spec.hyperparams or spec.name))


def hyperparams(method: str | Method, section: str, task: str, named: str | None = None) -> dict:
    """The ``[task.section]`` table of a method's TOML file (empty if it has none); see :func:`_hyperparams`."""
    return _hyperparams(get_method(method), section, task, named)


def _hyperparams(spec: Method, section: str, task: str, named: str | None = None) -> dict:
    """The ``[task.section]`` table of a method's TOML file (empty if it has none).

    ``named``: a named configuration, the tables ``[<named>.<task>.<section>]`` of the same file
    (e.g. ``lnn``'s ``reference``); None or the default tables' own ``model.config`` gives those.

    Raises:
        UsageError: for a name the file does not define.
    """
    doc = method_defaults(spec)
    base = _base_arm(task)
    if named is not None and named != _table(doc, task, base).get("model", {}).get("config"):
        names = [k for k, v in doc.items() if isinstance(v, dict) and k not in tasks.DOMAINS and k not in DATASET_BASE]
        if named not in names:
            raise UsageError(f"unknown model.config {named!r} for {spec.name}; choose from: "
                             f"{', '.join(names) or 'none (it has no named configurations)'}")
        doc = doc[named]
    return copy.deepcopy(_table(doc, task, base).get(section, {}))


#: External datasets with tables of their own in the TOMLs, and the arm whose tables they fall back to.
DATASET_BASE = {"delan_character": "two_joint"}


def _base_arm(task: str) -> str | None:
    """The arm whose TOML tables ``task`` falls back to (an arm's ``hyperparams_from``)."""
    if task in DATASET_BASE:
        return DATASET_BASE[task]
    arm = tasks.ARMS.get(task)
    return arm.hyperparams_from if arm is not None else None


def _table(doc: dict, task: str, base: str | None) -> dict:
    """``doc[task]``; for an arm with a base, its own tables merged over the base's key by key.

    An external dataset with tables of its own uses them alone (the base only when it has none).
    """
    own = doc.get(task, {})
    if base is None or (own and task in DATASET_BASE):
        return own
    merged = copy.deepcopy(doc.get(base, {}))
    for section, table in own.items():
        merged[section] = {**merged.get(section, {}), **table} if isinstance(table, dict) else table
    return merged


def control_defaults(arm: Arm, spec: Method) -> dict:
    """The controller defaults of this arm and method: the arm's own (``tasks.arm.Arm.control``) or
    its tables in ``control.toml`` (the paper's gains), then the method's own ``control`` tables."""
    table = arm.control if arm.control is not None else _toml("control")[arm.name]
    own = table.get(spec.name, table.get(spec.model_method, {}))
    doc = method_defaults(spec)  # a method's own controller settings, e.g. slotine-li's
    method_own = {**doc.get("control", {}), **doc.get(arm.name, {}).get("control", {})}
    return {**copy.deepcopy(table["default"]), **copy.deepcopy(own), **copy.deepcopy(method_own),
            "adapt": spec.adaptive}


def task_defaults(arm: Arm) -> dict:
    """Reference, initial state, plant and episode defaults of an arm (the paper's)."""
    n = arm.n_joints
    ref = tasks.SinusoidReference.build(n, **arm.reference)
    return {
        "reference": {"offset": list(ref.offset), "amplitude": list(ref.amplitude), "omega": list(ref.omega),
                      "phase": list(ref.phase)},
        "initial": {"q": list(arm.q0), "qd": [0.0] * n},
        "plant": {"payload_kg": 0.0, "mass_scale": 1.0, "friction_scale": 1.0},
        "episode": {"duration": tasks.DEFAULT_DURATION, "q_bound": 2 * np.pi, "record": True, "sim_window_s": 0.25},
    }


def resolve(task: str | Arm, method: str | Method, overrides: dict[str, Any] | None = None,
            build_model: bool = True) -> dict:
    """The full configuration of a run of ``method`` on ``task``, checked whole (see :func:`validate`).

    Every ``--set`` key that is unknown or of the wrong type is reported, all of them in one line,
    before the whole configuration is checked.

    Args:
        task: an arm, or the name of a registered one.
        method: a method, or the name of a registered one (or of a plugin).
        overrides: dotted keys to values, as given by ``--set``.
        build_model: also build the (untrained) model from the ``model`` section, so that every
            model option is checked by the builder that will use it. Only the leaderboard, which
            resolves the defaults, turns it off.

    Raises:
        UsageError: for an unknown task, method or key, or a value of the wrong type or out of range,
            naming the key and what is allowed.
    """
    arm = task if isinstance(task, Arm) else tasks.get_arm(task)
    spec = get_method(method)
    task = arm.name
    model_spec = get_method(spec.model_method) if spec.learned and spec.trained_as else spec
    n = arm.n_joints
    cfg = task_defaults(arm)
    overrides = dict(overrides or {})
    if not spec.learned:
        applies.refuse_model_keys(spec, overrides)
    named = overrides.pop("model.config", None)
    named = None if named is None or not spec.learned else str(named)
    cfg["model"] = _hyperparams(model_spec, "model", task, named) if spec.learned else {}
    cfg["train"] = _hyperparams(model_spec, "train", task, named) if spec.learned else {}
    cfg["control"] = control_defaults(arm, spec)
    preset = overrides.pop("data.preset", None)
    cfg["data"] = default_data_config(task, None if preset is None else str(preset))
    if preset is not None and spec.learned:  # a method's per-preset table, e.g. [three_joint.preset.identifiable.train]
        for section, table in _hyperparams(model_spec, "preset", task).get(preset, {}).items():
            cfg[section] = {**cfg[section], **table}
    plant_options.add_defaults(cfg, n)  # the late keys, so that --set finds them; left out again below
    errors = []
    for key, value in overrides.items():
        try:
            _set(cfg, key, value, n)
        except UsageError as err:
            errors.append(str(err))
    if errors:
        raise UsageError(errors[0] if len(errors) == 1 else f"{len(errors)} bad --set keys: " + "; ".join(errors))
    cfg["data"] = resolve_data_config(task, cfg["data"])
    _check_period(cfg["control"])  # first: the duration check below is in control periods
    model = validate(arm, spec, cfg, build_model=build_model)
    applies.check_applies(spec, cfg, set(overrides))
    plant_options.strip_defaults(cfg)  # a late key at its default stays out of the config and its hash
    # a warm start's checkpoint: checked whole, its canonical path and SHA-256 enter the config (and its hash)
    warmstart.resolve_init(cfg, task, n, spec.model_method, model.config() if model is not None else None)
    return cfg


#: The longest episode a run accepts (s).
MAX_DURATION = 600.0
#: Sane bounds on the controller's settings: (low, high, low included). A gain outside them is a typo
#: (or an overflow waiting to happen, e.g. kappa = 1e300 in the update law's leak).
CONTROL_RANGES: dict[str, tuple[float, float, bool]] = {
    "Lambda": (0.0, 1e4, False), "Kv": (0.0, 1e6, False), "eps_N": (0.0, 1e6, True),
    "gamma": (0.0, 1e3, False), "f": (0.0, 1e6, True), "kappa": (0.0, 1e3, True),
    "normalize_mu": (0.0, 1e6, True), "guess_mass_scale": (0.0, 10.0, False),
}
#: Model options that are sizes, with their least value; lists of sizes are layer widths (each >= 1).
MODEL_SIZES = {"width": 1, "depth": 1, "V": 1, "hidden": 1, "base_hidden": 1, "cg_hidden": 1}
#: Model options that are real numbers: (low, high, low included).
MODEL_RANGES: dict[str, tuple[float, float, bool]] = {
    "diagonal_epsilon": (0.0, 1e3, False), "diagonal_shift": (-1e3, 1e3, True), "damping": (0.0, 1e3, True),
    "diag_min": (0.0, 1e3, True),
}
#: Largest control period accepted (s); ``control.period`` must be a multiple of the physics step.
MAX_CONTROL_PERIOD = 1.0


def _check_finite(node: Any, key: str) -> None:
    """Every number anywhere in ``node`` must be finite (NaN and infinities are refused)."""
    if isinstance(node, dict):
        for k, v in node.items():
            _check_finite(v, f"{key}.{k}" if key else k)
    elif isinstance(node, list):
        if any(_is_num(v) and not math.isfinite(v) for v in _flat(node)):
            raise UsageError(f"{key} must hold finite numbers (NaN and infinities are not allowed), got {_show(node)}")
    elif _is_num(node) and not math.isfinite(node):
        raise UsageError(f"{key} must be finite (NaN and infinities are not allowed), got {_show(node)}")


def _check_plant(plant: dict) -> None:
    for key in ("payload_kg", "mass_scale", "friction_scale"):
        if not _is_num(plant.get(key)):
            raise UsageError(f"plant.{key} must be a number, got {_show(plant.get(key))}")
    try:
        tasks.PlantPerturbation(**plant)
    except (ValueError, TypeError) as err:
        raise UsageError(str(err)) from None
    check_range("plant.payload_kg", plant["payload_kg"], 0.0, 1e3)
    check_range("plant.mass_scale", plant["mass_scale"], 0.0, 1e3, lo_closed=False)
    check_range("plant.friction_scale", plant["friction_scale"], 0.0, 1e3)


def control_period(cfg: dict) -> float:
    """The run's control period: ``control.period`` when the configuration has it, else the task constant."""
    default = getattr(tasks, "DEFAULT_CONTROL_PERIOD", None) or getattr(tasks, "CONTROL_PERIOD")
    return float(cfg.get("control", {}).get("period", default))


def validate(task: str | Arm, method: str | Method, cfg: dict, build_model: bool = True):
    """Check a resolved configuration whole, before any data is collected or any model trained.

    Every number must be finite; per-joint values have one entry per joint; ranges: see
    :data:`CONTROL_RANGES`, :data:`MAX_DURATION` and the data checks of
    :func:`linn_bench.data.collect.check_data_config`. The ``model`` and ``train`` sections are
    checked by building the model and resolving the train options; ``control.adapt = true`` needs a
    model that adapts online. The initial state and the reference must lie inside the arm's joint
    ranges (:func:`linn_bench.experiment.applies.check_state`).

    Returns:
        The (untrained) model the ``model`` section builds, or None (no learned model, or not built).

    Raises:
        UsageError: one line naming the key and what is allowed.
    """
    arm = task if isinstance(task, Arm) else tasks.get_arm(task)
    spec = get_method(method)
    n = arm.n_joints
    _check_episode(cfg["episode"], control_period(cfg))
    _check_finite(cfg, "")
    for key in sorted(PER_JOINT):
        section, leaf = key.split(".")
        if leaf in cfg.get(section, {}):
            check_joints(key, cfg[section][leaf], n)
    _check_control(cfg["control"], n)
    _check_plant(cfg["plant"])
    plant_options.check(cfg, n)
    _check_reference(cfg)
    applies.check_state(arm, cfg)
    return _check_model(arm.name, spec, cfg, n) if build_model else None


def _check_episode(episode: dict, period: float) -> None:
    d = episode["duration"]
    if not (_is_num(d) and math.isfinite(d) and period - 1e-12 <= d <= MAX_DURATION):
        raise UsageError(f"episode.duration (--duration) must be a number of seconds in [{period:g}, {MAX_DURATION:g}] "
                         f"(one control step to {MAX_DURATION:g} s), got {_show(d)}")
    check_range("episode.q_bound", episode["q_bound"], 0.0, 1e3, lo_closed=False)
    check_range("episode.sim_window_s", episode["sim_window_s"], 0.0, MAX_DURATION, lo_closed=False)
    if not isinstance(episode.get("record"), bool):
        raise UsageError(f"episode.record must be true or false, got {_show(episode.get('record'))}")


def _check_control(control: dict, n: int) -> None:
    for key, (lo, hi, closed) in CONTROL_RANGES.items():
        if key not in control:
            continue
        if key in ("Lambda", "Kv", "eps_N"):
            check_joints(f"control.{key}", control[key], n, lo, hi, closed)
        else:
            check_range(f"control.{key}", control[key], lo, hi, closed)
    for key in ("robust", "adapt"):
        if not isinstance(control.get(key), bool):
            raise UsageError(f"control.{key} must be true or false, got {_show(control.get(key))}")
    if control["leak"] not in LEAK_MODES:
        raise UsageError(f"control.leak must be one of: {', '.join(LEAK_MODES)}; got {control['leak']!r}")
    if "period" in control:
        period, step = control["period"], tasks.PHYSICS_TIMESTEP
        ok = (_is_num(period) and math.isfinite(period) and step - 1e-12 <= period <= MAX_CONTROL_PERIOD
              and abs(period / step - round(period / step)) < 1e-6)
        if not ok:
            raise UsageError(f"control.period must be a positive multiple of the {step:g} s physics step, "
                             f"at most {MAX_CONTROL_PERIOD:g} s, got {_show(period)}")


def _check_reference(cfg: dict) -> None:
    check_joints("reference.omega", cfg["reference"]["omega"], len(cfg["reference"]["omega"]), 0.0, 1e3)


def _check_model(task: str, spec: Method, cfg: dict, n: int):
    """Build the model and resolve the train options, so that every option is checked up front; the model or None."""
    method = spec.name
    adapt = cfg["control"]["adapt"]
    if not spec.learned:
        if cfg["model"] or cfg["train"]:
            raise UsageError(f"method {method!r} has no learned model; it takes no model.* or train.* options")
        if adapt and not spec.adaptive:
            raise UsageError(f"control.adapt = true needs a model that adapts online; {method!r} has none "
                             f"(adaptive methods: {', '.join(m for m in _adaptive_methods())})")
        return None
    model = check_learned(task, spec, cfg["model"], cfg["train"], n)
    if adapt and not isinstance(model.control_model(), AdaptiveControlModel):
        raise UsageError(f"control.adapt = true needs a model that adapts online; {method!r} does not "
                         f"(adaptive methods: {', '.join(_adaptive_methods())})")
    return model


def check_learned(task: str, method: str | Method, model_cfg: dict, train_cfg: dict, n: int):
    """Check a learned method's ``model`` and ``train`` options; return the (untrained) model built from them.

    Raises:
        UsageError: naming the option and what is allowed.
    """
    _check_finite({"model": model_cfg, "train": train_cfg}, "")
    arm = tasks.ARMS.get(task)  # None for an external dataset (identify)
    features = model_cfg.get("features")
    if arm is not None and isinstance(features, str) and features not in arm.feature_sets:
        raise UsageError(f"model.features {features!r} is not defined for {task}; choose from: "
                         f"{', '.join(arm.feature_sets)}")
    model = build_model_config(task, method, model_cfg, n)

    train = resolve_train_config(train_cfg)
    if train["solver"] == "lstsq" and not getattr(model, "linear_in_weights", False):
        raise UsageError(f"train.solver 'lstsq' needs a model linear in its weights; {get_method(method).name} with these "
                         f"model options is not (use train.solver = \"adam\")")
    return model


def _adaptive_methods() -> list[str]:
    return [m.name for m in all_methods().values() if m.adaptive]


def build_model_config(task: str, method: str | Method, model_cfg: dict, n: int):
    """Build ``method``'s untrained model from ``model_cfg``: the check of every model option.

    Raises:
        UsageError: naming the option the builder refused and what it allows.
    """
    spec = get_method(method)
    for key, value in model_cfg.items():
        if key in MODEL_SIZES:
            low = MODEL_SIZES[key]
            if isinstance(value, list):
                if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 1 for v in value):
                    raise UsageError(f"model.{key} must be a list of positive integers (layer widths), got {_show(value)}")
            else:
                check_range(f"model.{key}", value, low, 4096, True, True)
        elif key in MODEL_RANGES:
            check_range(f"model.{key}", value, *MODEL_RANGES[key])
    try:
        return spec.make_model(task, n, model_cfg)
    except UsageError:
        raise
    except (ValueError, TypeError, KeyError, RuntimeError, ArithmeticError) as err:
        message = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        key = next((k for k in sorted(model_cfg, key=len, reverse=True) if k in message), None)
        where = f"model.{key}" if key else f"the model options of {spec.name}"
        raise UsageError(f"{where}: {message}") from None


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
