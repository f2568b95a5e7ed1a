"""Excitation presets: the policies that generate the logged data (DESIGN §3).

A preset turns a data configuration into a list of episodes; each episode names the dm-control task
to load and a policy mapping an observation to a torque. Randomness flows from the seed given.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np

import tasks
from linn_bench.core.errors import UsageError
from linn_bench.sim.runner import EpisodePlan, Policy  # noqa: F401  (the plan type is the runner's)


def default_data_config(task: str, preset: str | None = None) -> dict:
    """The default data configuration of ``task`` under ``preset`` (the arm's default preset if None).

    The presets belong to the arm objects (``tasks.get_arm(task).presets``).

    Raises:
        UsageError: for an unknown task or preset.
    """
    arm = tasks.get_arm(task)
    preset = arm.default_preset if preset is None else preset
    if preset not in arm.presets:
        raise UsageError(f"unknown data.preset {preset!r} for {task}; choose from: {', '.join(arm.presets)}")
    return copy.deepcopy(dict(arm.presets[preset].defaults))


def preset_names(task: str) -> tuple[str, ...]:
    """The data presets of an arm."""
    return tuple(tasks.get_arm(task).presets)


def prbs(rng: np.random.Generator, levels: np.ndarray, bit_period: float, duration: float, dt: float) -> np.ndarray:
    """A pseudo-random binary sequence per joint, sampled at ``dt``.

    Each joint switches between its two levels ``levels[j] = [low, high]``; a new random bit is drawn
    every ``bit_period`` (its 1 / (2 bit_period) Hz band edge is the 10 Hz of the paper at 0.05 s).
    """
    n_bits = int(np.ceil(duration / bit_period)) + 1
    bits = rng.integers(0, 2, size=(n_bits, levels.shape[0]))
    per_bit = int(round(bit_period / dt))
    bits = np.repeat(bits, per_bit, axis=0)[: int(np.ceil(duration / dt)) + 1]
    return levels[:, 0] + bits * (levels[:, 1] - levels[:, 0])


def _nominal_gravity(domain: str, mass_scale: float) -> Callable[[np.ndarray], np.ndarray]:
    """Gravity torque of a deliberately wrong nominal model: the plant with its masses scaled."""
    env = tasks.load(domain, "excite", perturbation=tasks.PlantPerturbation(mass_scale=mass_scale))
    physics = env.physics
    zero = np.zeros(physics.n_joints)

    def gravity(q: np.ndarray) -> np.ndarray:
        physics.set_state_qqd(q, zero)
        return physics.bias()

    return gravity


def plan_episodes(task: str, cfg: dict, seed: int) -> list[EpisodePlan]:
    """Turn a data configuration into episodes to run (the planner the arm's preset names)."""
    arm = tasks.get_arm(task)
    preset = cfg["preset"]
    if preset not in arm.presets:
        raise UsageError(f"unknown data.preset {preset!r} for {task}; choose from: {', '.join(arm.presets)}")
    rng = np.random.default_rng(seed)
    return PLANNERS[arm.presets[preset].planner](task, arm.n_joints, cfg, rng)


def _plan_prbs(task: str, n: int, cfg: dict, rng: np.random.Generator) -> list[EpisodePlan]:
    """Open-loop PRBS torques between ``levels`` from a random start, restarting past ``qd_bound``."""
    dt = tasks.DATA_PERIOD
    levels = np.asarray(cfg["levels"], dtype=float)
    # Long enough for the restarts' dropped samples; extended on the fly if not.
    duration = cfg["n_samples"] * dt * 3
    signal = prbs(rng, levels, cfg["bit_period"], duration, dt)
    q0 = rng.uniform(-np.pi, np.pi, size=n)

    def paper_policy(t: float, obs: dict) -> np.ndarray:
        return signal[min(int(round(t / dt)), len(signal) - 1)]

    return [EpisodePlan("excite", {"q0": q0, "qd_bound": cfg["qd_bound"]}, paper_policy, cfg["n_samples"], "prbs")]


def _plan_workspace(task: str, n: int, cfg: dict, rng: np.random.Generator) -> list[EpisodePlan]:
    """PD to random set points (with the gravity of a wrong nominal model) plus a PRBS dither."""
    dt = tasks.DATA_PERIOD
    duration = cfg["n_samples"] * dt
    amp = np.asarray(cfg["prbs_amplitude"], dtype=float)
    signal = prbs(rng, np.stack([-amp, amp], axis=1), cfg["bit_period"], duration, dt)
    n_set = int(np.ceil(duration / cfg["setpoint_period"])) + 1
    setpoints = rng.uniform(-1, 1, size=(n_set, n)) * np.asarray(cfg["setpoint_range"])
    kp, kd = np.asarray(cfg["kp"]), np.asarray(cfg["kd"])
    gravity = _nominal_gravity(task, cfg["nominal_mass_scale"])

    def workspace_policy(t: float, obs: dict) -> np.ndarray:
        k = int(round(t / dt))
        target = setpoints[min(int(t / cfg["setpoint_period"]), n_set - 1)]
        return kp * (target - obs["q"]) - kd * obs["qd"] + gravity(obs["q"]) + signal[min(k, len(signal) - 1)]

    return [EpisodePlan("excite", {"q0": setpoints[0]}, workspace_policy, cfg["n_samples"], "workspace")]


def _plan_tracking(task: str, n: int, cfg: dict, rng: np.random.Generator) -> list[EpisodePlan]:
    """PD tracking (plus a wrong nominal gravity and a PRBS dither) of one sinusoid per period."""
    dt = tasks.DATA_PERIOD
    kp, kd = np.asarray(cfg["kp"]), np.asarray(cfg["kd"])
    gravity = _nominal_gravity(task, cfg["nominal_mass_scale"])
    plans = []
    amp = np.asarray(cfg["dither_amplitude"], dtype=float)
    # Test periods that are not training periods are extra trajectories (collect puts them last).
    extra = [p for p in cfg.get("test_periods", []) if p not in cfg["periods"]]
    for period in [*cfg["periods"], *extra]:
        dither = prbs(rng, np.stack([-amp, amp], axis=1), cfg["bit_period"], period, dt)
        reference = {
            "offset": list(np.deg2rad(cfg["offset_deg"])),
            "amplitude": list(np.deg2rad(cfg["amplitude_deg"])),
            "omega": 2 * np.pi / period,
            "phase": -np.pi / 2,
        }
        ref = tasks.SinusoidReference.build(n, **reference)
        q_start, _, _ = ref(0.0)

        def track_policy(t: float, obs: dict, dither=dither) -> np.ndarray:
            k = min(int(round(t / dt)), len(dither) - 1)
            return (kp * (obs["q_ref"] - obs["q"]) + kd * (obs["qd_ref"] - obs["qd"]) + gravity(obs["q"])
                    + dither[k])

        plans.append(EpisodePlan("track", {"reference": reference, "q0": q_start, "duration": None},
                                 track_policy, int(round(period / dt)), f"T={period:g}s"))
    return plans


#: The episode planners an arm's :class:`tasks.arm.Preset` can name.
PLANNERS: dict[str, Callable[[str, int, dict, np.random.Generator], list[EpisodePlan]]] = {
    "prbs": _plan_prbs, "workspace": _plan_workspace, "tracking": _plan_tracking,
}
