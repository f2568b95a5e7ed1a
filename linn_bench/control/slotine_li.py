"""Slotine and Li's (1987) adaptive controller with the arm's exact regressor.

With ``e = q_d − q``, ``s = ė + Λ e``, ``q̇_r = q̇_d + Λ e`` (the SMC's ``ς2``) and ``q̈_r = q̈_d + Λ ė``
(``ς1``), and the regressor ``Y = Y(q, q̇, q̇_r, q̈_r)`` of :mod:`linn_bench.control.regressor`:

``τ = Y π̂ + K_v s (+ ε_N sat(s))``  and  ``π̂̇ = Γ Yᵀ s − κ Γ ‖s‖ (π̂ − π⁰)``,

integrated by explicit Euler at the control period. ``κ = 0`` is the classical law; ``κ > 0`` is the
same e-modification as the LINN update laws, toward ``π⁰ = 0`` (``leak = "zero"``) or toward the
initial guess (``leak = "offline"``). With ``π̂ = π`` the controller is the oracle's sliding-mode
controller exactly (``p̂ = H ς1 + C ς2 + G + F``).

The initial guess of :func:`build` is the arm with every link's mass and rotational inertia × 0.8
(``PlantPerturbation(mass_scale=0.8)``: same centres of mass, same armature and friction).
"""

from __future__ import annotations

import math

import numpy as np

import tasks
from linn_bench.control.regressor import ArmRegressor, true_parameters
from linn_bench.control.smc import StepInfo, sat
from linn_bench.core.fileio import atomic_write
from linn_bench.models.base import ControlModel, batch_solve, solve_forward

#: The stated wrong initial guess: every link's mass (and inertia) times this factor.
GUESS_MASS_SCALE = 0.8


