"""Baseline dynamics models compared with LINN, in the same interface and harness.

* :mod:`baselines.lnn` — Lagrangian Neural Networks (Cranmer et al. 2020): its configurations and
  ``build``; the model in :mod:`baselines.lnn_model`, its control model in :mod:`baselines.lnn_control`,
  the Euler–Lagrange machinery of any Lagrangian in :mod:`baselines.euler_lagrange`.
* :mod:`baselines.delan` — Deep Lagrangian Networks (Lutter et al. 2019).

Both are registered as methods (``lnn``, ``delan``) in :mod:`linn_bench.methods.registry`.
"""
