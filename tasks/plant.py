"""The plant an episode runs on: the nominal arm changed by a :class:`PlantPerturbation`.

Static changes (a payload at the tip, link masses and joint friction scaled) are applied to the model
once, when it is built. The options of a real arm (issue 24) are applied with MuJoCo's own machinery:

* an actuator delay of ``k`` physics steps is MuJoCo's native one (``nsample = k``, ``delay = k``
  physics steps, zero-order hold on every motor): the joint gets at physics step ``j`` the command
  of step ``j − k``, and nothing before the first command arrives;
* delayed joint sensors (a ``jointpos`` and a ``jointvel`` sensor per joint, ``nsample = delay = k``
  physics steps): after a step, ``sensordata`` holds the state of ``k`` physics steps ago (the
  history starts filled with the initial state, :func:`fill_sensor_history`);
* a payload step (:func:`payload_step`) changes the tip's mass during the episode;
* external disturbance torques are MuJoCo's ``qfrc_applied``, set at every physics step by
  :func:`tasks.common.physics_stepper` (their time series: :mod:`linn_bench.sim.disturbances`).

This module is physics only.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import mujoco
import numpy as np
from dm_control.mujoco import wrapper

#: The kinds of external disturbance torque (``plant.disturbance``).
DISTURBANCES = ("none", "impulse", "step", "noise", "sinusoid")
#: The longest actuator or sensor delay, in physics steps (1 s at the 1 ms step).
MAX_DELAY_STEPS = 1000
#: Name prefixes of the delayed joint sensors this module adds to a model.
SENSOR_Q, SENSOR_QD = "linn_bench_q_", "linn_bench_qd_"


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@dataclasses.dataclass(frozen=True)
class PlantPerturbation:
    """Changes to the nominal plant: the ``plant`` section of a run's configuration.

    Attributes:
        payload_kg: point mass added at the tip site.
        mass_scale: factor on every moving link's mass and inertia.
        friction_scale: factor on every joint's Coulomb friction.
        payload_step_kg: mass added to (negative: taken from) the tip's payload at ``payload_step_s``.
        payload_step_s: when the payload changes (s).
        actuator_delay_steps: physics steps between a command and the torque it produces.
        disturbance: the external torque's kind, one of :data:`DISTURBANCES`.
        disturbance_nm: its magnitude per joint (N m; the standard deviation of ``noise``).
        disturbance_start_s: when it starts (s).
        disturbance_width_s: how long an ``impulse`` lasts (s).
        disturbance_hz: a ``sinusoid``'s frequency (Hz).
    """

    payload_kg: float = 0.0
    mass_scale: float = 1.0
    friction_scale: float = 1.0
    payload_step_kg: float = 0.0
    payload_step_s: float = 0.0
    actuator_delay_steps: int = 0
    disturbance: str = "none"
    disturbance_nm: float | Sequence[float] = 0.0
    disturbance_start_s: float = 0.0
    disturbance_width_s: float = 0.05
    disturbance_hz: float = 1.0

    def __post_init__(self) -> None:
        if not np.isfinite(self.payload_kg) or self.payload_kg < 0:
            raise ValueError(f"plant.payload_kg must be a finite number >= 0, got {self.payload_kg}")
        if not np.isfinite(self.mass_scale) or self.mass_scale <= 0:
            raise ValueError(f"plant.mass_scale must be a finite number > 0, got {self.mass_scale}")
        if not np.isfinite(self.friction_scale) or self.friction_scale < 0:
            raise ValueError(f"plant.friction_scale must be a finite number >= 0, got {self.friction_scale}")
        if not _finite(self.payload_step_kg) or self.payload_kg + self.payload_step_kg < 0:
            raise ValueError(f"plant.payload_step_kg must be a finite number >= -plant.payload_kg (the payload "
                             f"cannot become negative), got {self.payload_step_kg}")
        for key in ("payload_step_s", "disturbance_start_s"):
            value = getattr(self, key)
            if not _finite(value) or value < 0:
                raise ValueError(f"plant.{key} must be a finite number of seconds >= 0, got {value!r}")
        for key in ("disturbance_width_s", "disturbance_hz"):
            value = getattr(self, key)
            if not _finite(value) or value <= 0:
                raise ValueError(f"plant.{key} must be a finite number > 0, got {value!r}")
        delay = self.actuator_delay_steps
        if isinstance(delay, bool) or not isinstance(delay, int) or not 0 <= delay <= MAX_DELAY_STEPS:
            raise ValueError(f"plant.actuator_delay_steps must be a whole number of physics steps in "
                             f"[0, {MAX_DELAY_STEPS}], got {delay!r}")
        if self.disturbance not in DISTURBANCES:
            raise ValueError(f"plant.disturbance must be one of: {', '.join(DISTURBANCES)}; got {self.disturbance!r}")
        magnitude = np.atleast_1d(np.asarray(self.disturbance_nm, dtype=float))
        if magnitude.ndim != 1 or not np.all(np.isfinite(magnitude)):
            raise ValueError(f"plant.disturbance_nm must be finite numbers (N m), got {self.disturbance_nm!r}")

    @property
    def is_nominal(self) -> bool:
        """True when the model built at the start is the nominal arm's (no static change)."""
        return self.payload_kg == 0.0 and self.mass_scale == 1.0 and self.friction_scale == 1.0

    @property
    def has_payload_step(self) -> bool:
        """True when the payload changes during the episode."""
        return self.payload_step_kg != 0.0

    @property
    def has_disturbance(self) -> bool:
        """True when an external torque acts on the arm."""
        return self.disturbance != "none" and bool(np.any(np.asarray(self.disturbance_nm, dtype=float) != 0.0))

    def apply(self, physics) -> None:
        """Apply the static changes to the MuJoCo model in place (the episode's options are not static)."""
        if self.is_nominal:
            return
        model = physics.model.ptr
        moving = np.arange(1, model.nbody)
        model.body_mass[moving] *= self.mass_scale
        model.body_inertia[moving] *= self.mass_scale
        model.dof_frictionloss[:] *= self.friction_scale
        if self.payload_kg > 0:
            add_point_mass(model, site_name="tip", mass=self.payload_kg)
        mujoco.mj_setConst(model, physics.data.ptr)
        physics.forward()


