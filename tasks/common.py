"""Pieces shared by the arm domains: named physics readers, the sinusoidal reference, the two task
kinds (PRBS excitation and reference tracking) and the direct physics stepper. Plant perturbations
(static, and a real arm's delays and payload step) are in :mod:`tasks.plant`.

This package is physics only: it never imports torch.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import mujoco as _mujoco
import numpy as np
from dm_control import mujoco
from dm_control.rl import control
from dm_env import specs

from tasks.plant import PlantPerturbation, compile_model  # noqa: F401  (PlantPerturbation: kept here for its callers)

DATA_PERIOD = 0.01  # s, the sampling time of the logged data (the paper's)
DEFAULT_CONTROL_PERIOD = 0.01  # s, a run's control period unless its config says otherwise (control.period)
PHYSICS_TIMESTEP = 0.001  # s, set in the MJCF
_GAUSSIAN_SCALE = math.sqrt(-2 * math.log(0.1))  # dm_control.utils.rewards: value 0.1 at the margin
DEFAULT_DURATION = 20.0  # s, tracking episode length (DESIGN §5)


def joint_limits(model) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper position limits (rad) of ``model``'s joints (a ``mujoco.MjModel`` or dm-control's
    wrapper of one); ``-inf, inf`` for an unlimited joint."""
    limited = np.asarray(model.jnt_limited).astype(bool)
    lo = np.where(limited, model.jnt_range[:, 0], -np.inf)
    hi = np.where(limited, model.jnt_range[:, 1], np.inf)
    return lo, hi


class ArmPhysics(mujoco.Physics):
    """MuJoCo physics of an arm, with named readers for what the controllers and tests need."""

    @property
    def n_joints(self) -> int:
        """Number of actuated hinge joints."""
        return int(self.model.nv)

    def q(self) -> np.ndarray:
        """Joint positions (rad)."""
        return self.data.qpos.copy()

    def qd(self) -> np.ndarray:
        """Joint velocities (rad/s)."""
        return self.data.qvel.copy()

    def mass_matrix(self) -> np.ndarray:
        """Joint-space inertia matrix H(q) at the current state."""
        out = np.zeros((self.n_joints, self.n_joints))
        import mujoco as _mj  # the raw bindings; dm_control's wrapper exposes .ptr

        _mj.mj_fullM(self.model.ptr, self.data.ptr, out)
        return out

    def bias(self) -> np.ndarray:
        """Coriolis, centrifugal and gravity torques C(q, qd) qd + G(q)."""
        return self.data.qfrc_bias.copy()

    def friction_torque(self) -> np.ndarray:
        """Joint friction torque the plant applied during the last step (negative of its loss)."""
        return self.data.qfrc_constraint.copy()

    def frictionloss(self) -> np.ndarray:
        """Coulomb friction magnitude of each joint (N m)."""
        return self.model.dof_frictionloss.copy()

    def tip_position(self) -> np.ndarray:
        """World position of the end effector site."""
        return self.named.data.site_xpos["tip"].copy()

    def torque_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper motor torque limits (N m), one per joint, from the MJCF's ``ctrlrange``.

        Raises:
            ValueError: when a motor of the model has no ``ctrlrange``.
        """
        model = self.model
        if not np.all(model.actuator_ctrllimited):
            unlimited = [model.id2name(i, "actuator") for i in np.flatnonzero(~model.actuator_ctrllimited.astype(bool))]
            raise ValueError(f"motors without a ctrlrange (torque limit) in the MJCF: {', '.join(unlimited)}")
        return model.actuator_ctrlrange[:, 0].copy(), model.actuator_ctrlrange[:, 1].copy()

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper joint position limits (rad); ``-inf, inf`` for an unlimited joint."""
        return joint_limits(self.model)

    def set_state_qqd(self, q: np.ndarray, qd: np.ndarray) -> None:
        """Set positions and velocities and recompute derived quantities."""
        with self.reset_context():
            self.data.qpos[:] = q
            self.data.qvel[:] = qd


