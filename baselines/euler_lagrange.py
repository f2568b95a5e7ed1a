"""The Euler–Lagrange dynamics of any batched Lagrangian ``L(q, qd)`` (torch autograd), and its solvers.

With generalized forces tau the Euler–Lagrange equations give

    ``H(q, qd) qdd + A(q, qd) qd − ∇_q L = tau``,  ``H = ∇²_qd L``,  ``A = ∇_q ∇_qd L``
    (``A[i, j] = ∂²L / ∂qd_i ∂q_j``),

so the inverse model is ``tau = H qdd + A qd − ∇_q L`` (:func:`lagrangian_inverse`, one
Hessian–vector product: ``(A qd + H qdd) = ∇_qd (∇L · [qd, qdd])`` by the symmetry of the Hessian) and
the forward model ``qdd = H⁺ (tau + ∇_q L − A qd)`` (:func:`lagrangian_forward`), with H⁺ applied as
one of :data:`SOLVERS` says (:func:`apply_inverse`; at one state or a batch in NumPy,
:func:`np_apply_inverse`, :func:`np_apply_inverse_batch`). :func:`euler_lagrange_terms` gives the
terms by a double backward (H and A at one more reverse pass per joint),
:func:`euler_lagrange_terms_func` by ``vmap(jacfwd(jacrev))``, kept as an independent check;
:func:`lagrangian_rest_force` is ``∇_q L(q, 0)``.
:func:`hessian_penalty` penalises eigenvalues of H below a floor. Used by the LNN baseline
(:mod:`baselines.lnn`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch.func import grad, jacfwd, jacrev, vmap

from linn_bench.models.base import SingularModelError, batch_solve

#: ``lagrangian(q, qd) -> (B,)`` for a batch of states (tensors (B, n)).
Lagrangian = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]

SOLVERS = ("pinv", "damped", "solve")


def _leaves(*xs: torch.Tensor) -> list[torch.Tensor]:
    """Detached copies of ``xs`` that require grad (the inputs autograd differentiates in)."""
    return [x.detach().requires_grad_(True) for x in xs]


def _grad(out: torch.Tensor, inputs: list[torch.Tensor], create: bool) -> list[torch.Tensor]:
    """``∂out/∂inputs``, zeros for an input ``out`` does not depend on; ``create``: keep a graph."""
    gs = torch.autograd.grad(out, inputs, create_graph=create, retain_graph=True, allow_unused=True)
    return [torch.zeros_like(x) if g is None else g for g, x in zip(gs, inputs)]


def euler_lagrange_terms(lagrangian: Lagrangian, q: torch.Tensor,
                         qd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``∇_q L`` (B, n), ``A = ∇_q ∇_qd L`` (B, n, n) and ``H = ∇²_qd L`` (B, n, n) at a batch.

    Differentiable in L's parameters when autograd is on; detached results under ``no_grad``.
    """
    create = torch.is_grad_enabled()
    with torch.enable_grad():
        q_, qd_ = _leaves(q, qd)
        grad_q, grad_qd = _grad(lagrangian(q_, qd_).sum(), [q_, qd_], True)
        rows = [_grad(grad_qd[:, i].sum(), [q_, qd_], create) for i in range(q.shape[-1])]
    A = torch.stack([r[0] for r in rows], dim=1)
    H = torch.stack([r[1] for r in rows], dim=1)
    if not create:
        grad_q, A, H = grad_q.detach(), A.detach(), H.detach()
    return grad_q, A, H


