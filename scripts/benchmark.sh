#!/usr/bin/env bash
# The default benchmark: every method on the given tasks (default: both), seeds 0 1 2, then the
# leaderboard. Usage: bash scripts/benchmark.sh [TASK ...]   (RESULTS_DIR, SEEDS override defaults)
set -uo pipefail
cd "$(dirname "$0")/.."
results=${RESULTS_DIR:-results}
seeds=${SEEDS:-"0 1 2"}
methods="linn linn-offline linn-mlp linn-aug linn-convex lnn delan oracle pd"
tasks_=${*:-"two_joint three_joint"}
export OMP_NUM_THREADS=1
for task in $tasks_; do
  for seed in $seeds; do
    for method in $methods; do
      start=$(date +%s)
      .venv/bin/linn-bench run "$task" --method "$method" --seed "$seed" --results-dir "$results" --quiet \
        > /dev/null 2> >(grep -v -E 'it/s|s/it' >&2) || echo "FAILED: $task $method seed $seed" >&2
      echo "$task $method seed$seed $(( $(date +%s) - start )) s"
    done
  done
done
.venv/bin/linn-bench leaderboard --results-dir "$results"
