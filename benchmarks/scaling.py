"""Cost against the number of joints: controller µs per step, inference µs per sample, training time.

Run: ``.venv/bin/python benchmarks/scaling.py [--arms two_joint three_joint ur5e panda] [--out DIR]``.

For each arm (n = 2, 3, 6, 7 by default) it builds every method that runs on n joints without a
trained-model cache or a per-arm configuration (issue 14's arm-object refactor is not done yet):

* the learned models (``linn`` = eq. (21) features, linear; ``linn-aug``; ``linn-mlp``;
  ``linn-convex``; ``delan``; ``lnn``) with their two_joint hyperparameters and ``features = eq21``
  (or ``augmented``) on every arm, fitted on 2,000 random states whose torques are the arm's exact
  inverse dynamics (MuJoCo); the Adam methods for two epochs, ``linn``/``linn-aug`` by least squares;
* the model-free and model-based controllers ``pd``, ``oracle`` (MuJoCo's M and bias) and
  ``slotine-li`` (the pinocchio regressor).

Measured, as medians over random states (one core): the controller's work per control step
(``compute`` + ``adapt``), the one-state forward dynamics of the control model (µs per sample) and
the batched torch forward dynamics over 1,000 states (µs per sample), training seconds per epoch
(per fit for least squares), and ten bare ``mj_step`` calls of the same arm, the scale to compare
with. Writes ``scaling.md`` (table), ``scaling.json`` and ``scaling.png`` (log–log plot) to DIR
(default: a new temporary folder), never to ``results/``.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

import tasks  # noqa: E402
from linn_bench.control.plant import MujocoPlantModel  # noqa: E402
from linn_bench.control.slotine_li import build as build_slotine_li  # noqa: E402
from linn_bench.control.smc import SlidingModeController  # noqa: E402
from linn_bench.core.dataset import Dataset  # noqa: E402
from linn_bench.experiment import config  # noqa: E402
from linn_bench.methods.registry import get_method  # noqa: E402
from linn_bench.training.train import fit  # noqa: E402

LEARNED = ("linn", "linn-aug", "linn-mlp", "linn-convex", "delan", "lnn")
MODEL_FREE = ("pd", "oracle", "slotine-li")
FEATURES = {"linn": "eq21", "linn-aug": "augmented", "linn-mlp": "eq21", "linn-convex": "eq21"}
CONTROL = {"Lambda": 5.0, "Kv": 20.0, "robust": True, "eps_N": 0.01, "gamma": 0.05, "f": 0.01, "kappa": 0.01,
           "leak": "zero", "normalize_mu": 0.0}


def random_states(model: mujoco.MjModel, count: int, rng: np.random.Generator):
    """``q`` inside the joint limits (±π where unlimited), ``qd`` ±2 rad/s, ``qdd`` ±5 rad/s²."""
    lo = np.where(model.jnt_limited, model.jnt_range[:, 0], -np.pi)
    hi = np.where(model.jnt_limited, model.jnt_range[:, 1], np.pi)
    n = model.nv
    return rng.uniform(lo, hi, (count, n)), rng.uniform(-2, 2, (count, n)), rng.uniform(-5, 5, (count, n))


def dataset(model: mujoco.MjModel, count: int, seed: int) -> Dataset:
    """Random states with their exact torques ``M qdd + bias + friction`` from MuJoCo."""
    q, qd, qdd = random_states(model, count, np.random.default_rng(seed))
    plant = MujocoPlantModel(model)
    tau = np.stack([plant.torque(q[i], qd[i], qdd[i], qd[i]) for i in range(count)])
    return Dataset(t=np.zeros(count), q=q, qd=qd, qdd=qdd, tau=tau, q0=q.copy(), qd0=qd.copy(), q1=q.copy(),
                   qd1=qd.copy(), segment=np.arange(count), split={"train": [0, count], "test": [count, count]},
                   meta={"source": "benchmarks/scaling.py", "seed": seed})


def median_us(fn, args_list) -> float:
    times = []
    for args in args_list:
        t0 = time.perf_counter_ns()
        fn(*args)
        times.append(time.perf_counter_ns() - t0)
    return float(np.median(times) / 1e3)


def bare_step_us(model: mujoco.MjModel, repeats: int = 500) -> float:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0) if model.nkey else None
    return median_us(lambda: mujoco.mj_step(model, data, 10), [()] * repeats)


def controller_us(controller, states) -> float:
    def step(q, qd, q_ref):
        controller.compute(q, qd, q_ref, qd, np.zeros_like(q))
        controller.adapt()
    return median_us(step, states)


def batched_forward_us(net, q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor, repeats: int = 3) -> float | None:
    """Median over ``repeats`` (after one warm-up call) of the batched forward dynamics, µs per sample."""
    times = []
    for k in range(repeats + 1):
        t0 = time.perf_counter()
        try:
            net.forward_dynamics(q, qd, tau)
        except ArithmeticError as err:  # a singular learned H on a random state is a result, not a crash
            print(f"{type(net).__name__}: batched forward failed ({err})")
            return None
        if k:
            times.append((time.perf_counter() - t0) / len(q) * 1e6)
    return float(np.median(times))


def measure_arm(arm: str, n_states: int, n_train: int, epochs: int) -> list[dict]:
    model = mujoco.MjModel.from_xml_path(str(tasks.ALL_DOMAINS[arm].xml_path()))
    n = model.nv
    rng = np.random.default_rng(0)
    q, qd, qdd = random_states(model, n_states, rng)
    q_ref = q + rng.uniform(-0.05, 0.05, q.shape)
    states = list(zip(q, qd, q_ref))
    rows = [{"arm": arm, "n": n, "method": "10 x mj_step", "controller_us": bare_step_us(model)}]
    control = {**CONTROL, "Lambda": [5.0] * n, "Kv": [20.0] * n, "eps_N": [0.01] * n}
    for method in MODEL_FREE:
        if method == "slotine-li":
            ctrl = build_slotine_li(arm, {**control, "adapt": True}, dt=0.01)
            cm = ctrl.model
        else:
            cm = MujocoPlantModel(model) if method == "oracle" else None
            ctrl = SlidingModeController({**control, "adapt": False}, cm, 0.01)
        row = {"arm": arm, "n": n, "method": method, "controller_us": controller_us(ctrl, states[:300])}
        if cm is not None:
            tau = [cm.inverse(q[i], qd[i], qdd[i]) for i in range(min(100, len(q)))]
            row["forward_us"] = median_us(cm.forward, [(q[i], qd[i], tau[i]) for i in range(min(100, len(q)))])
        rows.append(row)
    data = dataset(model, n_train, seed=1)
    for method in LEARNED:
        spec = get_method(method)
        model_cfg = config.hyperparams(method, "model", "two_joint")
        if method in FEATURES:
            model_cfg["features"] = FEATURES[method]
        train_cfg = {**config.hyperparams(method, "train", "two_joint"), "threads": 1}
        if train_cfg.get("solver", "adam") == "adam":
            train_cfg.update(epochs=epochs, patience=0, val_fraction=0.0)
        net = spec.build_model(arm, n, model_cfg)
        out = fit(net, data, train_cfg, seed=0, progress=False)
        per_epoch = out["seconds_per_epoch"] if out["epochs"] else out["train_s"]
        cm = net.control_model()
        ctrl = SlidingModeController({**control, "adapt": spec.adaptive}, cm, 0.01)
        tau = [cm.inverse(q[i], qd[i], qdd[i]) for i in range(min(100, len(q)))]
        qt, qdt = torch.as_tensor(q[:1000]), torch.as_tensor(qd[:1000])
        taut = torch.as_tensor(np.resize(np.stack(tau), (len(qt), n)))
        batched = batched_forward_us(net, qt, qdt, taut)

        def one(qi, qdi, ti):
            try:
                cm.forward(qi, qdi, ti)
            except ArithmeticError:
                pass
        rows.append({"arm": arm, "n": n, "method": method, "controller_us": controller_us(ctrl, states[:300]),
                     "forward_us": median_us(one, [(q[i], qd[i], tau[i]) for i in range(min(100, len(q)))]),
                     "batched_forward_us": batched, "train_s_per_epoch": per_epoch,
                     "solver": out["solver"]})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def write_table(rows: list[dict], path: Path) -> None:
    def f(x):
        return "" if x is None else f"{x:.3g}"
    lines = ["| arm | n | method | controller µs/step | forward µs/sample (one state) | "
             "forward µs/sample (batch 1000, torch) | train s/epoch (s/fit for lstsq) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['arm']} | {r['n']} | {r['method']} | {f(r.get('controller_us'))} | {f(r.get('forward_us'))} "
                     f"| {f(r.get('batched_forward_us'))} | {f(r.get('train_s_per_epoch'))} |")
    path.write_text("\n".join(lines) + "\n")


def plot(rows: list[dict], path: Path) -> None:
    """Log–log panels against n; one colour per method, one line through the first arm of each n
    (further arms with the same n, e.g. iiwa14 beside panda, as open markers)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullFormatter

    methods = list(dict.fromkeys(r["method"] for r in rows))
    colours = {m: plt.cm.tab10(i % 10) for i, m in enumerate(methods)}
    first_arm: dict[int, str] = {}
    for r in rows:
        first_arm.setdefault(r["n"], r["arm"])
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    for ax, key, title in zip(axes, ("controller_us", "forward_us", "train_s_per_epoch"),
                              ("controller µs per control step", "forward dynamics µs per sample (one state)",
                               "training s per epoch (s per fit: lstsq)")):
        for method in methods:
            main = sorted((r["n"], r[key]) for r in rows
                          if r["method"] == method and r.get(key) and first_arm[r["n"]] == r["arm"])
            extra = [(r["n"], r[key]) for r in rows
                     if r["method"] == method and r.get(key) and first_arm[r["n"]] != r["arm"]]
            if main:
                ns, ys = zip(*main)
                ax.loglog(ns, ys, "o-", color=colours[method], label=method)
            if extra:
                ns, ys = zip(*extra)
                ax.loglog(ns, ys, "o", mfc="none", color=colours[method])
        ns = sorted(first_arm)
        ax.set_xticks(ns, labels=[f"{n}\n{first_arm[n]}" for n in ns])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel("joints n (open markers: iiwa14 at n = 7)")
        ax.set_title(title, fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="center right", fontsize=8)
    fig.tight_layout(rect=(0, 0, 0.9, 1))
    fig.savefig(path, dpi=110)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--arms", nargs="+", default=["two_joint", "three_joint", "ur5e", "panda"])
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--states", type=int, default=400)
    parser.add_argument("--train-samples", type=int, default=2000)
    parser.add_argument("--epochs", type=int, default=2)
    parser.add_argument("--replot", type=Path, default=None, help="redraw the table and plot from a scaling.json")
    args = parser.parse_args()
    if args.replot is not None:
        rows = json.loads(args.replot.read_text())
        write_table(rows, args.replot.with_suffix(".md"))
        plot(rows, args.replot.with_suffix(".png"))
        print(args.replot.with_suffix(".md").read_text())
        return
    torch.set_num_threads(1)
    out = args.out or Path(tempfile.mkdtemp(prefix="scaling_"))
    out.mkdir(parents=True, exist_ok=True)
    rows = [r for arm in args.arms for r in measure_arm(arm, args.states, args.train_samples, args.epochs)]
    (out / "scaling.json").write_text(json.dumps(rows, indent=1))
    write_table(rows, out / "scaling.md")
    plot(rows, out / "scaling.png")
    print((out / "scaling.md").read_text())
    print(f"written to {out}")


if __name__ == "__main__":
    main()
