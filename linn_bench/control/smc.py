"""The sliding-mode controller of eq. (15) with the online update laws (18) and (19).

With ``e = q_d − q``, ``s = ė + Λ e``, ``ς1 = q̈_d + Λ ė`` and ``ς2 = q̇_d + Λ e``:
``p̂ = Ĥ ς1 + Ĉ ς2 + Ĝ + F̂`` (eq. (17)) and ``τ = p̂ + K_v s − v`` with ``v = −ε_N sat(s)`` or 0.
The update laws act on the last-layer weights in the index form of
:class:`~linn_bench.models.base.AdaptiveControlModel`, integrated by explicit Euler at the control
period:
``Ẇ_H[a,k,b] = f φ_H,k ς1_b s_a − κ f ‖s‖ (W_H − W⁰_H)[a,k,b]`` (C likewise with ς2),
``Ẇ_G[a,k] = f φ_G,k s_a − κ f ‖s‖ (W_G − W⁰_G)[a,k]`` (F likewise), and for a convex model (19)
``ẇ_v = f ς1ᵀ H_v s − κ f ‖s‖ (w_v − w⁰_v)``; ``W⁰ = 0`` is the paper's e-modification
(``leak = "zero"``), ``W⁰`` = the offline weights is the ``"offline"`` option.

Explicit Euler at the 10 ms control period turns the update laws into an integral action of gain
about ``f ‖Φ‖²``; with a wide basis (the 64 tanh units of E2) and the paper's ``f`` that discrete loop
is unstable, although the continuous-time law is not. ``normalize_mu > 0`` divides ``f`` by
``1 + μ ‖Φ‖²`` (the normalised-gradient law of discrete-time adaptive control); it is off by default.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from linn_bench.models.base import AdaptiveControlModel, ControlModel, softmax


def sat(s: np.ndarray, gamma: float) -> np.ndarray:
    """The paper's continuous switching function: ``1 − exp(−s/γ)`` for s ≥ 0, odd in s."""
    return np.sign(s) * (1.0 - np.exp(-np.abs(s) / gamma))


@dataclasses.dataclass
class StepInfo:
    """What one control step computed, for recording and metrics."""

    e: np.ndarray
    de: np.ndarray
    s: np.ndarray
    s1: np.ndarray
    s2: np.ndarray
    p_hat: np.ndarray
    tau: np.ndarray
    H_hat: np.ndarray | None


class SlidingModeController:
    """Eq. (15) around a control model (learned, the true plant's, or none for PD).

    Args:
        control: the resolved ``control`` section (Lambda, Kv, robust, eps_N, gamma, f, kappa, leak,
            adapt).
        model: the model giving ``p̂``; None means ``p̂ = 0`` (the PD lower bound).
        dt: control period (s), the step of the update-law integration.
    """

    def __init__(self, control: dict, model: ControlModel | None, dt: float):
        self.model = model
        self.dt = float(dt)
        self.Lambda = np.asarray(control["Lambda"], dtype=float)
        self.Kv = np.asarray(control["Kv"], dtype=float)
        self.eps_N = np.asarray(control["eps_N"], dtype=float) if control["robust"] else None
        self.gamma = float(control["gamma"])
        self.f = float(control["f"])
        self.kappa = float(control["kappa"])
        self.adaptive = bool(control["adapt"]) and isinstance(model, AdaptiveControlModel)
        self.normalize_mu = float(control.get("normalize_mu", 0.0))
        self._anchor = None
        if self.adaptive and control["leak"] == "offline":
            self._anchor = model.offline_weights()
        self._basis: dict[str, np.ndarray] | None = None
        self._info: StepInfo | None = None

    def compute(self, q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray,
                qdd_ref: np.ndarray) -> StepInfo:
        """The torque for the measured state and the reference at this instant."""
        e = q_ref - q
        de = qd_ref - qd
        s = de + self.Lambda * e
        s1 = qdd_ref + self.Lambda * de
        s2 = qd_ref + self.Lambda * e
        H = None
        model = self.model
        if model is None:
            p_hat = np.zeros_like(q)
        elif isinstance(model, AdaptiveControlModel):
            self._basis = model.basis(q, qd)
            H, C, G, F = model.matrices(self._basis)
            p_hat = H @ s1 + C @ s2 + G + F
        else:
            p_hat = model.torque(q, qd, s1, s2)
        tau = p_hat + self.Kv * s
        if self.eps_N is not None:
            tau = tau + self.eps_N * sat(s, self.gamma)  # − v with v = −ε_N sat(s)
        self._info = StepInfo(e, de, s, s1, s2, p_hat, tau, H)
        return self._info

    def adapt(self) -> None:
        """Advance the last-layer weights by one control period with the update laws."""
        if not self.adaptive or self._info is None:
            return
        info, phi, weights = self._info, self._basis, self.model.weights
        s, f, dt = info.s, self.f, self.dt
        if self.normalize_mu > 0:
            f = f / (1.0 + self.normalize_mu * self._regressor_sq_norm(info, phi))
        leak = dt * self.kappa * f * math.sqrt(float(s @ s))
        gain = dt * f
        if self.model.convex:
            drives = {"w_H": np.einsum("a,vab,b->v", info.s1, phi["H_v"], s)}
        else:
            drives = {"H": np.multiply.outer(np.outer(s, phi["H"]), info.s1)}
        drives["C"] = np.multiply.outer(np.outer(s, phi["C"]), info.s2)
        drives["G"] = np.outer(s, phi["G"])
        drives["F"] = np.outer(s, phi["F"])
        anchor = self._anchor
        for part, drive in drives.items():
            W = weights[part]
            if anchor is None:
                W *= 1.0 - leak
            else:
                W -= leak * (W - anchor[part])
            drive *= gain
            W += drive

    def _regressor_sq_norm(self, info: StepInfo, phi: dict[str, np.ndarray]) -> float:
        """``‖Φ‖²`` of eq. (17): the squared norm of the regressor the update laws drive."""
        if self.model.convex:
            h = float(np.sum(np.einsum("vab,b->va", phi["H_v"], info.s1) ** 2))
        else:
            h = float(phi["H"] @ phi["H"]) * float(info.s1 @ info.s1)
        c = float(phi["C"] @ phi["C"]) * float(info.s2 @ info.s2)
        return h + c + float(phi["G"] @ phi["G"]) + float(phi["F"] @ phi["F"])

    def weight_norms(self) -> dict[str, float]:
        """Frobenius norms of the adapted weights by part (and α for a convex model)."""
        if not isinstance(self.model, AdaptiveControlModel):
            return {}
        out = {f"norm_{k}": float(np.linalg.norm(v)) for k, v in self.model.weights.items()}
        if self.model.convex:
            out["alpha"] = softmax(self.model.weights["w_H"]).tolist()
        return out
