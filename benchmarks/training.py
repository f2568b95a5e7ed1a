"""Training cost per method and arm: CPU and wall seconds of each fit, with its test τ nMSE.

Run: ``.venv/bin/python benchmarks/training.py [--arms panda iiwa14 ur5e] [--methods lnn delan ...]
[--seed 0] [--set KEY=VALUE ...] [--metrics] [--results-dir DIR] [--out DIR]``.

Each (arm, method) is fitted once with the run's resolved configuration (the arm's hyperparameter
TOMLs; ``--set`` as for ``linn-bench train``, e.g. ``--set train.epochs=60``), on the arm's dataset for
the seed (collected or reused under ``--results-dir``, default a new temporary folder), on one thread
(as a sweep worker), all in one process. It prints and writes to ``--out`` (``training.md``,
``training.json``; default a new temporary folder, never ``results/``) per fit: the epochs run,
``time.process_time`` and wall seconds of :func:`linn_bench.training.train.fit` (the CPU figure is
what a loaded machine does not inflate), CPU seconds per epoch, and the test τ nMSE per joint. No
model is cached. To compare two versions of the code, run the script under each (e.g.
``PYTHONPATH=<other checkout>``) on the same ``--results-dir``.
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

import numpy as np  # noqa: E402
import torch  # noqa: E402

from linn_bench.data import get_dataset  # noqa: E402
from linn_bench.experiment import config  # noqa: E402
from linn_bench.methods.registry import get_method  # noqa: E402
from linn_bench.metrics import identification  # noqa: E402
from linn_bench.training.train import fit  # noqa: E402

ARMS = ("panda", "iiwa14", "ur5e")
METHODS = ("lnn", "delan", "linn-mlp", "linn-convex", "linn", "linn-aug")


def _overrides(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, _, value = item.partition("=")
        try:
            out[key] = json.loads(value)
        except ValueError:
            out[key] = value
    return out


def measure(arm: str, method: str, seed: int, overrides: dict, results_dir: Path, with_metrics: bool = False) -> dict:
    """One fit of ``method`` on ``arm``: epochs, CPU and wall seconds, CPU s/epoch, test τ nMSE; with
    ``with_metrics`` also the CPU seconds of the post-training identification metrics that
    ``linn-bench train`` computes (``metrics_cpu_s``)."""
    cfg = config.resolve(arm, method, overrides)
    data = get_dataset(arm, cfg["data"], seed, results_dir, progress=False)
    m = get_method(method)
    model = m.build_model(arm, data.n_joints, cfg["model"])
    info = fit(model, data, cfg["train"], seed, progress=False)
    nmse = identification.tau_metrics(model, data.part("test"))["test_tau_nmse"]
    epochs = info["epochs"]
    metrics_cpu = None
    if with_metrics:
        c0 = time.process_time()
        identification.identification_metrics(model, data.part("test"), arm)
        metrics_cpu = time.process_time() - c0
    return {"arm": arm, "method": method, "seed": seed, "epochs": epochs, "train_cpu_s": info["train_cpu_s"],
            "train_s": info["train_s"], "cpu_s_per_epoch": info["train_cpu_s"] / epochs if epochs else None,
            "test_tau_nmse": [float(x) for x in nmse], "metrics_cpu_s": metrics_cpu}


def table(rows: list[dict]) -> str:
    """Markdown table of the measurements."""
    lines = ["| arm | method | epochs | train CPU s | train wall s | CPU s/epoch | metrics CPU s | test τ nMSE (per joint) |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |"]
    for r in rows:
        per = "—" if r["cpu_s_per_epoch"] is None else f"{r['cpu_s_per_epoch']:.3f}"
        nmse = ", ".join(f"{x:.3g}" for x in r["test_tau_nmse"])
        met = "—" if r["metrics_cpu_s"] is None else f"{r['metrics_cpu_s']:.2f}"
        lines.append(f"| {r['arm']} | {r['method']} | {r['epochs']} | {r['train_cpu_s']:.2f} | {r['train_s']:.2f} | "
                     f"{per} | {met} | {nmse} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--arms", nargs="+", default=list(ARMS))
    p.add_argument("--methods", nargs="+", default=list(METHODS))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--results-dir", type=Path, default=None, help="dataset cache (default: a temporary folder)")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--metrics", action="store_true", help="also time the post-training identification metrics")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    results_dir = args.results_dir or Path(tempfile.mkdtemp(prefix="linn-train-bench-"))
    out = args.out or Path(tempfile.mkdtemp(prefix="linn-train-cost-"))
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for arm in args.arms:
        for method in args.methods:
            row = measure(arm, method, args.seed, _overrides(args.set), results_dir, args.metrics)
            rows.append(row)
            print(json.dumps({k: (np.round(v, 6).tolist() if isinstance(v, list) else v) for k, v in row.items()}),
                  flush=True)
    (out / "training.json").write_text(json.dumps(rows, indent=1))
    (out / "training.md").write_text(table(rows) + "\n")
    print(table(rows))
    print(f"written: {out / 'training.md'}, {out / 'training.json'}")


if __name__ == "__main__":
    main()
