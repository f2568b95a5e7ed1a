"""Baseline dynamics models compared with LINN, in the same interface and harness.

* :mod:`baselines.lnn` — Lagrangian Neural Networks (Cranmer et al. 2020).
* :mod:`baselines.delan` — Deep Lagrangian Networks (Lutter et al. 2019).

Both are registered as methods (``lnn``, ``delan``) in :mod:`linn_bench.methods.registry`.
"""
