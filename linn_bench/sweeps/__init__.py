"""Sweeps over arms, methods, seeds and overrides, on a process pool or Ray."""