class SlotineLiModel(ControlModel):
    """``p̂ = Y(q, q̇, v, a) π̂`` for the current estimate (a live view of the controller's ``theta``).

    ``torque`` (the controller's path) goes through the regressor. The forward dynamics and ``H`` of the
    post-episode metrics use pinocchio's CRBA and RNEA on a copy of the arm whose link inertias are
    ``π̂``'s (rebuilt when ``π̂`` changes): ``Y π̂`` is linear in ``π̂``, so this is the same function
    (round-off), in 2 calls instead of ``n + 4`` regressor evaluations. A link whose estimated mass is
    not positive has no pinocchio inertia; then the regressor path is used.
    """

    def __init__(self, regressor: ArmRegressor, theta: np.ndarray):
        self.regressor = regressor
        self.theta = theta
        self.n_joints = regressor.n_joints
        self._built_for: np.ndarray | None = None
        self._pin: tuple | None = None

    def torque(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray, v: np.ndarray) -> np.ndarray:
        return self.regressor(q, qd, v, a) @ self.theta

    def _estimated_arm(self) -> tuple | None:
        """``(model, data)`` of pinocchio with ``π̂``'s inertias, or None when a mass is not positive."""
        if self._built_for is None or not np.array_equal(self._built_for, self.theta):
            self._built_for = self.theta.copy()
            self._pin = self.regressor.estimated_arm(self._built_for)
        return self._pin

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        arm = self._estimated_arm()
        if arm is None:
            return self.regressor.mass_matrix(q, self.theta)
        return self.regressor.arm_mass_matrix(arm, q, self._built_for)

    def _mass_and_rest(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``H(q)`` and ``C(q, q̇) q̇ + G(q) + F(q̇)`` of the estimate."""
        arm = self._estimated_arm()
        if arm is None:
            zero = np.zeros(self.n_joints)
            return self.regressor.mass_matrix(q, self.theta), self.torque(q, qd, zero, qd)
        return self.regressor.arm_mass_matrix(arm, q, self._built_for), self.regressor.arm_bias(arm, q, qd, self._built_for)

    def forward(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        H, rest = self._mass_and_rest(q, qd)
        return solve_forward(H, tau - rest, q)

    def forward_unchecked(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        H, rest = self._mass_and_rest(q, qd)
        return batch_solve(H[None], (tau - rest)[None])[0], H

    def forward_batch(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
                      theta: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`forward` at a batch of states, with the H's for the caller's batched singularity test."""
        if theta is not None:
            raise TypeError("SlotineLiModel has no per-row weights")
        B, n = np.shape(q)
        H, rhs = np.empty((B, n, n)), np.empty((B, n))
        for i in range(B):
            H[i], rest = self._mass_and_rest(q[i], qd[i])
            rhs[i] = tau[i] - rest
        return batch_solve(H, rhs), H


class SlotineLiController:
    """The adaptive controller, with the runner's controller interface (``compute``, ``adapt``).

    Args:
        control: a resolved ``control`` section: ``Lambda``, ``Kv``, ``robust``, ``eps_N``, ``gamma``,
            ``kappa``, ``leak``, ``adapt``, and the adaptation gain ``f`` (``Γ = f I``) or a per-parameter
            ``Gamma`` (13 n numbers), which wins when present.
        regressor: the arm's :class:`ArmRegressor`.
        theta0: the initial parameter estimate (13 n).
        dt: control period (s).
    """

    def __init__(self, control: dict, regressor: ArmRegressor, theta0: np.ndarray, dt: float):
        self.regressor = regressor
        self.dt = float(dt)
        self.Lambda = np.asarray(control["Lambda"], dtype=float)
        self.Kv = np.asarray(control["Kv"], dtype=float)
        self.eps_N = np.asarray(control["eps_N"], dtype=float) if control["robust"] else None
        self.gamma = float(control["gamma"])
        gain = control.get("Gamma", control["f"])
        self.Gamma = np.broadcast_to(np.asarray(gain, dtype=float), (regressor.n_params,)).copy()
        self.kappa = float(control["kappa"])
        self.adaptive = bool(control["adapt"])
        self.deadzone = float(control.get("deadzone", 0.0))  # issue 24: no update while ‖s‖ <= deadzone
        self.theta = np.array(theta0, dtype=float)
        if self.theta.shape != (regressor.n_params,):
            raise ValueError(f"theta0 must have {regressor.n_params} entries, got {self.theta.shape}")
        self.theta0 = self.theta.copy()
        self._anchor = self.theta0 if control.get("leak", "zero") == "offline" else np.zeros_like(self.theta)
        self.model = SlotineLiModel(regressor, self.theta)
        self._Y: np.ndarray | None = None
        self._info: StepInfo | None = None

    def compute(self, q: np.ndarray, qd: np.ndarray, q_ref: np.ndarray, qd_ref: np.ndarray,
                qdd_ref: np.ndarray) -> StepInfo:
        """The torque for the measured state and the reference at this instant."""
        e = q_ref - q
        de = qd_ref - qd
        s = de + self.Lambda * e
        s1 = qdd_ref + self.Lambda * de
        s2 = qd_ref + self.Lambda * e
        self._Y = self.regressor(q, qd, s2, s1)
        p_hat = self._Y @ self.theta
        tau = p_hat + self.Kv * s
        if self.eps_N is not None:
            tau = tau + self.eps_N * sat(s, self.gamma)
        self._info = StepInfo(e, de, s, s1, s2, p_hat, tau, None)
        return self._info

    def adapt(self) -> None:
        """Advance ``π̂`` by one control period with ``π̂̇ = Γ Yᵀ s − κ Γ ‖s‖ (π̂ − π⁰)``."""
        if not self.adaptive or self._info is None:
            return
        s = self._info.s
        if self.deadzone > 0.0 and math.sqrt(float(s @ s)) <= self.deadzone:
            return  # the dead-zone on s (issue 24)
        step = self._Y.T @ s
        if self.kappa > 0:
            step -= self.kappa * math.sqrt(float(s @ s)) * (self.theta - self._anchor)
        self.theta += self.dt * self.Gamma * step  # in place: the model's view follows

    def save_parameters(self, folder, extra: dict | None = None):
        """Write ``parameters.json`` (the initial and the current ``π̂``, with their layout) into
        ``folder``, atomically; returns its path."""
        import json
        from pathlib import Path

        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        n = self.regressor.n_joints
        doc = {**(extra or {}), "n_joints": n, "n_params": int(self.regressor.n_params),
               "layout": "per body [m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz] (n bodies), "
                         "then armature (n), viscous damping (n), Coulomb friction (n)",
               "theta0": self.theta0.tolist(), "theta": self.theta.tolist()}
        path = folder / "parameters.json"
        atomic_write(path, lambda fh: fh.write(json.dumps(doc, indent=1).encode()))
        return path

    def weight_norms(self) -> dict[str, float]:
        """Norm of the estimate and of its change since the start, and the estimated total mass."""
        n = self.regressor.n_joints
        return {"norm_theta": float(np.linalg.norm(self.theta)),
                "norm_dtheta": float(np.linalg.norm(self.theta - self.theta0)),
                "mass_hat": float(np.sum(self.theta[: 10 * n: 10]))}


def guess_parameters(mj_model, mass_scale: float = GUESS_MASS_SCALE) -> np.ndarray:
    """The initial estimate: the true parameters with every link's mass and inertia × ``mass_scale``."""
    theta = true_parameters(mj_model)
    n = int(mj_model.nv)
    theta[: 10 * n] *= mass_scale
    return theta


def build(domain: str, control: dict, dt: float, mass_scale: float = GUESS_MASS_SCALE,
          theta0: np.ndarray | None = None) -> SlotineLiController:
    """The controller for an arm of ``tasks.ARMS``.

    The guess is taken from the nominal MJCF (a perturbation of the plant, such as a payload, is
    unknown to the controller): ``theta0`` when given, else :func:`guess_parameters` of it.
    """
    path = tasks.get_arm(domain).xml_path()
    regressor = ArmRegressor(path)
    if theta0 is None:
        import mujoco

        theta0 = guess_parameters(mujoco.MjModel.from_xml_path(str(path)), mass_scale)
    return SlotineLiController(control, regressor, theta0, dt)
