"""The configuration keys of a real arm's sensors, actuators and disturbances (issue 24), and their checks.

Keys (defaults in brackets; "per joint": one number or a list of one per joint):

``sensor.*``, what the controller reads:
    ``noise_q`` [0]: std. dev. of Gaussian noise on q (rad), per joint;
    ``noise_qd`` [0]: the same on q̇ (rad/s), per joint (read from the physics only);
    ``resolution_q`` [0]: encoder resolution (rad per count), per joint, 0 = exact;
    ``qd_from`` ["physics"]: ``"physics"`` or ``"difference"`` (backward difference of the measured q);
    ``qd_filter_s`` [0]: time constant of a first-order low-pass filter on the measured q̇ (s), 0 = none;
    ``delay_steps`` [0]: sensor delay (physics steps, MuJoCo's native delay);
    ``saturation_told`` [false]: the controller is told when the actuators' limits cut its command.
``plant.*``, what the arm does (beside ``payload_kg``, ``mass_scale``, ``friction_scale``):
    ``payload_step_kg`` [0] at ``payload_step_s`` [0]; ``actuator_delay_steps`` [0];
    ``disturbance`` ["none"], ``disturbance_nm`` [0] per joint, ``disturbance_start_s`` [0],
    ``disturbance_width_s`` [0.05] (impulse), ``disturbance_hz`` [1.0] (sinusoid)
    (:class:`tasks.plant.PlantPerturbation`).
``control.deadzone`` [0]: the update law pauses while ``‖s‖`` is at most this (a dead-zone on s).

These keys came after the configuration hash was fixed: :func:`strip_defaults` leaves each of them
out of a resolved configuration while it holds its default, so every configuration that sets none of
them has the dict and hash it had before (``tests/data/configs_before_spec.json``); a run that sets
one records it. Readers take the defaults for what is absent (:func:`late_value`).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

from linn_bench.core.checks import check_joints, check_range
from linn_bench.core.checks import show as _show
from linn_bench.core.errors import UsageError
from tasks.plant import DISTURBANCES, MAX_DELAY_STEPS, PlantPerturbation

#: ``plant`` keys of the static perturbation (part of every configuration).
STATIC_PLANT_KEYS = ("payload_kg", "mass_scale", "friction_scale")
#: Ways of getting the measured q̇ (``sensor.qd_from``).
QD_SOURCES = ("physics", "difference")
#: The late keys by section, with their defaults (a per-joint key's default is one number for every joint).
LATE_DEFAULTS: dict[str, dict[str, Any]] = {
    "sensor": {"noise_q": 0.0, "noise_qd": 0.0, "resolution_q": 0.0, "qd_from": "physics", "qd_filter_s": 0.0,
               "delay_steps": 0, "saturation_told": False},
    "plant": {f.name: f.default for f in dataclasses.fields(PlantPerturbation) if f.name not in STATIC_PLANT_KEYS},
    "control": {"deadzone": 0.0},
}
#: Late keys that take one number per joint.
PER_JOINT_KEYS = ("sensor.noise_q", "sensor.noise_qd", "sensor.resolution_q", "plant.disturbance_nm")
#: Keys of the disturbance that only some kinds use.
KIND_KEYS = {"disturbance_width_s": ("impulse",), "disturbance_hz": ("sinusoid",)}


def _default(section: str, key: str, n: int) -> Any:
    value = LATE_DEFAULTS[section][key]
    return [float(value)] * n if f"{section}.{key}" in PER_JOINT_KEYS else value


def add_defaults(cfg: dict, n: int) -> None:
    """Give ``cfg`` every late key it lacks, at its default (a per-joint key as a list of ``n``), in place."""
    for section, keys in LATE_DEFAULTS.items():
        table = cfg.setdefault(section, {})
        for key in keys:
            if key not in table:
                table[key] = _default(section, key, n)


def is_default(section: str, key: str, value: Any) -> bool:
    """True when ``value`` is the late key's default (for a per-joint key: on every joint)."""
    default = LATE_DEFAULTS[section][key]
    values = value if f"{section}.{key}" in PER_JOINT_KEYS and isinstance(value, list) else [value]
    return all(v == default and isinstance(v, bool) == isinstance(default, bool) for v in values)


def strip_defaults(cfg: dict) -> None:
    """Remove every late key that holds its default, and a ``sensor`` section left empty, in place."""
    for section, keys in LATE_DEFAULTS.items():
        table = cfg.get(section)
        if not isinstance(table, dict):
            continue
        for key in keys:
            if key in table and is_default(section, key, table[key]):
                del table[key]
    if not cfg.get("sensor"):
        cfg.pop("sensor", None)


def late_value(cfg: dict, section: str, key: str, n: int | None = None) -> Any:
    """A late key's value in ``cfg``, its default when absent (per-joint keys as a list when ``n`` is given)."""
    table = cfg.get(section) or {}
    if key in table:
        return copy.deepcopy(table[key])
    return _default(section, key, n) if n is not None else LATE_DEFAULTS[section][key]


def lookup(cfg: dict, key: str) -> Any:
    """The value of the late key ``key`` (dotted) in ``cfg``, its default when absent (a per-joint key
    as a list, one entry per joint of ``initial.q``); None for a key that is not a late one."""
    section, _, leaf = key.partition(".")
    if leaf not in LATE_DEFAULTS.get(section, {}):
        return None
    return late_value(cfg, section, leaf, len((cfg.get("initial") or {}).get("q") or [0]))


