"""The one place that steps an environment: data-collection episodes and tracking episodes.

Recording is passed in (an object with ``record(topic, t, payload)``), never reached for from a model.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol

import numpy as np
from dm_control.rl.control import PhysicsError

import tasks
from linn_bench.data.presets import EpisodePlan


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
    """Arrays of one tracking episode, one row per control step (only the steps that ran)."""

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
    status: str
    diverged_at_s: float | None
    reason: str | None
    wall_s: float
    period: float = tasks.DEFAULT_CONTROL_PERIOD


def run_tracking(domain: str, cfg: dict, controller, seed: int, recorder: Recorder | None = None,
                 predictor=None) -> TrackingLog:
    """Run the tracking episode of ``cfg`` with ``controller`` in the dm-control task.

    MuJoCo is the plant; the controller sees only q, qd and the reference. The true plant's ``p``
    (for the mismatch ``ε = p − p̂``) and, when ``predictor`` is given, the model's one-step
    prediction with the weights of that moment are computed beside the controller and are not part
    of its timed work. The episode ends early, with status ``diverged``, at a non-finite or
    out-of-bound state, a non-finite torque, a singular ``Ĥ``, or an unstable simulation.
    """
    import time

    from linn_bench.control.plant import MujocoPlantModel
    from linn_bench.metrics import simulate

    episode = cfg["episode"]
    dt = float(cfg["control"]["period"])
    if abs(float(getattr(controller, "dt", dt)) - dt) > 1e-12:
        raise ValueError(f"the controller integrates at {controller.dt} s but control.period is {dt} s")
    env = tasks.load(domain, "track", seed=seed, reference=cfg["reference"], q0=cfg["initial"]["q"],
                     qd0=cfg["initial"]["qd"], perturbation=tasks.PlantPerturbation(**cfg["plant"]),
                     duration=episode["duration"], control_period=dt)
    ts = env.reset()
    plant = MujocoPlantModel(env.physics.model.ptr)
    n_steps = int(round(episode["duration"] / dt))
    n = env.physics.n_joints
    buf = {k: np.full((n_steps, n), np.nan) for k in
           ("q", "qd", "q_ref", "qd_ref", "qdd_ref", "tau", "e", "s", "p_hat", "p", "q_next", "qd_next", "q_pred", "qd_pred")}
    t_arr = np.zeros(n_steps)
    step_ns = np.zeros(n_steps, dtype=np.int64)
    lyap = np.full(n_steps, np.nan)
    q_bound = float(episode["q_bound"])
    status, diverged_at, reason = "ok", None, None
    perf = time.perf_counter_ns
    wall0 = time.perf_counter()
    k = 0
    for k in range(n_steps):
        obs = ts.observation
        t = k * dt
        q, qd = obs["q"], obs["qd"]
        t0 = perf()
        info = controller.compute(q, qd, obs["q_ref"], obs["qd_ref"], obs["qdd_ref"])
        t1 = perf()
        if predictor is not None:
            pred = simulate(predictor, q, qd, info.tau[None, :], dt, substeps=1)
            buf["q_pred"][k], buf["qd_pred"][k] = pred.q[0], pred.qd[0]
        t2 = perf()
        controller.adapt()
        step_ns[k] = (t1 - t0) + (perf() - t2)
        t_arr[k] = t
        p = plant.torque(q, qd, info.s1, info.s2)
        H_true = plant.mass_matrix(q, qd)
        lyap[k] = 0.5 * info.s @ H_true @ info.s
        for key, value in (("q", q), ("qd", qd), ("q_ref", obs["q_ref"]), ("qd_ref", obs["qd_ref"]),
                           ("qdd_ref", obs["qdd_ref"]), ("tau", info.tau), ("e", info.e), ("s", info.s),
                           ("p_hat", info.p_hat), ("p", p)):
            buf[key][k] = value
        if recorder is not None:
            recorder.record("/joint_state", t, {"q": q, "qd": qd})
            recorder.record("/reference", t, {"q": obs["q_ref"], "qd": obs["qd_ref"], "qdd": obs["qdd_ref"]})
            recorder.record("/command", t, {"tau": info.tau})
            recorder.record("/sliding", t, {"e": info.e, "s": info.s})
            recorder.record("/model", t, {"p_hat": info.p_hat, "p": p, "eps": p - info.p_hat})
            norms = controller.weight_norms()
            if norms:
                recorder.record("/adaptation", t, norms)
        reason = _check_control(info)
        if reason is None:
            try:
                ts = env.step(info.tau)
            except PhysicsError as err:
                reason = f"unstable simulation ({err})"
        if reason is None:
            q1, qd1 = ts.observation["q"], ts.observation["qd"]
            buf["q_next"][k], buf["qd_next"][k] = q1, qd1
            if not (np.all(np.isfinite(q1)) and np.all(np.isfinite(qd1))):
                reason = "non-finite state"
            elif np.max(np.abs(q1)) > q_bound:
                reason = f"|q| passed the bound {q_bound:.3g} rad"
        if reason is not None:
            status, diverged_at = "diverged", round(t, 6)
            break
    ran = k + 1
    wall = time.perf_counter() - wall0
    cut = {key: v[:ran] for key, v in buf.items()}
    return TrackingLog(t=t_arr[:ran], **cut, step_ns=step_ns[:ran], lyapunov=lyap[:ran], status=status,
                       diverged_at_s=diverged_at, reason=reason, wall_s=wall, period=dt)


def _check_control(info) -> str | None:
    """Why the controller's output cannot be applied, or None."""
    H_hat = info.H_hat
    if not np.all(np.isfinite(info.tau)):
        return "non-finite torque"
    if H_hat is not None:
        if not np.all(np.isfinite(H_hat)):
            return "non-finite H_hat"
        scale = float(np.max(np.abs(H_hat)))
        if scale == 0.0 or abs(np.linalg.det(H_hat)) <= 1e-12 * scale ** H_hat.shape[0]:
            return "singular H_hat"
    return None

