"""Lagrangian Neural Networks (Cranmer et al. 2020), as a linn-bench dynamics model.

An MLP represents a black-box Lagrangian ``L(q, qd)``. The Euler–Lagrange equations with
generalized forces tau give

    ``H(q, qd) qdd + A(q, qd) qd − ∇_q L = tau``,  ``H = ∇²_qd L``,  ``A = ∇_q ∇_qd L``
    (``A[i, j] = ∂²L / ∂qd_i ∂q_j``),

so the inverse model is ``tau = H qdd + A qd − ∇_q L`` and the forward model
``qdd = H⁺ (tau + ∇_q L − A qd)`` (:mod:`baselines.euler_lagrange`). Nothing of DeLaN's structure is
used: no factorised mass matrix, no separate potential; L is one MLP of the whole state. Like the
reference, the model has no friction term.

Two named configurations (``config``; the hyperparameter TOML holds both, ``--set model.config=...``
switches model *and* train tables, see ``lnn.toml``):

* ``"reference"`` — Cranmer's code (``lnn.py``, ``experiment_dblpend/train.py``) as written: softplus
  2 × 128 on ``[q mod 2π, qd]`` (``input = "wrap"``, no scaling), ``H⁺`` (``solver = "pinv"``), the
  forward loss (``loss = "acceleration"``, plain MSE on qdd), its layer-wise init; Adam lr 1e-3 → 1e-4
  → 1e-5 at a third and two thirds, batch 100.
* ``"fair"`` (the default) — what the literature does to make the same model class train:

  - ``input = "cos_sin"``: the MLP sees ``[cos q, sin q, qd / s_qd]``, continuous in q and 2π-periodic;
  - ``scale_inputs``: ``s_qd`` is the per-joint standard deviation of the training velocities, and L
    is the MLP's output times ``s_L``, the mean per-joint standard deviation of the training torques
    (both buffers, set by :meth:`LNN.prepare`), so the network works on O(1) numbers;
  - ``loss = "torque"``: the inverse-dynamics loss ``mean_b Σ_j (tau_hat − tau)² / var_j`` (var: the
    training torques' per-joint variance), as the DeLaN authors train their black-box Lagrangian;
    ``"acceleration"`` (normalised by the qdd variance when ``normalise_loss``) and ``"both"`` remain;
  - ``hessian_reg``: a penalty ``hessian_reg · mean_b Σ_i (relu(h_floor − λ_i(H)) / h_unit)²`` on the
    eigenvalues of the kinetic Hessian below ``h_floor`` (kg m²; ``h_unit = s_L / mean(s_qd²)``, the
    scaled model's unit of H), which keeps ``∇²_qd L`` positive definite on the data (a mechanical
    kinetic energy) without constraining L's form;
  - ``solver = "damped"``: Tikhonov ``(HᵀH + λ I)⁻¹ Hᵀ`` with ``λ = damping · ‖H‖²_F / n``, which is
    ``H⁻¹`` to within ``damping`` where H is well conditioned and bounded where it is not;
  - float64 (the Hessians of an MLP lose digits fast in float32);
  - init: the model's default is the reference's layer-wise init (``init = "lnn"``); ``lnn.toml``
    uses ``"default"`` (1/fan_in, the DeLaN authors'), which measured 6.4e-5 against 2.9e-4 on
    delan_character (400 epochs, seed 0).

Measured (README, "Baselines"; seed 0 unless said): delan_character ``tau_sq_err_mean`` 6.40e-5,
6.37e-5, 7.66e-5 (seeds 0–2) against 6.8–19.9 for the reference configuration; two_joint test nMSE
[0.0056, 0.0089] (DeLaN [0.022, 0.097]); three_joint (500 epochs) [2.8e-4, 9.7e-6, 5.5e-6] (DeLaN
[3.5e-3, 2.0e-4, 1.2e-4]).

The training loop skips a step whose loss or gradient is not finite (:mod:`linn_bench.training.train`).

Why the reference configuration fails on our data (measurements in ``lnn.toml`` and the README):

1. *Acceleration loss.* ``qdd = H⁺ (…)`` is invariant to scaling L, and any L whose Euler–Lagrange
   map has the right ``H⁻¹ (…)`` fits qdd while its torques ``H qdd + …`` can be off by a factor: on
   delan_character the forward loss falls while the torque error rises with training (6.8 → 19.9
   from 100 to 500 epochs); the fair configuration with the acceleration loss scores 5.8 where the
   torque loss gives 6.2e-4 (100 epochs).
2. *The mod-2π wrap* is a jump of L where q crosses 0 (q₁ does on delan_character) and a kink in
   every derivative there: the fair configuration with the wrap instead of cos/sin scores 1.7e-2.
3. *pinv of a near-singular H*: early in training ``∇²_qd L`` has near-zero singular values, ``H⁺``
   amplifies the residual by their inverse, and the forward losses reach 1e5–1e8 on our arms (the
   plateau at 1e6 on two_joint); there is no signal for the torques.
4. *Unscaled inputs and init*: on the arms ``qd`` reaches ±15 rad/s and torques ±50 N m; with the
   reference's init the softplus units saturate and the Hessian in qd vanishes.

Where it lives: :mod:`baselines.euler_lagrange` (the Euler–Lagrange terms, inverse and forward models
of any batched Lagrangian, the solvers and the Hessian penalty); :mod:`baselines.lnn_model` (the torch
model :class:`~baselines.lnn_model.LNN`: derivatives by hand for training, the components, the loss);
:mod:`baselines.lnn_control` (the NumPy control model); this module: the named configurations and the
registry's :func:`build`.
"""

from __future__ import annotations

from typing import Any

from baselines.lnn_model import CONFIGS, LNN
from linn_bench.core.errors import UsageError

DEFAULTS: dict[str, Any] = {
    "config": "fair",
    "width": 128,
    "depth": 2,
    "activation": "softplus",
    "input": "cos_sin",
    "scale_inputs": True,
    "loss": "torque",
    "normalise_loss": True,
    "hessian_reg": 1.0,
    "h_floor": 1e-3,
    "solver": "damped",
    "damping": 1e-6,
    "init": "lnn",
    "dtype": "float64",
}
#: The reference implementation's model settings (``config = "reference"``).
REFERENCE: dict[str, Any] = {**DEFAULTS, "config": "reference", "input": "wrap", "scale_inputs": False,
                             "loss": "acceleration", "normalise_loss": False, "hessian_reg": 0.0,
                             "solver": "pinv", "damping": 1e-3}


def build(task: str, n_joints: int, model_config: dict) -> LNN:
    """Registry entry: an LNN for an arm with ``n_joints`` joints (``task`` does not matter).

    Missing keys take the defaults of the named ``config`` (:data:`DEFAULTS` or :data:`REFERENCE`).
    """
    model_config = dict(model_config or {})
    name = model_config.get("config", "fair")
    if name not in CONFIGS:
        raise UsageError(f"unknown lnn model.config {name!r}; choose from: {', '.join(CONFIGS)}")
    base = REFERENCE if name == "reference" else DEFAULTS
    unknown = set(model_config) - set(DEFAULTS)
    if unknown:
        raise UsageError(f"unknown lnn model option(s) {sorted(unknown)}; valid: {', '.join(DEFAULTS)}")
    return LNN(n_joints, **{**base, **model_config})  # a bad value: ValueError, named by config.check_learned
