"""Measure the largest joint torques an arm's data presets and tracking runs command.

The torque limits of ``assets/mjcf/two_joint.xml`` and ``three_joint.xml`` are set from this
envelope with a margin (``assets/mjcf/README.md``). Run it on motors without limits to see what the
methods ask for::

    python scripts/torque_envelope.py --task two_joint --seeds 0 1 2 --methods oracle pd linn

Prints one JSON line per source (preset or method) with the per-joint max |tau| (N m). Everything is
written to a temporary results directory, never to the repository's ``results/``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--methods", nargs="*", default=[])
    parser.add_argument("--presets", nargs="*", default=None)
    args = parser.parse_args()

    from linn_bench.data import presets as presets_mod
    from linn_bench.data.collect import collect
    from linn_bench.experiment import config as config_mod
    from linn_bench.experiment.run import build_controller
    from linn_bench.experiment.spec import RunSpec
    from linn_bench.sim.runner import run_tracking

    results_dir = Path(tempfile.mkdtemp(prefix="torque_envelope_"))
    names = args.presets if args.presets is not None else list(presets_mod.preset_names(args.task))
    for preset in names:
        cfg = presets_mod.default_data_config(args.task, preset)
        peak = np.max([np.max(np.abs(collect(args.task, cfg, seed).tau), axis=0) for seed in args.seeds], axis=0)
        print(json.dumps({"task": args.task, "source": f"data:{preset}", "seeds": args.seeds,
                          "max_abs_tau": np.round(peak, 3).tolist()}), flush=True)
    for method in args.methods:
        peaks, status = [], []
        for seed in args.seeds:
            cfg = config_mod.resolve(args.task, method, {"episode.record": False})
            controller, _, _ = build_controller(RunSpec.from_config(args.task, method, seed, cfg), cfg, results_dir, progress=False)
            log = run_tracking(args.task, cfg, controller, seed)
            peaks.append(np.nanmax(np.abs(log.tau), axis=0))
            status.append(log.status)
        print(json.dumps({"task": args.task, "source": f"track:{method}", "seeds": args.seeds, "status": status,
                          "max_abs_tau": np.round(np.max(peaks, axis=0), 3).tolist()}), flush=True)


if __name__ == "__main__":
    main()
