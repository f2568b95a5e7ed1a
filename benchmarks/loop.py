"""The control loop's cost as ratios to what was measured beside it in the same run (issue 13).

Run: ``.venv/bin/python benchmarks/loop.py [--tasks ...] [--methods ...] [--periods 0.01 0.001]
[--repeats 5] [--results-dir DIR]``. Models are trained (or reused) under DIR; every run writes into a
temporary directory. Prints, in one run:

* **bare import**: a fresh interpreter importing torch, mujoco and dm-control (what the project's
  stack costs before any of its own code runs), and **bare physics**: ``mj_step`` for the episode's
  simulated time at the 1 ms physics step, per arm;
* **main**: ``linn-bench run <task> --method linn`` with its model cached, as a multiple of the bare import;
* per arm, control period and method: the **controller** (median of its per-step work: p̂, the control
  law, the update law) over the median of one control period of bare ``mj_step``, and the **episode**
  with recording on
  (the loop from reset to the last step, with the probes computing p, the Lyapunov value, the one-step
  prediction and the weight norms, and the MCAP file up to its close; ``episode_wall_s`` of
  ``result.json`` plus the close; not the building of the environment) over the bare physics of the
  same simulated time; ``cpu/phys`` is the same ratio in CPU time (``time.process_time``), which the
  time slices a loaded machine hands out do not inflate.

Every figure is the median of ``--repeats`` runs (the episode) or of every step (the controller); the
machine is shared, so read the ratios, not the absolute times. The script works on older checkouts too
(periods they do not support are skipped), so that before/after figures are measured the same way.
"""

from __future__ import annotations

import argparse
import os
import resource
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
from linn_bench.core.errors import UsageError  # noqa: E402
from linn_bench.experiment import config  # noqa: E402
from linn_bench.experiment import run as experiment
from linn_bench.experiment.spec import RunSpec
from linn_bench.methods.registry import METHODS  # noqa: E402
from linn_bench.sim.recording import EpisodeRecorder  # noqa: E402
from linn_bench.sim.runner import run_tracking  # noqa: E402

# The stack the project needs: torch, mujoco, and dm-control's MuJoCo wrapper and RL environment
# (not dm_control.suite, whose __init__ loads every suite domain and SciPy).
BARE_IMPORT = ("import os; os.environ.setdefault('MUJOCO_GL', 'egl'); import torch, mujoco; "
               "from dm_control import mujoco as _; from dm_control.rl import control")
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
    times, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), _children_cpu()
        subprocess.run(cmd, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
        cpus.append(_children_cpu() - c0)
    CPU[" ".join(cmd)] = float(np.median(cpus))
    return float(np.median(times))


CPU: dict[str, float] = {}  # command -> median CPU seconds (user + system) of its last timing


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def bare_physics_s(task: str, duration: float, repeats: int) -> tuple[float, float]:
    """Median wall and CPU time of ``duration`` seconds of raw ``mj_step`` at the 1 ms physics step."""
    env = tasks.load(task, "track")
    model, data = env.physics.model.ptr, env.physics.data.ptr
    steps = int(round(duration / PHYSICS_STEP))
    times, cpu = [], []
    for _ in range(repeats):
        env.reset()
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps // 10):
            mujoco.mj_step(model, data, 10)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(times)), float(np.median(cpu))


def physics_step_us(task: str, period: float, repeats: int = 3000) -> float:
    """Median µs of one control period of raw ``mj_step`` (the controller's yardstick: medians both)."""
    env = tasks.load(task, "track")
    env.reset()
    model, data = env.physics.model.ptr, env.physics.data.ptr
    n = int(round(period / PHYSICS_STEP))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        mujoco.mj_step(model, data, n)
        times.append(time.perf_counter_ns() - t0)
    return float(np.median(times) / 1e3)


def _accepted(task: str, method: str, extra: dict) -> dict:
    """The ``--set`` overrides this method's configuration has keys for (e.g. no epochs for lstsq)."""
    out = {}
    for key, value in extra.items():
        prefix, sep, rest = key.partition(":")
        if sep:
            if prefix != task:
                continue
            key = rest
        try:
            config.resolve(task, method, {key: value})
        except UsageError:
            continue
        out[key] = value
    return out


