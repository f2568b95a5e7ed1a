#!/usr/bin/env bash
# The default benchmark is a sweep now: every method on both arms, seeds 0-2, then the leaderboard.
# Usage: bash scripts/benchmark.sh [--workers N] [--executor ray [--address ADDR]] [--results-dir DIR]
# (the same as `linn-bench sweep benchmark ...`; resumes where an earlier run stopped).
set -euo pipefail
cd "$(dirname "$0")/.."
exec .venv/bin/linn-bench sweep benchmark "$@"
