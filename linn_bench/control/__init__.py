"""Sliding-mode controllers of section 3.2: adaptive (LINN), offline-model, oracle and PD."""

from linn_bench.control.smc import SlidingModeController  # noqa: F401