def episode(task: str, method: str, period: float, duration: float, results_dir: Path,
            extra: dict | None = None) -> tuple[float, float, str, float]:
    """Wall time of one recorded episode, the controller's median µs per step, the status, and the
    episode's CPU time (NaN on checkouts whose log has none)."""
    overrides = {"episode.duration": duration, **_accepted(task, method, extra or {})}
    try:  # always explicit: a method's own default period may differ (three_joint and E2 run at 1 ms)
        cfg = config.resolve(task, method, {**overrides, "control.period": period})
    except UsageError:  # a checkout from before control.period: 10 ms only
        if abs(period - 0.01) > 1e-12:
            raise
        cfg = config.resolve(task, method, overrides)
    controller, control_model, _ = experiment.build_controller(RunSpec.from_config(task, method, 0, cfg), cfg, results_dir, progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        recorder = EpisodeRecorder(Path(tmp) / "episode.mcap", {"task": task, "method": method, "config": cfg})
        log = run_tracking(task, cfg, controller, 0, recorder=recorder, predictor=control_model)
        t0, c0 = time.perf_counter(), time.process_time()
        recorder.close()
        wall = log.wall_s + time.perf_counter() - t0  # the loop with its probes (result.json's episode_wall_s)
        cpu = getattr(log, "cpu_s", float("nan")) + time.process_time() - c0
    return wall, float(np.median(log.step_ns) / 1e3), log.status, cpu


def trained(task: str, method: str, results_dir: Path, extra: dict) -> bool:
    """Whether a learned method's model is already in the cache (the benchmark does not train)."""
    spec = METHODS[method]
    if not spec.learned:
        return True
    from linn_bench.training import train as training

    cfg = config.resolve(task, method, _accepted(task, method, extra))
    try:
        return training.load_trained(task, spec.model_method, 0, cfg, results_dir) is not None
    except Exception:  # noqa: BLE001 - a damaged or foreign cache entry: treat as missing
        return False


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
    parser.add_argument("--main-duration", type=float, default=20.0, help="episode length of the main command")
    parser.add_argument("--no-main", action="store_true", help="skip the main-command figure")
    parser.add_argument("--results-dir", type=Path, default=Path("results"))
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override for every run whose configuration has the key; TASK:KEY=VALUE for one arm "
                             "(e.g. three_joint:train.epochs=20 to time the controllers of quickly trained models)")
    parser.add_argument("--skip-untrained", action="store_true", help="skip methods whose model is not cached")
    args = parser.parse_args()
    extra = config.parse_set(args.set)

    imp = bare_import_s(args.repeats)
    imp_cpu = CPU.popitem()[1]
    print(f"bare import (torch + mujoco + dm_control): {imp:.2f} s (median of {args.repeats}; CPU {imp_cpu:.2f} s)")
    if not args.no_main:
        task = args.tasks[0]
        main_s = main_command_s(task, args.main_method, args.results_dir, args.repeats, args.main_duration)
        main_cpu = CPU.popitem()[1]
        print(f"main: linn-bench run {task} --method {args.main_method} ({args.main_duration:g} s, model cached): "
              f"{main_s:.2f} s = {main_s / imp:.2f} x bare import (CPU: {main_cpu:.2f} s = {main_cpu / imp_cpu:.2f} x)")
    print()
    print(f"{'task':<12} {'period':>7} {'method':<13} {'ctrl µs':>8} {'ctrl/phys':>9} {'episode s':>9} "
          f"{'ep/phys':>8} {'cpu/phys':>8}  status")
    for task in args.tasks:
        phys, phys_cpu = bare_physics_s(task, args.duration, args.repeats)
        print(f"{task:<12} {'':>7} {'bare physics':<13} {'':>8} {'':>9} {phys:>9.3f} {1.0:>8.2f} {1.0:>8.2f}  "
              f"({args.duration:g} s of mj_step at 1 ms; CPU {phys_cpu:.3f} s)")
        for period in args.periods:
            if not supports(task, period):
                print(f"{task:<12} {period * 1e3:>5.0f}ms  (control.period not supported by this checkout)")
                continue
            phys_step_us = physics_step_us(task, period)
            print(f"{task:<12} {period * 1e3:>5.0f}ms {'mj_step':<13} {phys_step_us:>8.1f} {1.0:>9.2f}  "
                  f"{'':>9} {'':>8}  (median of one control period of bare physics)")
            for method in args.methods:
                if args.skip_untrained and not trained(task, method, args.results_dir, extra):
                    print(f"{task:<12} {period * 1e3:>5.0f}ms {method:<13} (model not trained under "
                          f"{args.results_dir}: skipped)")
                    continue
                walls, ctrl, cpus = [], [], []
                for _ in range(args.repeats):
                    wall, us, status, cpu = episode(task, method, period, args.duration, args.results_dir, extra)
                    walls.append(wall)
                    ctrl.append(us)
                    cpus.append(cpu)
                wall, us, cpu = float(np.median(walls)), float(np.median(ctrl)), float(np.median(cpus))
                print(f"{task:<12} {period * 1e3:>5.0f}ms {method:<13} {us:>8.1f} {us / phys_step_us:>9.2f} "
                      f"{wall:>9.3f} {wall / phys:>8.2f} {cpu / phys_cpu:>8.2f}  {status}", flush=True)


if __name__ == "__main__":
    main()