@dataclasses.dataclass(frozen=True)
class SinusoidReference:
    """Per-joint sinusoids ``q_d,j(t) = offset_j + amplitude_j sin(omega_j t + phase_j)`` (rad, s)."""

    offset: tuple[float, ...]
    amplitude: tuple[float, ...]
    omega: tuple[float, ...]
    phase: tuple[float, ...]

    @classmethod
    def build(cls, n: int, offset, amplitude, omega, phase) -> "SinusoidReference":
        """Broadcast scalars or per-joint sequences to ``n`` joints, with validation."""

        def vec(name: str, value) -> tuple[float, ...]:
            arr = np.atleast_1d(np.asarray(value, dtype=float))
            if arr.ndim != 1 or arr.size not in (1, n):
                raise ValueError(f"reference.{name} must be one number or a list of {n}, got {value!r}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"reference.{name} must be finite, got {value!r}")
            return tuple(float(x) for x in np.broadcast_to(arr, (n,)))

        return cls(vec("offset", offset), vec("amplitude", amplitude), vec("omega", omega), vec("phase", phase))

    def __post_init__(self) -> None:
        a, w = np.asarray(self.amplitude), np.asarray(self.omega)
        # Arrays of the per-step formula, made once (the dataclass is frozen, its fields are tuples).
        object.__setattr__(self, "_arrays", (np.asarray(self.offset), a, w, np.asarray(self.phase), a * w, -a * w * w))

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(q_d, qd_d, qdd_d)`` at time ``t``."""
        offset, a, w, phase, aw, minus_aww = self._arrays
        arg = w * t + phase
        s, c = np.sin(arg), np.cos(arg)
        return offset + a * s, aw * c, minus_aww * s

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vectorised ``__call__`` over an array of times; each output has shape (T, n)."""
        t = np.asarray(times, dtype=float)[:, None]
        a = np.asarray(self.amplitude)
        w = np.asarray(self.omega)
        arg = w * t + np.asarray(self.phase)
        return np.asarray(self.offset) + a * np.sin(arg), a * w * np.cos(arg), -a * w * w * np.sin(arg)


def torque_action_spec(physics: ArmPhysics) -> specs.BoundedArray:
    """The action of every arm task: joint torques (N m) bounded by the MJCF's motor limits."""
    lo, hi = physics.torque_limits()
    return specs.BoundedArray(shape=lo.shape, dtype=np.float64, minimum=lo, maximum=hi, name="tau")


def _as_state(value: Sequence[float] | np.ndarray, n: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size != n or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be {n} finite numbers, got {list(np.ravel(value))}")
    return arr


class ArmTask(control.Task):
    """What the tasks take of ``dm_control.suite.base.Task``: a seeded random state, actions applied
    as actuator controls, the actuators' action spec.

    Defined here so that the project does not import ``dm_control.suite``, whose ``__init__`` loads
    every suite domain (and SciPy with them), about a second of every command's start-up.
    """

    def __init__(self, random=None):
        if not isinstance(random, np.random.RandomState):
            random = np.random.RandomState(random)
        self._random = random

    @property
    def random(self) -> np.random.RandomState:
        """The task's random state."""
        return self._random

    def action_spec(self, physics):
        return mujoco.action_spec(physics)

    def initialize_episode(self, physics) -> None:
        self.after_step(physics)

    def before_step(self, action, physics) -> None:
        physics.set_control(getattr(action, "continuous_actions", action))

    def after_step(self, physics) -> None:
        pass

    def get_termination(self, physics):
        return None


class TrackTask(ArmTask):
    """Follow a sinusoidal reference from a given initial state.

    The observation holds the measured ``q``, ``qd`` and the reference ``q_ref``, ``qd_ref``,
    ``qdd_ref`` at the current time; the reward is a tolerance on the position error, in [0, 1].
    """

    def __init__(self, reference: SinusoidReference, q0: np.ndarray, qd0: np.ndarray,
                 perturbation: PlantPerturbation, random=None, tolerance_rad: float = 0.01):
        super().__init__(random=random)
        self.reference = reference
        self.q0 = np.asarray(q0, dtype=float)
        self.qd0 = np.asarray(qd0, dtype=float)
        self.perturbation = perturbation
        self.tolerance_rad = tolerance_rad
        self._cached: tuple[float, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None

    def action_spec(self, physics: ArmPhysics) -> specs.BoundedArray:
        return torque_action_spec(physics)

    def initialize_episode(self, physics: ArmPhysics) -> None:
        physics.set_state_qqd(self.q0, self.qd0)
        self._cached = None
        super().initialize_episode(physics)

    def _reference(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The reference at ``t``, computed once per step (the reward and the observation share it)."""
        cached = self._cached
        if cached is None or cached[0] != t:
            cached = self._cached = (t, self.reference(t))
        return cached[1]

    def get_observation(self, physics: ArmPhysics) -> dict[str, np.ndarray]:
        q_ref, qd_ref, qdd_ref = self._reference(physics.data.time)
        return {"q": physics.q(), "qd": physics.qd(), "q_ref": q_ref, "qd_ref": qd_ref, "qdd_ref": qdd_ref}

    def get_reward(self, physics: ArmPhysics) -> float:
        """``rewards.tolerance(|q_ref − q|, bounds=(0, tol), margin=10 tol)`` (gaussian), in closed form."""
        d = self._reference(physics.data.time)[0] - physics.data.qpos
        err = math.sqrt(float(d @ d))
        tol = self.tolerance_rad
        if err <= tol:
            return 1.0
        return math.exp(-0.5 * ((err - tol) / (10 * tol) * _GAUSSIAN_SCALE) ** 2)


class ExciteTask(ArmTask):
    """Open-loop excitation: the agent's action is applied as joint torque.

    When ``qd_bound`` is set and any |qd| exceeds it (or the state stops being finite), the arm is
    restarted at rest from a pose drawn uniformly in ``±restart_range`` (cut to the joint limits of
    an arm that has them); the observation's ``restarted`` flag is 1 after such a step, so that a
    logger can drop the straddling sample. The action is the joint torque, bounded by the motors'
    limits (:func:`torque_action_spec`).
    """

    def __init__(self, q0: np.ndarray, qd0: np.ndarray, perturbation: PlantPerturbation,
                 qd_bound: float | None = None, restart_range: float = np.pi, random=None):
        super().__init__(random=random)
        self.q0 = np.asarray(q0, dtype=float)
        self.qd0 = np.asarray(qd0, dtype=float)
        self.perturbation = perturbation
        self.qd_bound = qd_bound
        self.restart_range = restart_range
        self.restarts = 0
        self._restarted = False

    def action_spec(self, physics: ArmPhysics) -> specs.BoundedArray:
        return torque_action_spec(physics)

    def initialize_episode(self, physics: ArmPhysics) -> None:
        physics.set_state_qqd(self.q0, self.qd0)
        self.restarts = 0
        self._restarted = False
        super().initialize_episode(physics)

    def after_step(self, physics: ArmPhysics) -> None:
        qd = physics.data.qvel
        self._restarted = False
        if self.qd_bound is not None and (not np.all(np.isfinite(qd)) or np.max(np.abs(qd)) > self.qd_bound):
            q = self._restart_pose(physics)
            physics.set_state_qqd(q, np.zeros(physics.n_joints))
            self.restarts += 1
            self._restarted = True

    def _restart_pose(self, physics: ArmPhysics) -> np.ndarray:
        """A pose uniform in ``±restart_range``, cut to the joint limits (kept 5 % of the range inside)."""
        r = self.restart_range
        lo, hi = physics.joint_limits()
        if not np.any(np.isfinite(lo) | np.isfinite(hi)):
            return self.random.uniform(-r, r, size=physics.n_joints)
        inset = 0.05 * np.where(np.isfinite(hi - lo), hi - lo, 0.0)
        return self.random.uniform(np.maximum(lo + inset, -r), np.minimum(hi - inset, r))

    def get_observation(self, physics: ArmPhysics) -> dict[str, np.ndarray]:
        return {"q": physics.q(), "qd": physics.qd(), "restarted": np.array([float(self._restarted)])}

    def get_reward(self, physics: ArmPhysics) -> float:
        return 0.0


def make_physics(xml_path: str, perturbation: PlantPerturbation, sensor_delay_steps: int = 0) -> ArmPhysics:
    """Load an arm's MJCF and apply a plant perturbation.

    With an actuator delay (``perturbation.actuator_delay_steps``) or ``sensor_delay_steps > 0`` the
    model is compiled with MuJoCo's native delays (:func:`tasks.plant.compile_model`).
    """
    model = compile_model(xml_path, perturbation.actuator_delay_steps, sensor_delay_steps)
    physics = ArmPhysics.from_xml_path(str(xml_path)) if model is None else ArmPhysics.from_model(model)
    perturbation.apply(physics)
    return physics


def control_substeps(period: float, timestep: float = PHYSICS_TIMESTEP) -> int:
    """Physics steps per control step for a control period, which must be a multiple of the step.

    Raises:
        ValueError: unless ``period`` is a positive integer multiple of ``timestep``.
    """
    try:
        ratio = float(period) / timestep
    except (TypeError, ValueError):
        ratio = float("nan")
    k = round(ratio) if np.isfinite(ratio) else 0
    if k < 1 or abs(ratio - k) > 1e-6 * max(1.0, k):
        raise ValueError(f"control.period must be a positive multiple of the {timestep * 1e3:g} ms physics step "
                         f"(e.g. {timestep:g}, {10 * timestep:g}), got {period!r}")
    return int(k)


def make_environment(physics: ArmPhysics, task: ArmTask, duration: float | None,
                     control_period: float = DEFAULT_CONTROL_PERIOD) -> control.Environment:
    """Wrap physics and task in a dm-control environment stepping at ``control_period`` (s)."""
    n_sub_steps = control_substeps(control_period, float(physics.model.opt.timestep))
    time_limit = float("inf") if duration is None else duration
    return control.Environment(physics, task, time_limit=time_limit, n_sub_steps=n_sub_steps)


def track_environment(xml_path, n_joints: int, default_reference: dict, reference: dict | None, q0, qd0,
                      perturbation: PlantPerturbation | None, duration: float | None, random,
                      control_period: float = DEFAULT_CONTROL_PERIOD, sensor_delay_steps: int = 0) -> control.Environment:
    """The ``track`` task of an arm: its reference (defaults overridden key by key) from ``q0, qd0``,
    one environment step per ``control_period`` seconds; ``sensor_delay_steps > 0`` adds delayed
    joint sensors (:func:`tasks.plant.compile_model`)."""
    ref = SinusoidReference.build(n_joints, **{**default_reference, **(reference or {})})
    perturbation = perturbation or PlantPerturbation()
    physics = make_physics(xml_path, perturbation, sensor_delay_steps)
    task = TrackTask(ref, _as_state(q0, n_joints, "q0"), _as_state(qd0, n_joints, "qd0"), perturbation, random=random)
    return make_environment(physics, task, duration, control_period)


def excite_environment(xml_path, n_joints: int, q0, qd0, perturbation: PlantPerturbation | None,
                       qd_bound: float | None, duration: float | None, random,
                       control_period: float = DATA_PERIOD) -> control.Environment:
    """The ``excite`` task of an arm: open-loop torques held for ``control_period``, restarts past ``qd_bound``."""
    perturbation = perturbation or PlantPerturbation()
    physics = make_physics(xml_path, perturbation)
    task = ExciteTask(_as_state(q0, n_joints, "q0"), _as_state(qd0, n_joints, "qd0"), perturbation,
                      qd_bound=qd_bound, random=random)
    return make_environment(physics, task, duration, control_period)


def physics_stepper(env: control.Environment, applied: np.ndarray | None = None) -> Callable[[np.ndarray], None]:
    """``step(tau)``: what ``env.step(tau)`` does to the physics, without its Python layers.

    For the tracking loop, which reads ``qpos``/``qvel`` itself: the controls are set and the physics
    advanced with the same MuJoCo calls as ``control.Environment.step`` (``Task.before_step``, then
    dm-control's legacy ``Physics.step``: ``mj_step2``, ``mj_step`` for the remaining sub-steps,
    ``mj_step1``, so that mjData is in sync with the new state), and
    :class:`~dm_control.rl.control.PhysicsError` is raised with dm-control's message when a MuJoCo
    warning counter rose during the step. The trajectory is the one ``env.step`` gives, bit for bit.
    Neither the reward nor the observation is computed, and the environment's step count does not
    advance (do not mix with ``env.step`` in one episode).

    A task that overrides ``before_step`` or ``after_step`` of :class:`ArmTask` (or a physics that is
    not dm-control's MuJoCo physics) gets ``env.step`` itself, its time step discarded.

    ``applied``: external joint torques, one row per physics step of the episode (``(steps, nv)``);
    row ``j`` is MuJoCo's ``qfrc_applied`` during physics step ``j``, so the physics is then advanced
    one physics step at a time (the same calls: ``mj_step2`` for the first, ``mj_step`` for each
    further one, ``mj_step1`` at the end). After its last row the external torque is zero.
    """
    task, physics = env.task, env.physics
    n_sub = int(round(env.control_timestep() / physics.timestep()))
    plain = (type(task).before_step is ArmTask.before_step and type(task).after_step is ArmTask.after_step
             and isinstance(physics, mujoco.Physics))
    if applied is not None:
        if not plain or not physics.legacy_step:
            raise ValueError("external torques need the direct stepper (an ArmTask on dm-control's legacy step)")
        return _applied_stepper(env, n_sub, np.asarray(applied, dtype=float))
    if not plain:
        def env_step(tau: np.ndarray) -> None:
            env.step(tau)

        return env_step
    model, data = physics.model.ptr, physics.data.ptr
    ctrl, counts = data.ctrl, data.warning.number
    split = physics.legacy_step and model.opt.integrator != _mujoco.mjtIntegrator.mjINT_RK4
    sync = physics.legacy_step  # end with mj_step1 (dm-control's legacy step, both branches)
    step, step1, step2 = _mujoco.mj_step, _mujoco.mj_step1, _mujoco.mj_step2
    rest = n_sub - 1

    def stepper(tau: np.ndarray) -> None:
        before = counts.tolist()
        ctrl[:] = tau
        if split:  # mj_step1 of this state was the previous step's last call (or the reset's mj_forward)
            step2(model, data)
            if rest:
                step(model, data, rest)
        else:
            step(model, data, n_sub)
        if sync:
            step1(model, data)
        if counts.tolist() != before:  # the counters only grow
            raised = [name for name, new, old in zip(_mujoco.mjtWarning.__members__, counts.tolist(), before)
                      if new > old]
            raise control.PhysicsError(f"Physics state is invalid. Warning(s) raised: {', '.join(raised)}")

    return stepper


def _applied_stepper(env: control.Environment, n_sub: int, applied: np.ndarray) -> Callable[[np.ndarray], None]:
    """:func:`physics_stepper` with ``qfrc_applied`` set from ``applied`` before every physics step."""
    physics = env.physics
    model, data = physics.model.ptr, physics.data.ptr
    ctrl, counts, qfrc = data.ctrl, data.warning.number, data.qfrc_applied
    split = model.opt.integrator != _mujoco.mjtIntegrator.mjINT_RK4
    step, step1, step2 = _mujoco.mj_step, _mujoco.mj_step1, _mujoco.mj_step2
    rows = iter(applied)
    zero = np.zeros(qfrc.shape)

    def stepper(tau: np.ndarray) -> None:
        before = counts.tolist()
        ctrl[:] = tau
        for i in range(n_sub):
            qfrc[:] = next(rows, zero)
            if i == 0 and split:  # mj_step1 of this state was the previous step's last call
                step2(model, data)
            else:
                step(model, data)
        step1(model, data)
        if counts.tolist() != before:
            raised = [name for name, new, old in zip(_mujoco.mjtWarning.__members__, counts.tolist(), before)
                      if new > old]
            raise control.PhysicsError(f"Physics state is invalid. Warning(s) raised: {', '.join(raised)}")

    return stepper


def observation_times(env: control.Environment, n_steps: int) -> np.ndarray:
    """``physics.data.time`` at the start of each of the next ``n_steps`` control steps, as MuJoCo
    accumulates it (``time += timestep`` per physics step, in this order), bit for bit."""
    physics = env.physics
    n_sub = int(round(env.control_timestep() / physics.timestep()))
    increments = np.full(n_steps * n_sub + 1, float(physics.model.opt.timestep))
    increments[0] = float(physics.data.time)
    return np.cumsum(increments)[::n_sub][:n_steps]
