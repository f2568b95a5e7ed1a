"""linn-bench-ffnn: a black-box feed-forward network on the inverse dynamics, as a linn-bench method plugin."""

from __future__ import annotations

from pathlib import Path

from linn_bench.methods import Method
from linn_bench_ffnn.model import FFNN, build

__all__ = ["FFNN", "METHOD", "build"]

#: The method linn-bench finds through the entry point ``ffnn`` of the group ``linn_bench.methods``.
METHOD = Method(
    name="ffnn",
    description="black-box feed-forward network on the inverse dynamics (DeLaN paper's FF-NN), offline, in the same SMC",
    build_model=build,
    hyperparams=Path(__file__).with_name("ffnn.toml"),
)
