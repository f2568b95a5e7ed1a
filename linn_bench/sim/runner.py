"""The one place that steps an environment: data-collection episodes and tracking episodes.

Recording is passed in (an object with ``record(topic, t, payload)`` for data collection, or a probe
for tracking), never reached for from a model. A tracking episode steps the environment, calls the
controller and the probes it is given, and keeps arrays; everything else (the true plant's ``p``, the
Lyapunov value, one-step predictions, weight norms, the MCAP messages) is the probes' work, done
vectorised on each simulated second of rows (:mod:`linn_bench.sim.probes`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np
from dm_control.rl.control import PhysicsError

import tasks
from linn_bench.sim.actuation import ActuatorLimits, ctrl_saturation
from linn_bench.sim.probes import default_probes
from linn_bench.sim.real_arm import RealArm

isfinite = math.isfinite
Policy = Callable[[float, dict[str, np.ndarray]], np.ndarray]


@dataclasses.dataclass
class EpisodePlan:
    """One data-collecting episode.

    Attributes:
        task: the dm-control task name (``excite`` or ``track``).
        task_kwargs: keyword arguments of ``tasks.load``.
        policy: torque from (time, observation).
        n_samples: samples to log (the episode runs until that many are kept).
        label: a name for the metadata.
    """

    task: str
    task_kwargs: dict
    policy: Policy
    n_samples: int
    label: str


class Recorder(Protocol):
    """What the runner needs of a recorder."""

    def record(self, topic: str, t: float, payload: dict) -> None: ...


@dataclasses.dataclass
class ExcitationLog:
    """Kept samples of one data-collection episode (start state, held torque, end state)."""

    t: np.ndarray
    q0: np.ndarray
    qd0: np.ndarray
    tau: np.ndarray
    q1: np.ndarray
    qd1: np.ndarray
    segment: np.ndarray
    restarts: int


def run_excitation(domain: str, plan: EpisodePlan, seed: int, recorder: Recorder | None = None,
                   max_steps_factor: int = 20) -> ExcitationLog:
    """Run one data-collection episode until ``plan.n_samples`` samples are kept.

    A sample whose step ended in a restart (the task reset the arm) is dropped and a new segment
    begins; so is one whose physics went unstable, after which the arm is restarted at rest.
    """
    env = tasks.load(domain, plan.task, seed=seed, **{"control_period": tasks.DATA_PERIOD, **plan.task_kwargs})
    obs = env.reset().observation
    limits = ActuatorLimits.of(env.physics.model.ptr) if recorder is not None else None
    n = env.physics.n_joints
    rows: dict[str, list] = {k: [] for k in ("t", "q0", "qd0", "tau", "q1", "qd1", "segment")}
    segment, restarts, steps = 0, 0, 0
    rng = np.random.default_rng(seed)
    while len(rows["t"]) < plan.n_samples:
        if steps >= max_steps_factor * plan.n_samples:
            raise RuntimeError(f"data collection kept only {len(rows['t'])} of {plan.n_samples} samples")
        steps += 1
        t = float(env.physics.data.time)
        q0, qd0 = obs["q"], obs["qd"]
        tau = np.asarray(plan.policy(t, obs), dtype=float)
        try:
            obs = env.step(tau).observation
            dropped = bool(obs.get("restarted", [0.0])[0])
        except PhysicsError:
            env.physics.set_state_qqd(rng.uniform(-np.pi, np.pi, n), np.zeros(n))
            obs = env.task.get_observation(env.physics)
            dropped = True
        if recorder is not None:
            recorder.record("/joint_state", t, {"q": q0, "qd": qd0})
            if limits is not None:
                applied, saturated = limits.apply(tau[None, :])
                recorder.record("/command", t, {"tau": tau, "tau_applied": applied[0], "saturated": 1.0 * saturated[0]})
            else:
                recorder.record("/command", t, {"tau": tau})
            recorder.record("/excitation", t, {"restarted": float(dropped)})
        if dropped:
            restarts += 1
            segment += 1
            continue
        for key, value in (("t", t), ("q0", q0), ("qd0", qd0), ("tau", tau), ("q1", obs["q"]),
                           ("qd1", obs["qd"]), ("segment", segment)):
            rows[key].append(value)
    return ExcitationLog(**{k: np.asarray(v) for k, v in rows.items()}, restarts=restarts)


@dataclasses.dataclass
class TrackingLog:
    """Arrays of one tracking episode, one row per control step (only the steps that ran).

    ``p``, ``lyapunov``, ``q_pred``, ``qd_pred`` and ``weight_norms`` are filled by probes (NaN or
    empty when no probe computed them); ``q_next``, ``qd_next`` are the plant's state one period later.

    ``tau`` is the controller's command; ``tau_applied`` the joint torque MuJoCo applied over the step
    (the command after the actuators' limits, :mod:`linn_bench.sim.actuation`), NaN on the last row
    of an episode that ended because the command could not be applied (non-finite torque, singular
    ``Ĥ``: that step never ran); ``saturated`` marks the (step, joint) entries a limit changed. A log
    built without them (a stand-in) gets ``tau_applied = tau`` and no saturation. With an actuator
    delay, ``tau_applied`` is the mean joint torque over the step (the commands of earlier steps).

    A real arm (issue 24, :mod:`linn_bench.sim.real_arm`): ``q``, ``qd``, ``e``, ``s`` are always the
    true state and error (the metrics use them); ``q_meas``, ``qd_meas`` are what the controller read
    and ``e_meas``, ``s_meas`` what it computed from them (the same arrays as the true ones when it read
    the true state); ``disturbance`` is the mean external torque over each step (N m, zeros without
    one) and ``payload_kg`` the tip's payload during each step.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    qdd_ref: np.ndarray
    tau: np.ndarray
    e: np.ndarray
    s: np.ndarray
    p_hat: np.ndarray
    p: np.ndarray
    q_next: np.ndarray
    qd_next: np.ndarray
    q_pred: np.ndarray
    qd_pred: np.ndarray
    step_ns: np.ndarray
    lyapunov: np.ndarray
    status: str = "ok"
    diverged_at_s: float | None = None
    reason: str | None = None
    wall_s: float = 0.0
    cpu_s: float = 0.0
    period: float = tasks.DEFAULT_CONTROL_PERIOD
    weight_norms: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    tau_applied: np.ndarray | None = None
    saturated: np.ndarray | None = None
    q_meas: np.ndarray | None = None
    qd_meas: np.ndarray | None = None
    e_meas: np.ndarray | None = None
    s_meas: np.ndarray | None = None
    disturbance: np.ndarray | None = None
    payload_kg: np.ndarray | None = None

    ROWS = ("q", "qd", "q_ref", "qd_ref", "qdd_ref", "tau", "e", "s", "p_hat", "p", "q_next", "qd_next", "q_pred",
            "qd_pred", "tau_applied")
    #: The arrays of a real arm (one row per step), cut with the others.
    REAL_ARM_ROWS = ("q_meas", "qd_meas", "e_meas", "s_meas", "disturbance", "payload_kg")

    def __post_init__(self) -> None:
        if self.tau_applied is None:
            self.tau_applied = self.tau
        if self.saturated is None:
            self.saturated = np.zeros(np.shape(self.tau), dtype=bool)
        for measured, true in (("q_meas", "q"), ("qd_meas", "qd"), ("e_meas", "e"), ("s_meas", "s")):
            if getattr(self, measured) is None:
                setattr(self, measured, getattr(self, true))
        if self.disturbance is None:
            self.disturbance = np.zeros(np.shape(self.tau))
        if self.payload_kg is None:
            self.payload_kg = np.zeros(len(self.t))

    @classmethod
    def empty(cls, n_steps: int, n: int, period: float) -> "TrackingLog":
        """NaN rows for ``n_steps`` control steps of an ``n``-joint arm."""
        rows = {k: np.full((n_steps, n), np.nan) for k in cls.ROWS}
        return cls(t=np.arange(n_steps) * period, **rows, step_ns=np.zeros(n_steps, dtype=np.int64),
                   lyapunov=np.full(n_steps, np.nan), period=period, saturated=np.zeros((n_steps, n), dtype=bool))

    def cut(self, ran: int) -> None:
        """Keep only the first ``ran`` rows."""
        for key in ("t", *self.ROWS, *self.REAL_ARM_ROWS, "saturated", "step_ns", "lyapunov"):
            setattr(self, key, getattr(self, key)[:ran])
        self.weight_norms = {k: v[:ran] for k, v in self.weight_norms.items()}


class Probe(Protocol):
    """Work beside the loop, on the log's arrays.

    ``begin`` is called once before the first step; ``chunk(log, a, b)`` once the rows ``a:b`` are
    complete (every simulated second and at the end). A probe may also define ``step(k)``, called at
    every step after the controller's ``compute`` and before its ``adapt`` (e.g. to keep the weights
    of that moment); it must cost microseconds.
    """

    def begin(self, env, log: TrackingLog, controller) -> None: ...

    def chunk(self, log: TrackingLog, a: int, b: int) -> None: ...


def run_tracking(domain: str, cfg: dict, controller, seed: int, recorder=None, predictor=None,
                 probes: Sequence[Probe] | None = None) -> TrackingLog:
    """Run the tracking episode of ``cfg`` with ``controller`` in the dm-control task.

    MuJoCo is the plant; the controller sees only q, qd and the reference: the true state, or the
    measured one of a real arm's sensors (``sensor.*``, :mod:`linn_bench.sim.real_arm`; the bound
    below and every metric are on the true state). The episode ends early, with status ``diverged``,
    at a non-finite or out-of-bound state, a non-finite torque, a singular ``Ĥ``, or an unstable
    simulation. The torque the arm got (``log.tau_applied``, ``log.saturated``) is computed from the
    commands of each simulated second at once, before the probes see those rows; a payload step
    (``plant.payload_step_*``) also closes the rows before it, so that the probes see each row with
    the plant it ran on.

    Args:
        domain: the arm.
        cfg: the resolved run configuration (``episode``, ``control.period``, reference, plant, ...).
        controller: an object with ``compute(q, qd, q_ref, qd_ref, qdd_ref) -> StepInfo`` and ``adapt()``.
        seed: the task's seed.
        recorder, predictor: shorthands used when ``probes`` is None: the default probes
            (:func:`linn_bench.sim.probes.default_probes`) compute the true plant's ``p`` and the
            Lyapunov value, the one-step prediction of ``predictor`` with the weights of each moment,
            the weight norms, and write every simulated second to ``recorder``.
        probes: the probes to call instead of the default ones.
    """
    episode = cfg["episode"]
    dt = float(cfg["control"]["period"])
    if abs(float(getattr(controller, "dt", dt)) - dt) > 1e-12:
        raise ValueError(f"the controller integrates at {controller.dt} s but control.period is {dt} s")
    if probes is None:
        probes = default_probes(controller, recorder=recorder, predictor=predictor)
    real = RealArm(domain, cfg, seed)
    env = real.load(cfg, episode["duration"])
    n_steps = int(round(episode["duration"] / dt))
    n = env.physics.n_joints
    log = TrackingLog.empty(n_steps, n, dt)
    # The state rows: q[k + 1] is q_next[k] (one copy per step); rows a step did not reach stay NaN.
    Q, QD = np.full((n_steps + 1, n), np.nan), np.full((n_steps + 1, n), np.nan)
    log.q, log.q_next, log.qd, log.qd_next = Q[:-1], Q[1:], QD[:-1], QD[1:]
    for probe in probes:
        probe.begin(env, log, controller)
    step_hooks = [probe.step for probe in probes if hasattr(probe, "step")]
    per_chunk = max(1, int(round(1.0 / dt)))
    q_bound = float(episode["q_bound"])
    status, diverged_at, reason = "ok", None, None
    Q_ref, QD_ref, QDD_ref, TAU, P_HAT = log.q_ref, log.qd_ref, log.qdd_ref, log.tau, log.p_hat
    step_ns = log.step_ns
    compute, adapt, perf = controller.compute, controller.adapt, time.perf_counter_ns
    wall0, cpu0 = time.perf_counter(), time.process_time()
    ts = env.reset()
    # The observation of every step, read directly: the state from mjData, the reference (a function
    # of the time) for all steps at once; the physics is stepped without dm-control's Python layers.
    data = env.physics.data.ptr
    qpos, qvel = data.qpos, data.qvel
    Q[0], QD[0] = ts.observation["q"], ts.observation["qd"]
    Q_ref[...], QD_ref[...], QDD_ref[...] = env.task.reference.sample(tasks.common.observation_times(env, n_steps))
    QM, QDM = real.start(env, log, Q, QD)  # what the controller reads: Q, QD themselves unless it measures
    E, S = log.e_meas, log.s_meas
    measure, told, payload_at = real.measure(), real.told(env), real.payload_at
    step = tasks.common.physics_stepper(env, applied=real.disturbance(env, log))
    applied = _AppliedTorque(env, log, real.actuator_delay_steps)
    if applied.reads_mujoco:
        step = applied.reading(step)
    done, k, refused = 0, 0, False
    if payload_at == 0:
        real.change_payload()
    for k in range(n_steps):
        t0 = perf()
        info = compute(QM[k], QDM[k], Q_ref[k], QD_ref[k], QDD_ref[k])
        t1 = perf()
        for hook in step_hooks:
            hook(k)
        t2 = perf()
        if told is None or not told(info.tau):
            adapt()
        step_ns[k] = (t1 - t0) + (perf() - t2)
        tau = info.tau
        TAU[k], E[k], S[k], P_HAT[k] = tau, info.e, info.s, info.p_hat
        reason = _check_control(info)
        if reason is not None:
            refused = True  # this step never runs: the arm gets no torque from it
        else:
            try:
                step(tau)
            except PhysicsError as err:
                reason = f"unstable simulation ({err})"
            else:
                Q[k + 1], QD[k + 1] = qpos, qvel
                if measure is not None:
                    measure(k + 1)
                q1, qd1 = qpos.tolist(), qvel.tolist()
                if not isfinite(sum(q1) + sum(qd1)) and not all(map(isfinite, q1 + qd1)):  # fast path first
                    reason = "non-finite state"
                elif max(map(abs, q1)) > q_bound:
                    reason = f"|q| passed the bound {q_bound:.3g} rad"
        if reason is not None:
            status, diverged_at = "diverged", round(k * dt, 6)
            break
        if k + 1 - done == per_chunk or k + 1 == payload_at:
            applied.rows(done, k + 1)
            real.true_rows(log, done, k + 1)
            for probe in probes:
                probe.chunk(log, done, k + 1)
            done = k + 1
            if k + 1 == payload_at:
                real.change_payload()
    ran = k + 1 if n_steps else 0
    log.cut(ran)
    log.status, log.diverged_at_s, log.reason = status, diverged_at, reason
    if ran > done:
        applied.rows(done, ran)
        real.true_rows(log, done, ran)
        if refused:
            log.tau_applied[ran - 1], log.saturated[ran - 1] = np.nan, False
        for probe in probes:
            probe.chunk(log, done, ran)
    log.wall_s, log.cpu_s = time.perf_counter() - wall0, time.process_time() - cpu0
    return log


class _AppliedTorque:
    """Fills ``log.tau_applied`` and ``log.saturated``: from the actuator limits, rows ``a:b`` at once
    (:class:`~linn_bench.sim.actuation.ActuatorLimits`), or, for a model whose actuation that does not
    cover, from ``qfrc_actuator`` after every step (:meth:`reading`), the mark from the control range.

    With an actuator delay of ``d`` physics steps (``d = q P + r`` for ``P`` physics steps per control
    step), physics step ``i`` of control step ``m`` gets the command of control step
    ``m − q − (1 if i < r else 0)`` (none, a zero torque, before the first); the row is the mean of its
    ``P`` physics steps, ``(r · τ_a[m − q − 1] + (P − r) · τ_a[m − q]) / P`` (exactly ``τ_a[m − q]``
    when ``r = 0``), and a row is marked saturated when either command was cut.
    """

    def __init__(self, env, log: TrackingLog, delay_steps: int = 0) -> None:
        self.model, self.data, self.log = env.physics.model.ptr, env.physics.data.ptr, log
        self.limits = ActuatorLimits.of(self.model)
        self.reads_mujoco = self.limits is None
        n_sub = tasks.control_substeps(log.period, float(self.model.opt.timestep))
        self.n_sub = n_sub
        self.lag, self.rest = divmod(int(delay_steps), n_sub)

    def reading(self, step: Callable[[np.ndarray], None]) -> Callable[[np.ndarray], None]:
        """``step`` that also copies MuJoCo's ``qfrc_actuator`` into the next row of ``tau_applied``."""
        rows, qfrc = iter(self.log.tau_applied), self.data.qfrc_actuator

        def stepped(tau: np.ndarray) -> None:
            row = next(rows)
            try:
                step(tau)
            finally:
                row[:] = qfrc

        return stepped

    def _commands(self, a: int, b: int, lag: int) -> np.ndarray:
        """The commands of rows ``a - lag : b - lag`` (zeros for rows before the first)."""
        tau = self.log.tau
        if lag == 0:
            return tau[a:b]
        out = np.zeros((b - a, tau.shape[1]))
        first = max(a, lag)
        out[first - a:] = tau[first - lag:b - lag]
        return out

    def _clamped(self, commands: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if self.limits is not None:
            return self.limits.apply(commands)
        return commands, ctrl_saturation(self.model, commands)

    def rows(self, a: int, b: int) -> None:
        log = self.log
        if self.lag == 0 and self.rest == 0:
            if self.limits is not None:
                log.tau_applied[a:b], log.saturated[a:b] = self.limits.apply(log.tau[a:b])
            else:
                log.saturated[a:b] = ctrl_saturation(self.model, log.tau[a:b])
            return
        applied, saturated = self._clamped(self._commands(a, b, self.lag))
        if self.rest:
            before, cut = self._clamped(self._commands(a, b, self.lag + 1))
            applied = (self.rest * before + (self.n_sub - self.rest) * applied) / self.n_sub
            saturated = saturated | cut
        if self.limits is not None:
            log.tau_applied[a:b] = applied
        log.saturated[a:b] = saturated


def _check_control(info) -> str | None:
    """Why the controller's output cannot be applied, or None (plain-float arithmetic: a few joints).

    Fast paths, exact: a sum of floats is finite when every term is (a non-finite sum sends the row to
    the term-by-term test), and for n ≤ 3 the closed-form determinant of ``Ĥ`` is non-finite when any
    entry is (every entry multiplies a cofactor, and ``x · ±inf`` and ``x · nan`` are never finite).
    """
    tau = info.tau.tolist()
    if not isfinite(sum(tau)) and not all(map(isfinite, tau)):
        return "non-finite torque"
    H_hat = info.H_hat
    if H_hat is None:
        return None
    rows = H_hat.tolist()
    n = len(rows)
    if n == 2:
        (a, b), (c, d) = rows
        det = a * d - b * c
        flat = rows[0] + rows[1]
    elif n == 3:
        (a, b, c), (d, e, f), (g, h, i) = rows
        det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
        flat = rows[0] + rows[1] + rows[2]
    else:
        flat = [x for row in rows for x in row]
        if not all(map(isfinite, flat)):
            return "non-finite H_hat"
        det = _det(H_hat, rows)
    if not isfinite(det) and not all(map(isfinite, flat)):
        return "non-finite H_hat"
    scale = max(map(abs, flat))
    try:
        bound = 1e-12 * scale ** n
    except OverflowError:  # a float power raises where NumPy gives inf, which every |det| but NaN is below
        bound = math.inf
    if scale == 0.0 or abs(det) <= bound:
        return "singular H_hat"
    return None


def _det(H: np.ndarray, rows: list | None = None) -> float:
    """Determinant of a small matrix (closed form up to 3 x 3, LAPACK beyond)."""
    n = H.shape[0]
    if n == 2:
        (a, b), (c, d) = rows or H.tolist()
        return a * d - b * c
    if n == 3:
        (a, b, c), (d, e, f), (g, h, i) = rows or H.tolist()
        return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    return float(np.linalg.det(H))