def sensor_options(cfg: dict, n: int) -> dict[str, Any]:
    """The whole ``sensor`` section of ``cfg``, defaults filled in (per-joint keys as lists of ``n``)."""
    return {key: late_value(cfg, "sensor", key, n) for key in LATE_DEFAULTS["sensor"]}


def perturbation(cfg: dict) -> PlantPerturbation:
    """The plant of ``cfg`` (its ``plant`` section, late keys at their defaults where absent)."""
    return PlantPerturbation(**cfg["plant"])


def _filled(cfg: dict, n: int) -> dict:
    """A copy of ``cfg`` with every late key (:func:`add_defaults`)."""
    out = copy.deepcopy(cfg)
    add_defaults(out, n)
    return out


def check(cfg: dict, n: int) -> None:
    """Check the late keys of a configuration (those it lacks are at their defaults).

    Raises:
        UsageError: one line naming the key and what is allowed.
    """
    cfg = _filled(cfg, n)
    sensor, plant, control = cfg["sensor"], cfg["plant"], cfg["control"]
    period, duration = float(control["period"]), float(cfg["episode"]["duration"])
    for key, hi in (("noise_q", 1.0), ("noise_qd", 100.0), ("resolution_q", 1.0)):
        check_joints(f"sensor.{key}", sensor[key], n, 0.0, hi)
    if sensor["qd_from"] not in QD_SOURCES:
        raise UsageError(f"sensor.qd_from must be one of: {', '.join(QD_SOURCES)}; got {_show(sensor['qd_from'])}")
    check_range("sensor.qd_filter_s", sensor["qd_filter_s"], 0.0, 10.0)
    check_range("sensor.delay_steps", sensor["delay_steps"], 0, MAX_DELAY_STEPS, integer=True)
    check_range("plant.actuator_delay_steps", plant["actuator_delay_steps"], 0, MAX_DELAY_STEPS, integer=True)
    if not isinstance(sensor["saturation_told"], bool):
        raise UsageError(f"sensor.saturation_told must be true or false, got {_show(sensor['saturation_told'])}")
    check_range("control.deadzone", control["deadzone"], 0.0, 1e3)
    check_range("plant.payload_step_kg", plant["payload_step_kg"], -1e3, 1e3)
    check_range("plant.payload_step_s", plant["payload_step_s"], 0.0, duration)
    steps = plant["payload_step_s"] / period
    if abs(steps - round(steps)) > 1e-6:
        raise UsageError(f"plant.payload_step_s must be a whole number of control periods ({period:g} s), "
                         f"got {_show(plant['payload_step_s'])}")
    if plant["disturbance"] not in DISTURBANCES:
        raise UsageError(f"plant.disturbance must be one of: {', '.join(DISTURBANCES)}; "
                         f"got {_show(plant['disturbance'])}")
    check_joints("plant.disturbance_nm", plant["disturbance_nm"], n, -1e4, 1e4)
    check_range("plant.disturbance_start_s", plant["disturbance_start_s"], 0.0, duration)
    check_range("plant.disturbance_width_s", plant["disturbance_width_s"], 0.0, duration, lo_closed=False)
    check_range("plant.disturbance_hz", plant["disturbance_hz"], 0.0, 500.0, lo_closed=False)


def refuse_unused(cfg: dict, keys: set[str], n: int) -> None:
    """Refuse a late key that was set (``keys``: the ``--set`` keys) but would change nothing.

    Raises:
        UsageError: naming the key and what it needs.
    """
    cfg = _filled(cfg, n)
    sensor, plant = cfg["sensor"], cfg["plant"]
    kind = plant["disturbance"]
    for key in [k for k in keys if k.startswith("plant.disturbance_")]:
        leaf = key.split(".", 1)[1]
        if kind == "none":
            raise UsageError(f"{key} does not apply: there is no disturbance (plant.disturbance = \"none\"; "
                             f"choose one of: {', '.join(DISTURBANCES[1:])})")
        if leaf in KIND_KEYS and kind not in KIND_KEYS[leaf]:
            raise UsageError(f"{key} does not apply to plant.disturbance = {kind!r} (only to: "
                             f"{', '.join(KIND_KEYS[leaf])})")
    if kind != "none" and not any(v != 0 for v in plant["disturbance_nm"]):
        raise UsageError(f"plant.disturbance = {kind!r} needs a magnitude: set plant.disturbance_nm (N m, per joint)")
    if "plant.payload_step_s" in keys and plant["payload_step_kg"] == 0:
        raise UsageError("plant.payload_step_s does not apply: there is no payload step (set plant.payload_step_kg)")
    if "sensor.noise_qd" in keys and sensor["qd_from"] == "difference":
        raise UsageError("sensor.noise_qd does not apply with sensor.qd_from = \"difference\" (the measured q̇ is "
                         "then the difference of the measured q; its noise comes from sensor.noise_q)")


def is_active(cfg: dict) -> bool:
    """True when ``cfg`` sets any sensor option (the controller then reads a measured state)."""
    return bool(cfg.get("sensor"))
