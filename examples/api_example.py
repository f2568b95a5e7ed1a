"""linn-bench from Python: build run specifications, run them, read the results back, compare.

    .venv/bin/python examples/api_example.py [RESULTS_DIR]

Runs short (3 s) two_joint episodes of pd, the oracle and the adaptive LINN into RESULTS_DIR
(default: a fresh temporary folder, so the committed results are never touched), then prints each
run's final tracking RMSE, the leaderboard as a DataFrame, and what the recorded episode holds.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

from linn_bench import api


def main(results_dir: Path) -> None:
    arm = api.arm("two_joint")
    print(f"{arm.name}: {arm.n_joints} joints; methods: {', '.join(api.methods())}")
    results = {}
    for name in ("pd", "oracle", "linn"):
        spec = api.spec(arm, name, seed=0, duration=3.0)
        results[name] = api.run(spec, results_dir)
        rmse = np.asarray(results[name].metrics["tracking_rmse_final"])
        print(f"{name:>8}: {results[name].status}, final RMSE {np.array2string(rmse, precision=4)} rad, "
              f"folder {results[name].run_dir.relative_to(results_dir)}")

    again = api.load_run(results["linn"].run_dir)
    assert again.metrics == results["linn"].metrics and again.config_hash == results["linn"].config_hash

    board = api.leaderboard(results_dir, every=True)  # every configuration: these 3 s runs are not the defaults
    print(board[["task", "method", "n_seeds", "tracking_rmse_final_j1_mean", "tracking_rmse_final_j2_mean"]]
          .to_string(index=False))

    episode = results["linn"].episode()
    q = episode.channels["/joint_state"]["q"]
    print(f"linn episode: {len(q)} samples of q, topics {', '.join(sorted(episode.channels))}")

    env = api.environment(arm, seed=0)
    step = env.reset()
    print(f"dm-control environment: observation {', '.join(step.observation)}, action {env.action_spec().shape}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="linn-bench-api-")))