def add_point_mass(model, site_name: str, mass: float) -> None:
    """Lump a point mass at a site into the inertia of the site's body (parallel-axis theorem)."""
    site = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site_name)
    body = int(model.site_bodyid[site])
    m0 = float(model.body_mass[body])
    c0 = model.body_ipos[body].copy()
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.body_iquat[body])
    rot = rot.reshape(3, 3)
    inertia0 = rot @ np.diag(model.body_inertia[body]) @ rot.T  # about c0, in the body frame
    p = model.site_pos[site].copy()
    m = m0 + mass
    c = (m0 * c0 + mass * p) / m

    def shift(inertia: np.ndarray, mass_: float, d: np.ndarray) -> np.ndarray:
        return inertia + mass_ * (float(d @ d) * np.eye(3) - np.outer(d, d))

    inertia = shift(inertia0, m0, c0 - c) + shift(np.zeros((3, 3)), mass, p - c)
    eigval, eigvec = np.linalg.eigh(inertia)
    if np.linalg.det(eigvec) < 0:
        eigvec[:, 0] *= -1
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, eigvec.reshape(-1))
    model.body_mass[body] = m
    model.body_ipos[body] = c
    model.body_iquat[body] = quat
    model.body_inertia[body] = np.maximum(eigval, 1e-12)


def compile_model(xml_path, actuator_delay_steps: int = 0, sensor_delay_steps: int = 0):
    """The arm's MuJoCo model (dm-control's wrapper) with native delays, or None when there are none.

    Every motor gets ``nsample = actuator_delay_steps`` and ``delay = actuator_delay_steps`` physics
    steps (zero-order hold); with ``sensor_delay_steps > 0`` a ``jointpos`` sensor per joint, then a
    ``jointvel`` sensor per joint, each delayed by that many physics steps, are added (named
    :data:`SENSOR_Q` / :data:`SENSOR_QD` + the joint's name; ``sensordata[:n]`` and ``[n:2n]``).
    """
    if not actuator_delay_steps and not sensor_delay_steps:
        return None
    spec = mujoco.MjSpec.from_file(str(xml_path))
    step = float(spec.option.timestep)
    if actuator_delay_steps:
        for actuator in spec.actuators:
            actuator.nsample, actuator.delay, actuator.interp = actuator_delay_steps, actuator_delay_steps * step, 0
    if sensor_delay_steps:
        kinds = ((mujoco.mjtSensor.mjSENS_JOINTPOS, SENSOR_Q), (mujoco.mjtSensor.mjSENS_JOINTVEL, SENSOR_QD))
        for kind, prefix in kinds:
            for joint in spec.joints:
                sensor = spec.add_sensor(name=prefix + joint.name, type=kind, objtype=mujoco.mjtObj.mjOBJ_JOINT,
                                         objname=joint.name)
                sensor.nsample, sensor.delay, sensor.interp = sensor_delay_steps, sensor_delay_steps * step, 0
    return wrapper.MjModel(spec.compile())


def fill_sensor_history(physics) -> None:
    """Fill the delayed joint sensors' histories with the current state (the arm was there before
    the episode began), then recompute ``sensordata``; a model without them is left alone."""
    model, data = physics.model.ptr, physics.data.ptr
    n = int(model.nv)
    if model.nsensor < 2 * n:
        return
    values = np.concatenate([data.qpos[:n], data.qvel[:n]])
    for i in range(2 * n):
        samples = int(model.sensor_history[i, 0])
        if samples:
            mujoco.mj_initSensorHistory(model, data, i, None, np.full((samples, 1), values[i]), 0.0)
    mujoco.mj_forward(model, data)


def payload_step(physics, after) -> Callable[[], None]:
    """``change()``: give ``physics``'s model the inertial parameters of ``after`` (the same arm built
    with the payload the step leads to), keeping the state of the simulation.

    Every body's mass, centre of mass and inertia are copied (only the tip's differ); ``mj_setConst``
    then recomputes what depends on them, with the full state saved and restored around it (it moves
    ``qpos``), and ``mj_forward`` brings ``mjData`` in line with the new model before the next step.
    """
    model, data = physics.model.ptr, physics.data.ptr
    source = after.model.ptr
    fields = [(getattr(model, k), getattr(source, k).copy()) for k in ("body_mass", "body_ipos", "body_iquat",
                                                                          "body_inertia")]
    sig = int(mujoco.mjtState.mjSTATE_INTEGRATION)

    def change() -> None:
        state = np.empty(mujoco.mj_stateSize(model, sig))
        mujoco.mj_getState(model, data, state, sig)
        for target, value in fields:
            target[...] = value
        mujoco.mj_setConst(model, data)
        mujoco.mj_setState(model, data, state, sig)
        mujoco.mj_forward(model, data)

    return change
