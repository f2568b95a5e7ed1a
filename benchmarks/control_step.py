"""Controller cost per control step for every method, beside a bare MuJoCo step.

Run: ``.venv/bin/python benchmarks/control_step.py [--tasks two_joint three_joint] [--results-dir DIR]``.
Models are trained (or reused) under DIR; no result file is written. Prints one table: median and p99 µs
of the controller's work (p̂, the control law and the update law) per 10 ms control step, over a 20 s
tracking episode run without recording or metrics, and, for scale, ten bare ``mj_step`` calls (one
control period of physics at 1 ms) and one dm-control ``env.step``.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import tasks  # noqa: E402
from linn_bench import config, experiment  # noqa: E402
from linn_bench.methods import METHODS  # noqa: E402
from linn_bench.runner import run_tracking  # noqa: E402


def bare_physics_us(task: str, repeats: int = 2000) -> tuple[float, float]:
    """Median µs of ten raw ``mj_step`` calls and of one dm-control ``env.step``."""
    env = tasks.load(task, "track")
    env.reset()
    model, data = env.physics.model.ptr, env.physics.data.ptr
    raw, wrapped = [], []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        mujoco.mj_step(model, data, 10)
        raw.append(time.perf_counter_ns() - t0)
    env.reset()
    zero = np.zeros(env.physics.n_joints)
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        env.step(zero)
        wrapped.append(time.perf_counter_ns() - t0)
    return float(np.median(raw) / 1e3), float(np.median(wrapped) / 1e3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["two_joint", "three_joint"])
    parser.add_argument("--results-dir", type=Path, default=Path("results"))
    args = parser.parse_args()
    print(f"{'task':<12} {'method':<13} {'median µs':>10} {'p99 µs':>9}  status")
    for task in args.tasks:
        raw, wrapped = bare_physics_us(task)
        print(f"{task:<12} {'10 x mj_step':<13} {raw:>10.1f} {'':>9}  (one control period of bare physics)")
        print(f"{task:<12} {'env.step':<13} {wrapped:>10.1f} {'':>9}  (dm-control, 10 physics steps)")
        for method in METHODS:
            cfg = config.resolve(task, method, {"episode.record": False})
            controller, _, _ = experiment.build_controller(task, method, 0, cfg, args.results_dir, progress=False)
            log = run_tracking(task, cfg, controller, seed=0)
            us = log.step_ns / 1e3
            print(f"{task:<12} {method:<13} {np.median(us):>10.1f} {np.percentile(us, 99):>9.1f}  {log.status}")


if __name__ == "__main__":
    main()
