"""The control loop's cost as ratios to what was measured beside it in the same run (issue 13).

Run: ``.venv/bin/python benchmarks/loop.py [--tasks ...] [--methods ...] [--periods 0.01 0.001]
[--repeats 5] [--results-dir DIR]``. Models are trained (or reused) under DIR; every run writes into a
temporary directory. Prints, in one run:

* **bare import**: a fresh interpreter importing torch, mujoco and dm-control (what the project's
  stack costs before any of its own code runs), and **bare physics**: ``mj_step`` for the episode's
  simulated time at the 1 ms physics step, per arm;
* **main**: ``linn-bench run <task> --method linn`` with its model cached, as a multiple of the bare import;
* per arm, control period and method: the **controller** (median of its per-step work: p̂, the control
  law, the update law) over the physics of one control step, and the **episode** with recording on
  (the loop, the probes computing p, the Lyapunov value, the one-step prediction and the weight norms,
  and the MCAP file) over the bare physics of the same simulated time.

Every figure is the median of ``--repeats`` runs (the episode) or of every step (the controller); the
machine is shared, so read the ratios, not the absolute times. The script works on older checkouts too
(periods they do not support are skipped), so that before/after figures are measured the same way.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import tasks  # noqa: E402
from linn_bench import config, experiment  # noqa: E402
from linn_bench.errors import UsageError  # noqa: E402
from linn_bench.methods import METHODS  # noqa: E402
from linn_bench.recording import EpisodeRecorder  # noqa: E402
from linn_bench.runner import run_tracking  # noqa: E402

BARE_IMPORT = ("import os; os.environ.setdefault('MUJOCO_GL', 'egl'); import torch, mujoco; "
               "from dm_control.rl import control; from dm_control.suite import base")
PHYSICS_STEP = 0.001


def bare_import_s(repeats: int) -> float:
    """Median wall time of a fresh interpreter importing the stack."""
    return _median_wall([sys.executable, "-c", BARE_IMPORT], repeats)


def main_command_s(task: str, method: str, results_dir: Path, repeats: int, duration: float) -> float:
    """Median wall time of ``linn-bench run`` (model cached: one warm-up run first)."""
    exe = Path(sys.executable).with_name("linn-bench")
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [str(exe), "run", task, "--method", method, "--results-dir", str(results_dir), "--quiet",
               "--duration", str(duration)]
        _link_models(results_dir, Path(tmp))
        cmd[cmd.index("--results-dir") + 1] = tmp
        subprocess.run(cmd, check=True, capture_output=True)
        return _median_wall(cmd, repeats)


def _link_models(src: Path, dst: Path) -> None:
    """Let a temporary results tree see the trained models and datasets of ``src``."""
    for name in ("models", "datasets"):
        if (src / name).exists():
            (dst / name).symlink_to((src / name).resolve(), target_is_directory=True)


def _median_wall(cmd: list[str], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def bare_physics_s(task: str, duration: float, repeats: int) -> float:
    """Median wall time of ``duration`` seconds of raw ``mj_step`` at the 1 ms physics step."""
    env = tasks.load(task, "track")
    model, data = env.physics.model.ptr, env.physics.data.ptr
    steps = int(round(duration / PHYSICS_STEP))
    times = []
    for _ in range(repeats):
        env.reset()
        t0 = time.perf_counter()
        for _ in range(steps // 10):
            mujoco.mj_step(model, data, 10)
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def episode(task: str, method: str, period: float, duration: float, results_dir: Path) -> tuple[float, float, str]:
    """Wall time of one recorded episode, the controller's median µs per step, and the status."""
    overrides = {"episode.duration": duration}
    if abs(period - 0.01) > 1e-12:
        overrides["control.period"] = period
    cfg = config.resolve(task, method, overrides)
    controller, control_model, _ = experiment.build_controller(task, method, 0, cfg, results_dir, progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        recorder = EpisodeRecorder(Path(tmp) / "episode.mcap", {"task": task, "method": method, "config": cfg})
        log = run_tracking(task, cfg, controller, 0, recorder=recorder, predictor=control_model)
        recorder.close()
        wall = time.perf_counter() - t0
    return wall, float(np.median(log.step_ns) / 1e3), log.status


def supports(task: str, period: float) -> bool:
    """Whether this checkout has ``control.period`` (older ones run at 10 ms only)."""
    if abs(period - 0.01) < 1e-12:
        return True
    try:
        config.resolve(task, "pd", {"control.period": period})
    except UsageError:
        return False
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["two_joint", "three_joint"])
    parser.add_argument("--methods", nargs="+", default=list(METHODS))
    parser.add_argument("--periods", nargs="+", type=float, default=[0.01, 0.001])
    parser.add_argument("--duration", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--main-method", default="linn")
    parser.add_argument("--no-main", action="store_true", help="skip the main-command figure")
    parser.add_argument("--results-dir", type=Path, default=Path("results"))
    args = parser.parse_args()

    imp = bare_import_s(args.repeats)
    print(f"bare import (torch + mujoco + dm_control): {imp:.2f} s (median of {args.repeats})")
    if not args.no_main:
        task = args.tasks[0]
        main_s = main_command_s(task, args.main_method, args.results_dir, args.repeats, args.duration)
        print(f"main: linn-bench run {task} --method {args.main_method} ({args.duration:g} s, model cached): "
              f"{main_s:.2f} s = {main_s / imp:.2f} x bare import")
    print()
    print(f"{'task':<12} {'period':>7} {'method':<13} {'ctrl µs':>8} {'ctrl/phys':>9} {'episode s':>9} "
          f"{'ep/phys':>8}  status")
    for task in args.tasks:
        phys = bare_physics_s(task, args.duration, args.repeats)
        print(f"{task:<12} {'':>7} {'bare physics':<13} {'':>8} {'':>9} {phys:>9.3f} {1.0:>8.2f}  "
              f"({args.duration:g} s of mj_step at 1 ms)")
        for period in args.periods:
            if not supports(task, period):
                print(f"{task:<12} {period * 1e3:>5.0f}ms  (control.period not supported by this checkout)")
                continue
            n_steps = round(args.duration / period)
            phys_step_us = phys / n_steps * 1e6
            for method in args.methods:
                walls, ctrl = [], []
                for _ in range(args.repeats):
                    wall, us, status = episode(task, method, period, args.duration, args.results_dir)
                    walls.append(wall)
                    ctrl.append(us)
                wall, us = float(np.median(walls)), float(np.median(ctrl))
                print(f"{task:<12} {period * 1e3:>5.0f}ms {method:<13} {us:>8.1f} {us / phys_step_us:>9.2f} "
                      f"{wall:>9.3f} {wall / phys:>8.2f}  {status}", flush=True)


if __name__ == "__main__":
    main()