def euler_lagrange_terms_func(lagrangian: Lagrangian, q: torch.Tensor,
                              qd: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """:func:`euler_lagrange_terms` by ``torch.func`` per sample (``vmap`` of ``jacfwd(jacrev)``).

    The implementation before issue 10, kept to compare speed and as an independent check.
    """
    def one(q1: torch.Tensor, qd1: torch.Tensor) -> torch.Tensor:
        return lagrangian(q1[None], qd1[None])[0]

    grad_q = vmap(grad(one, argnums=0))(q, qd)
    A, H = vmap(jacfwd(jacrev(one, argnums=1), argnums=(0, 1)))(q, qd)
    return grad_q, A, H


def lagrangian_inverse(lagrangian: Lagrangian, q: torch.Tensor, qd: torch.Tensor,
                       qdd: torch.Tensor) -> torch.Tensor:
    """``tau = H qdd + A qd − ∇_q L`` (B, n), from one Hessian–vector product (no Hessian formed)."""
    create = torch.is_grad_enabled()
    with torch.enable_grad():
        q_, qd_ = _leaves(q, qd)
        grad_q, grad_qd = _grad(lagrangian(q_, qd_).sum(), [q_, qd_], True)
        # ∇_qd (∇_q L · qd + ∇_qd L · qdd) = A qd + H qdd, the tangent held constant
        hv = _grad((grad_q * qd.detach()).sum() + (grad_qd * qdd.detach()).sum(), [qd_], create)[0]
    tau = hv - grad_q
    return tau if create else tau.detach()


def lagrangian_rest_force(lagrangian: Lagrangian, q: torch.Tensor) -> torch.Tensor:
    """``∇_q L(q, 0)`` (B, n): the generalized force of L at rest (minus a model's gravity torque).

    Differentiable in L's parameters when autograd is on; detached under ``no_grad``.
    """
    create = torch.is_grad_enabled()
    with torch.enable_grad():
        (q_,) = _leaves(q)
        g = _grad(lagrangian(q_, torch.zeros_like(q_)).sum(), [q_], create)[0]
    return g if create else g.detach()


def lagrangian_forward(lagrangian: Lagrangian, q: torch.Tensor, qd: torch.Tensor, tau: torch.Tensor,
                       solver: str = "damped", damping: float = 1e-6) -> torch.Tensor:
    """``qdd = H⁺ (tau + ∇_q L − A qd)`` (B, n), H⁺ as ``solver`` says (see :data:`SOLVERS`)."""
    grad_q, A, H = euler_lagrange_terms(lagrangian, q, qd)
    rhs = (tau + grad_q - (A @ qd.unsqueeze(-1)).squeeze(-1)).unsqueeze(-1)
    return apply_inverse(H, rhs, solver, damping).squeeze(-1)


def apply_inverse(H: torch.Tensor, rhs: torch.Tensor, solver: str, damping: float) -> torch.Tensor:
    """``H⁺ rhs`` (pinv), ``(HᵀH + λI)⁻¹ Hᵀ rhs`` with ``λ = damping ‖H‖²_F / n`` (damped), ``H⁻¹ rhs`` (solve)."""
    if solver == "pinv":
        return torch.linalg.pinv(H) @ rhs
    if solver == "damped":
        n = H.shape[-1]
        Ht = H.transpose(-1, -2)
        lam = damping * (H * H).sum(dim=(-1, -2), keepdim=True) / n
        return torch.linalg.solve(Ht @ H + lam * torch.eye(n, dtype=H.dtype), Ht @ rhs)
    if solver == "solve":
        return torch.linalg.solve_ex(H, rhs)[0]
    raise ValueError(f"unknown LNN solver {solver!r}; choose from: {', '.join(SOLVERS)}")


def np_apply_inverse(H: np.ndarray, rhs: np.ndarray, solver: str, damping: float) -> np.ndarray:
    """:func:`apply_inverse` at one state (NumPy)."""
    n = H.shape[-1]
    if solver == "pinv":
        return np.linalg.pinv(H) @ rhs
    if solver == "damped":
        return np.linalg.solve(H.T @ H + damping * float(np.sum(H * H)) / n * np.eye(n), H.T @ rhs)
    try:
        return np.linalg.solve(H, rhs)
    except np.linalg.LinAlgError as err:
        raise SingularModelError("LNN Hessian is singular") from err


def np_apply_inverse_batch(H: np.ndarray, rhs: np.ndarray, solver: str, damping: float) -> np.ndarray:
    """:func:`np_apply_inverse` at a batch (B, n, n), (B, n); rows it cannot solve are NaN."""
    n = H.shape[-1]
    if solver == "pinv":
        out = np.full(rhs.shape, np.nan)
        ok = np.isfinite(H).all(axis=(1, 2))
        if ok.any():
            out[ok] = np.einsum("bij,bj->bi", np.linalg.pinv(H[ok]), rhs[ok])
        return out
    if solver == "damped":
        Ht = H.transpose(0, 2, 1)
        lam = damping * np.sum(H * H, axis=(1, 2)) / n
        return batch_solve(Ht @ H + lam[:, None, None] * np.eye(n), np.einsum("bij,bj->bi", Ht, rhs))
    return batch_solve(H, rhs)


def hessian_penalty(H: torch.Tensor, h_floor: float, h_unit: float | torch.Tensor = 1.0) -> torch.Tensor:
    """``mean_b Σ_i (relu(h_floor − λ_i) / h_unit)²`` over the eigenvalues of the symmetrised H (B, n, n)."""
    lam = torch.linalg.eigvalsh(0.5 * (H + H.transpose(-1, -2)))
    return torch.mean(torch.sum((torch.relu(h_floor - lam) / h_unit) ** 2, dim=-1))
