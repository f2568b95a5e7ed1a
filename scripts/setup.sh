#!/usr/bin/env bash
# Set up linn-bench on a fresh machine: a virtual environment in .venv with the tested stack.
# Idempotent and quick when nothing changed (a stamp records what was installed).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
stamp=.venv/.linn-bench-installed
want=$(sha256sum pyproject.toml scripts/setup.sh plugins/linn-bench-ffnn/pyproject.toml | sha256sum | cut -c1-16)
if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && .venv/bin/python -c "import linn_bench, tasks, baselines, linn_bench_ffnn" 2>/dev/null; then
  exit 0
fi
.venv/bin/python -m pip install --quiet --upgrade pip
# torch first and pinned: the CPU build; a looser request pulls a multi-GB CUDA build.
.venv/bin/python -m pip install --quiet "torch==2.13.0"
.venv/bin/python -m pip install --quiet -e ".[dev,ray]"
# The example method plugin (plugins/linn-bench-ffnn): installed like a researcher's own package.
.venv/bin/python -m pip install --quiet -e plugins/linn-bench-ffnn
echo "$want" > "$stamp"
