"""The two scores of a prediction against the truth: the best fit ratio and the normalised MSE.

BFR, paper 3.1: ``100 % · max(1 − ||x − x̂|| / ||x − mean(x)||, 0)`` per column. nMSE: a per-joint MSE
over the truth's variance (1 for the constant predictor ``mean(x)``, 0 for the exact model).
"""

from __future__ import annotations

import numpy as np


def bfr(x: np.ndarray, x_hat: np.ndarray) -> np.ndarray:
    """Best fit ratio (%) per column of ``x`` (T, n) against ``x_hat`` (T, n); 1-D input gives a scalar."""
    x, x_hat = np.asarray(x, dtype=float), np.asarray(x_hat, dtype=float)
    num = np.linalg.norm(x - x_hat, axis=0)
    den = np.linalg.norm(x - x.mean(axis=0), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(den > 0, 1.0 - num / den, np.where(num == 0, 1.0, 0.0))
    ratio = np.where(np.isfinite(ratio), ratio, 0.0)
    return 100.0 * np.maximum(ratio, 0.0)


def nmse(mse: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``mse / Var(tau)`` per joint (``np.var`` over samples, ddof 0); NaN where a joint's torque is constant."""
    var = np.var(np.asarray(tau, dtype=float), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(var > 0, np.asarray(mse, dtype=float) / var, np.nan)

