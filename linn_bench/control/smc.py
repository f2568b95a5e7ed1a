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
``deadzone > 0`` (``control.deadzone``) is the textbook dead-zone on s: no update while ``‖s‖ ≤
deadzone``, so that measurement noise alone does not drive the weights; off by default.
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
        fused: use the fused path for a model that offers it (LINN): the regressor
            ``r = [φ_H ⊗ ς1, φ_C ⊗ ς2, φ_G, φ_F]`` in one preallocated buffer, ``p̂ = Θ r`` in one
            product and the update ``Θ ← (1 − leak) Θ + dt f s rᵀ`` in one outer product; the same
            laws as the general path (equal to round-off). The returned :class:`StepInfo` then
            holds buffers that the next step overwrites.
    """

    def __init__(self, control: dict, model: ControlModel | None, dt: float, fused: bool = True):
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
        self.deadzone = float(control.get("deadzone", 0.0))  # issue 24: no update while ‖s‖ <= deadzone
        self._anchor = None
        if self.adaptive and control["leak"] == "offline":
            self._anchor = model.offline_weights()
        self._basis: dict[str, np.ndarray] | None = None
        self._info: StepInfo | None = None
        self._fused = None
        if fused and isinstance(model, AdaptiveControlModel) and hasattr(model, "basis_kernel"):
            self._fused = _FusedStep(self, model)

    @property
    def fused(self) -> bool:
        """True when the control law and the update law run on the fused, preallocated path."""
        return self._fused is not None

    def compute(self, q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray,
                qdd_ref: np.ndarray) -> StepInfo:
        """The torque for the measured state and the reference at this instant."""
        if self._fused is not None:
            return self._fused.compute(q, qd, q_ref, qd_ref, qdd_ref)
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
        if self.deadzone > 0.0 and math.sqrt(float(self._info.s @ self._info.s)) <= self.deadzone:
            return  # the dead-zone on s (issue 24): both paths below skip the step
        if self._fused is not None:
            self._fused.adapt()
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


class _FusedStep:
    """The control law (15) and update laws (18)–(19) of one controller on preallocated buffers.

    With ``Θ`` (n, P) the model's row-major weights (``Θ[a] = [W_H[a].ravel(), W_C[a].ravel(), W_G[a],
    W_F[a]]``) and the regressor ``r = [φ_H ⊗ ς1, φ_C ⊗ ς2, φ_G, φ_F]``: ``p̂ = Θ r`` and
    ``Θ̇ = f s rᵀ − κ f ‖s‖ (Θ − Θ⁰)``. A convex model keeps ``Ĥ = Σ softmax(w)_v H_v`` out of ``Θ``.
    """

    def __init__(self, ctrl: SlidingModeController, model: AdaptiveControlModel):
        self.ctrl, self.model = ctrl, model
        n = model.n_joints
        self.Theta = model.Theta
        P = self.Theta.shape[1]
        cols = model.columns
        self.r = np.zeros(P)
        self.tmp = np.empty((n, P))
        self.vec = {k: np.empty(n) for k in ("e", "de", "s", "s1", "s2", "p_hat", "tau", "sat", "sign")}
        self.H = np.empty((n, n))
        basis = {"G": self.r[cols["G"]], "F": self.r[cols["F"]]}
        self.dims = {k: (cols[k].stop - cols[k].start) // (n if k in ("H", "C") else 1) for k in cols}
        self.phi_C = basis["C"] = np.empty(self.dims["C"])
        self.r_C = self.r[cols["C"]].reshape(self.dims["C"], n)
        if model.convex:
            V = model.weights["w_H"].size
            self.H_v = basis["H_v"] = np.empty((V, n, n))
            self.w_H = model.weights["w_H"]
            self.alpha, self.Hv_s, self.drive_v = np.empty(V), np.empty((V, n)), np.empty(V)
        else:
            self.phi_H = basis["H"] = np.empty(self.dims["H"])
            self.r_H = self.r[cols["H"]].reshape(self.dims["H"], n)
            self.W_H = model.weights["H"]
        self.basis = basis
        self.kernel = model.basis_kernel(basis)
        self.anchor = None
        if ctrl._anchor is not None:
            saved = model.theta.copy()
            for part, value in ctrl._anchor.items():
                model.weights[part][...] = value
            self.anchor = model.theta.copy()
            model.theta[...] = saved
            self.tmp_flat = np.empty_like(model.theta)
        self.info = StepInfo(*(self.vec[k] for k in ("e", "de", "s", "s1", "s2", "p_hat", "tau")), self.H)
        # Bound once: the arrays and views every step uses.
        self._step_args = (*(self.vec[k] for k in ("e", "de", "s", "s1", "s2", "p_hat", "tau")), ctrl.Lambda)
        self.Kv, self.eps_N, self.gamma, self.minus_gamma = ctrl.Kv, ctrl.eps_N, ctrl.gamma, -ctrl.gamma
        self.s_col = self.vec["s"][:, None]
        self.phi_C_col = self.phi_C[:, None]
        self.H_flat = self.H.reshape(-1)
        if model.convex:
            self.H_v_flat = self.H_v.reshape(len(self.w_H), -1)
        else:
            self.phi_H_col = self.phi_H[:, None]

    def compute(self, q, qd, q_ref, qd_ref, qdd_ref) -> StepInfo:
        e, de, s, s1, s2, p_hat, tau, Lambda = self._step_args
        np.subtract(q_ref, q, out=e)
        np.subtract(qd_ref, qd, out=de)
        np.multiply(Lambda, e, out=s2)  # Λ e, shared by s and ς2
        np.add(s2, de, out=s)
        s2 += qd_ref
        np.multiply(Lambda, de, out=s1)
        s1 += qdd_ref
        self.kernel(q, qd)
        np.multiply(self.phi_C_col, s2, out=self.r_C)
        H = self.H
        if self.model.convex:
            w, alpha = self.w_H, self.alpha
            np.subtract(w, w.max(), out=alpha)
            np.exp(alpha, out=alpha)
            alpha /= alpha.sum()
            np.dot(alpha, self.H_v_flat, out=self.H_flat)
            np.dot(self.Theta, self.r, out=p_hat)
            p_hat += H @ s1
        else:
            np.multiply(self.phi_H_col, s1, out=self.r_H)
            np.dot(self.Theta, self.r, out=p_hat)
            np.matmul(self.phi_H, self.W_H, out=H)
        np.multiply(self.Kv, s, out=tau)
        tau += p_hat
        if self.eps_N is not None:
            sat_, sign = self.vec["sat"], self.vec["sign"]  # ε_N sgn(s) (1 − exp(−|s|/γ)), same rounding
            np.abs(s, out=sat_)
            np.divide(sat_, self.minus_gamma, out=sat_)
            np.exp(sat_, out=sat_)
            np.subtract(1.0, sat_, out=sat_)
            np.copysign(self.eps_N, s, out=sign)
            sat_ *= sign
            tau += sat_
        self.ctrl._info = self.info
        return self.info

    def adapt(self) -> None:
        c, v, model = self.ctrl, self.vec, self.model
        s = v["s"]
        f = c.f
        if c.normalize_mu > 0:
            f = f / (1.0 + c.normalize_mu * self._regressor_sq_norm())
        leak = c.dt * c.kappa * f * math.sqrt(float(s @ s))
        gain = c.dt * f
        if model.convex:  # drive of (19): ς1ᵀ H_v s, before the weights move
            np.dot(self.H_v, s, out=self.Hv_s)
            np.dot(self.Hv_s, v["s1"], out=self.drive_v)
        theta = model.theta
        if self.anchor is None:
            theta *= 1.0 - leak
        else:
            np.subtract(theta, self.anchor, out=self.tmp_flat)
            self.tmp_flat *= leak
            theta -= self.tmp_flat
        np.multiply(self.s_col, self.r, out=self.tmp)
        self.tmp *= gain
        self.Theta += self.tmp
        if model.convex:
            self.drive_v *= gain
            self.w_H += self.drive_v

    def _regressor_sq_norm(self) -> float:
        v, b = self.vec, self.basis
        if self.model.convex:
            h = float(np.sum(np.einsum("vab,b->va", self.H_v, v["s1"]) ** 2))
        else:
            h = float(b["H"] @ b["H"]) * float(v["s1"] @ v["s1"])
        c = float(b["C"] @ b["C"]) * float(v["s2"] @ v["s2"])
        return h + c + float(b["G"] @ b["G"]) + float(b["F"] @ b["F"])
