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
    env = tasks.load(domain, plan.task, seed=seed, **plan.task_kwargs)
    ts = env.reset()
    n = env.physics.n_joints
    rows: dict[str, list] = {k: [] for k in ("t", "q0", "qd0", "tau", "q1", "qd1", "segment")}
    segment, restarts, steps = 0, 0, 0
    rng = np.random.default_rng(seed)
    while len(rows["t"]) < plan.n_samples:
        if steps >= max_steps_factor * plan.n_samples:
            raise RuntimeError(f"data collection kept only {len(rows['t'])} of {plan.n_samples} samples")
        steps += 1
        t = float(env.physics.data.time)
        q0, qd0 = ts.observation["q"], ts.observation["qd"]
        tau = np.asarray(plan.policy(t, ts.observation), dtype=float)
        try:
            ts = env.step(tau)
            dropped = bool(ts.observation.get("restarted", [0.0])[0])
        except PhysicsError:
            env.physics.set_state_qqd(rng.uniform(-np.pi, np.pi, n), np.zeros(n))
            ts = _observe(env)
            dropped = True
        if recorder is not None:
            recorder.record("/joint_state", t, {"q": q0, "qd": qd0})
            recorder.record("/command", t, {"tau": tau})
            recorder.record("/excitation", t, {"restarted": float(dropped)})
        if dropped:
            restarts += 1
            segment += 1
            continue
        for key, value in (("t", t), ("q0", q0), ("qd0", qd0), ("tau", tau), ("q1", ts.observation["q"]),
                           ("qd1", ts.observation["qd"]), ("segment", segment)):
            rows[key].append(value)
    return ExcitationLog(**{k: np.asarray(v) for k, v in rows.items()}, restarts=restarts)


def _observe(env):
    """A TimeStep-like holder of the current observation, after the state was set by hand."""
    return dataclasses.make_dataclass("Obs", ["observation"])(env.task.get_observation(env.physics))
