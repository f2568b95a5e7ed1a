"""Excitation presets: the policies that generate the logged data (DESIGN §3).

A preset turns a data configuration into a list of episodes; each episode names the dm-control task
to load and a policy mapping an observation to a torque. Randomness flows from the seed given.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

import tasks
from linn_bench.errors import UsageError
from linn_bench.runner import EpisodePlan, Policy  # noqa: F401  (the plan type is the runner's)


#: Default data configuration of each task and preset. Keys are validated against these.
DEFAULTS: dict[str, dict[str, dict]] = {
    "two_joint": {
        "paper": {
            "preset": "paper",
            "n_samples": 5000,
            "n_train": 4000,
            "levels": [[30.0, 50.0], [5.0, 15.0]],
            "bit_period": 0.05,
            "qd_bound": 15.0,
            "noise_std_q": 0.0,
            "noise_std_qd": 0.0,
        },
        "workspace": {
            "preset": "workspace",
            "n_samples": 5000,
            "n_train": 4000,
            "setpoint_range": [0.3, 0.3],
            "setpoint_period": 1.0,
            "kp": [200.0, 60.0],
            "kd": [30.0, 8.0],
            "prbs_amplitude": [10.0, 3.0],
            "bit_period": 0.05,
            "nominal_mass_scale": 0.85,
            "noise_std_q": 0.0,
            "noise_std_qd": 0.0,
        },
    },
    "three_joint": {
        # Section 4.2 as printed: five closed-loop trajectories, one period each, no dither, all
        # 5,000 samples for training; a sixth trajectory (T = 12 s, not a training period) is the
        # held-out closed-loop test. The offline fit is gradient descent on eq. (9) (linn.toml).
        "paper": {
            "preset": "paper",
            "periods": [5.0, 7.0, 10.0, 13.0, 15.0],
            "offset_deg": [27.5, 42.5, 50.0],
            "amplitude_deg": [27.5, 42.5, 47.0],
            "test_periods": [12.0],
            "kp": [150.0, 600.0, 300.0],
            "kd": [20.0, 60.0, 25.0],
            "nominal_mass_scale": 0.8,
            "dither_amplitude": [0.0, 0.0, 0.0],
            "bit_period": 0.05,
            "noise_std_q": 0.0,
            "noise_std_qd": 0.0,
        },
        # Beyond the paper: a PRBS dither on the same trajectories makes the dictionary model
        # identifiable, and exact least squares then recovers it (linn.toml's preset table).
        # The T = 15 s trajectory is the test part.
        "identifiable": {
            "preset": "identifiable",
            "periods": [5.0, 7.0, 10.0, 13.0, 15.0],
            "offset_deg": [27.5, 42.5, 50.0],
            "amplitude_deg": [27.5, 42.5, 47.0],
            "test_periods": [15.0],
            "kp": [150.0, 600.0, 300.0],
            "kd": [20.0, 60.0, 25.0],
            "nominal_mass_scale": 0.8,
            "dither_amplitude": [2.0, 10.0, 4.0],
            "bit_period": 0.05,
            "noise_std_q": 0.0,
            "noise_std_qd": 0.0,
        },
    },
}


def default_data_config(task: str, preset: str = "paper") -> dict:
    """The default data configuration of ``task`` under ``preset``.

    Raises:
        UsageError: for an unknown task or preset.
    """
    if task not in DEFAULTS:
        raise UsageError(f"unknown task {task!r}; choose from: {', '.join(DEFAULTS)}")
    presets = DEFAULTS[task]
    if preset not in presets:
        raise UsageError(f"unknown data.preset {preset!r} for {task}; choose from: {', '.join(presets)}")
    return {**presets[preset]}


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
    """Turn a data configuration into episodes to run."""
    rng = np.random.default_rng(seed)
    dt = tasks.DATA_PERIOD
    preset = cfg["preset"]
    if task == "two_joint" and preset == "paper":
        levels = np.asarray(cfg["levels"], dtype=float)
        # Long enough for the restarts' dropped samples; extended on the fly if not.
        duration = cfg["n_samples"] * dt * 3
        signal = prbs(rng, levels, cfg["bit_period"], duration, dt)
        q0 = rng.uniform(-np.pi, np.pi, size=2)

        def paper_policy(t: float, obs: dict) -> np.ndarray:
            return signal[min(int(round(t / dt)), len(signal) - 1)]

        return [EpisodePlan("excite", {"q0": q0, "qd_bound": cfg["qd_bound"]}, paper_policy, cfg["n_samples"], "prbs")]
    if task == "two_joint" and preset == "workspace":
        duration = cfg["n_samples"] * dt
        amp = np.asarray(cfg["prbs_amplitude"], dtype=float)
        signal = prbs(rng, np.stack([-amp, amp], axis=1), cfg["bit_period"], duration, dt)
        n_set = int(np.ceil(duration / cfg["setpoint_period"])) + 1
        setpoints = rng.uniform(-1, 1, size=(n_set, 2)) * np.asarray(cfg["setpoint_range"])
        kp, kd = np.asarray(cfg["kp"]), np.asarray(cfg["kd"])
        gravity = _nominal_gravity("two_joint", cfg["nominal_mass_scale"])

        def workspace_policy(t: float, obs: dict) -> np.ndarray:
            k = int(round(t / dt))
            target = setpoints[min(int(t / cfg["setpoint_period"]), n_set - 1)]
            return kp * (target - obs["q"]) - kd * obs["qd"] + gravity(obs["q"]) + signal[min(k, len(signal) - 1)]

        return [EpisodePlan("excite", {"q0": setpoints[0]}, workspace_policy, cfg["n_samples"], "workspace")]
    if task == "three_joint" and preset in ("paper", "identifiable"):
        kp, kd = np.asarray(cfg["kp"]), np.asarray(cfg["kd"])
        gravity = _nominal_gravity("three_joint", cfg["nominal_mass_scale"])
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
            ref = tasks.SinusoidReference.build(3, **reference)
            q_start, _, _ = ref(0.0)

            def track_policy(t: float, obs: dict, dither=dither) -> np.ndarray:
                k = min(int(round(t / dt)), len(dither) - 1)
                return (kp * (obs["q_ref"] - obs["q"]) + kd * (obs["qd_ref"] - obs["qd"]) + gravity(obs["q"])
                        + dither[k])

            plans.append(EpisodePlan("track", {"reference": reference, "q0": q_start, "duration": None},
                                     track_policy, int(round(period / dt)), f"T={period:g}s"))
        return plans
    raise UsageError(f"unknown data.preset {preset!r} for {task}; choose from: {', '.join(DEFAULTS.get(task, {}))}")
