"""Small MLPs shared by the baselines, with input derivatives in torch and in NumPy.

The torch side propagates the Jacobian with respect to the network input alongside the forward
pass (forward mode by hand), so that a model's training graph holds no autograd-of-autograd. The
NumPy side evaluates an exported MLP at one input for the control loop, with derivatives up to third
order (what LNN's Christoffel term needs), which costs microseconds where torch costs tens.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from torch import nn

ACTIVATIONS = ("tanh", "softplus", "relu")


class InitLinear(nn.Linear):
    """A linear layer whose ``reset_parameters`` applies a baseline's own initialisation.

    The generic trainer re-initialises every submodule through ``reset_parameters`` under the run's
    seed, so the scheme must live here rather than in the model's constructor.

    Args:
        scheme: ``"fan_in"`` — truncated normal (±2 std) with std ``scale / sqrt(fan_in)``, as haiku's
            default initialiser; ``"max_dim"`` — normal with std ``scale / sqrt(max(fan_in, fan_out))``,
            the LNN reference's. Biases are zero in both.
        scale: the factor above.
    """

    def __init__(self, d_in: int, d_out: int, dtype: torch.dtype, scheme: str = "fan_in", scale: float = 1.0):
        object.__setattr__(self, "_scheme", (scheme, float(scale)))
        super().__init__(d_in, d_out, dtype=dtype)

    def reset_parameters(self) -> None:
        scheme, scale = self._scheme
        fan_out, fan_in = self.weight.shape
        with torch.no_grad():
            if scheme == "fan_in":
                std = scale / math.sqrt(fan_in)
                nn.init.trunc_normal_(self.weight, std=std, a=-2 * std, b=2 * std)
            elif scheme == "max_dim":
                self.weight.normal_(0.0, scale / math.sqrt(max(fan_in, fan_out)))
            else:
                raise ValueError(f"unknown initialisation {scheme!r}")
            self.bias.zero_()


def make_mlp(d_in: int, d_out: int, width: int, depth: int, dtype: torch.dtype,
             init: str = "fan_in") -> nn.ModuleList:
    """``depth`` hidden layers of ``width`` units and a linear output layer.

    ``init = "fan_in"``: every layer as haiku's default (see :class:`InitLinear`), which the DeLaN
    reference uses. ``init = "lnn"``: the LNN reference's layer-wise scheme for a uniform-width MLP,
    std ``s / sqrt(max(fan_in, fan_out))`` with ``s = 2.2`` for the first layer, ``0.58 i`` for hidden
    layer ``i`` (counting the first as 0) and ``max(fan_in, fan_out)`` for the output layer.
    """
    sizes = [d_in] + [width] * depth + [d_out]
    last = len(sizes) - 2
    layers = nn.ModuleList()
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        if init == "fan_in":
            layers.append(InitLinear(a, b, dtype, "fan_in", 1.0))
        elif init == "lnn":
            scale = 2.2 if i == 0 else (max(a, b) if i == last else 0.58 * i)
            layers.append(InitLinear(a, b, dtype, "max_dim", scale))
        else:
            raise ValueError(f"unknown initialisation {init!r}; choose from: fan_in, lnn")
    return layers


def torch_act(name: str, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Activation and its first derivative at ``z``."""
    if name == "tanh":
        t = torch.tanh(z)
        return t, 1.0 - t * t
    if name == "softplus":
        return nn.functional.softplus(z), torch.sigmoid(z)
    if name == "relu":
        return torch.relu(z), (z > 0).to(z.dtype)
    raise ValueError(f"unknown activation {name!r}; choose from: {', '.join(ACTIVATIONS)}")


def mlp(layers: nn.ModuleList, act: str, x: torch.Tensor) -> torch.Tensor:
    """Plain forward pass, (B, d_in) -> (B, d_out)."""
    for lin in layers[:-1]:
        x = torch_act(act, lin(x))[0]
    return layers[-1](x)


def mlp_with_jacobian(layers: nn.ModuleList, act: str, x: torch.Tensor,
                      x_jac: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Output (B, d_out) and its Jacobian with respect to the input, (B, d_out, d_in).

    With ``x_jac = ∂x/∂u`` (B, d_in, m), the input being a function of some ``u``, the Jacobian is
    with respect to ``u`` instead, (B, d_out, m) (the chain rule through the input map).
    """
    h, J = x, x_jac
    for lin in layers[:-1]:
        z = lin(h)
        h, d = torch_act(act, z)
        Jz = lin.weight.expand(x.shape[0], -1, -1) if J is None else lin.weight @ J
        J = d.unsqueeze(-1) * Jz
    out = layers[-1]
    return out(h), out.weight @ J


def mlp_with_jacobian_t(layers: nn.ModuleList, act: str, x: torch.Tensor,
                        x_jac: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`mlp_with_jacobian` with the Jacobian transposed, (B, m, d_out): ``J[b, k, o] = ∂y_o/∂u_k``.

    Laid out this way every layer's Jacobian product is one matrix product over the stacked rows
    (``(B m, width) @ Wᵀ``) instead of a batched product with the weight broadcast to every sample.
    """
    if x_jac is None:
        x_jac = torch.eye(x.shape[-1], dtype=x.dtype).expand(x.shape[0], -1, -1)
    h, J = x, x_jac.transpose(-1, -2)
    for lin in layers[:-1]:
        h, d = torch_act(act, lin(h))
        J = d.unsqueeze(1) * (J @ lin.weight.T)
    out = layers[-1]
    return out(h), J @ out.weight.T


def export(layers: nn.ModuleList) -> list[tuple[np.ndarray, np.ndarray]]:
    """The layers' weights and biases as float64 NumPy arrays."""
    return [(lin.weight.detach().cpu().double().numpy().copy(), lin.bias.detach().cpu().double().numpy().copy())
            for lin in layers]


def np_act(name: str, z: np.ndarray, order: int) -> list[np.ndarray]:
    """Activation and its derivatives up to ``order`` at ``z``: ``[s, s', s'', s''']`` truncated."""
    if name == "tanh":
        t = np.tanh(z)
        d1 = 1.0 - t * t
        d2 = -2.0 * t * d1
        d3 = -2.0 * d1 * d1 - 2.0 * t * d2
        out = [t, d1, d2, d3]
    elif name == "softplus":
        s = 0.5 * (1.0 + np.tanh(0.5 * z))  # the logistic function, without overflow
        d2 = s * (1.0 - s)
        out = [np.logaddexp(0.0, z), s, d2, d2 * (1.0 - 2.0 * s)]
    elif name == "relu":
        zero = np.zeros_like(z)
        out = [np.maximum(z, 0.0), (z > 0).astype(float), zero, zero]
    else:
        raise ValueError(f"unknown activation {name!r}; choose from: {', '.join(ACTIVATIONS)}")
    return out[: order + 1]


def np_mlp_jacobian(params: list[tuple[np.ndarray, np.ndarray]], act: str, x: np.ndarray,
                    x_jac: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Output (d_out,) and Jacobian (d_out, d_in) of an exported MLP at one input.

    With ``x_jac = ∂x/∂u`` (d_in, m) the Jacobian is with respect to ``u``, (d_out, m).
    """
    W, b = params[0]
    h, d = np_act(act, W @ x + b, 1)
    J = d[:, None] * (W if x_jac is None else W @ x_jac)
    for W, b in params[1:-1]:
        h, d = np_act(act, W @ h + b, 1)
        J = d[:, None] * (W @ J)
    W, b = params[-1]
    return W @ h + b, W @ J


def np_mlp_taylor3(params: list[tuple[np.ndarray, np.ndarray]], act: str,
                   x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Value, gradient (d,), Hessian (d, d) and third derivatives (d, d, d) of a scalar MLP at ``x``.

    Forward-mode propagation of the pre-activations' derivatives ``Jz, Hz, Tz`` through each layer:
    ``a = s(z)`` has ``Ja = s' Jz``, ``Ha_ij = s'' Jz_i Jz_j + s' Hz_ij`` and
    ``Ta_ijk = s''' Jz_i Jz_j Jz_k + s'' (Hz_ij Jz_k + Hz_ik Jz_j + Hz_jk Jz_i) + s' Tz_ijk``.
    """
    W, b = params[0]
    s, d1, d2, d3 = np_act(act, W @ x + b, 3)
    WW = W[:, :, None] * W[:, None, :]
    J = d1[:, None] * W
    H = d2[:, None, None] * WW
    T = d3[:, None, None, None] * (WW[:, :, :, None] * W[:, None, None, :])
    h = s
    for W, b in params[1:-1]:
        z = W @ h + b
        Jz = W @ J
        Hz = np.tensordot(W, H, axes=1)
        Tz = np.tensordot(W, T, axes=1)
        s, d1, d2, d3 = np_act(act, z, 3)
        JJ = Jz[:, :, None] * Jz[:, None, :]
        HJ = Hz[:, :, :, None] * Jz[:, None, None, :]
        T = (d3[:, None, None, None] * (JJ[:, :, :, None] * Jz[:, None, None, :])
             + d2[:, None, None, None] * (HJ + HJ.transpose(0, 1, 3, 2) + HJ.transpose(0, 3, 1, 2))
             + d1[:, None, None, None] * Tz)
        H = d2[:, None, None] * JJ + d1[:, None, None] * Hz
        J = d1[:, None] * Jz
        h = s
    W, b = params[-1]
    w = W[0]
    return float(w @ h + b[0]), w @ J, np.tensordot(w, H, axes=1), np.tensordot(w, T, axes=1)


def np_mlp_taylor3_sliced(params: list[tuple[np.ndarray, np.ndarray]], act: str, x: np.ndarray,
                          rows: np.ndarray, cols: np.ndarray,
                          x_jac: np.ndarray | None = None) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Like :func:`np_mlp_taylor3`, but only the slices a Lagrangian model needs.

    Returns the value, the gradient (d,), the Hessian rows ``hess[rows, :]`` (R, d) and the third
    derivatives ``third[rows][:, rows][:, :, cols]`` (R, R, K) — for LNN, rows = the qd inputs and
    cols = the q inputs. All derivative arrays of a layer are stacked into one matrix so that each
    layer costs one matmul.

    With ``x_jac = ∂x/∂u`` (d_in, d) the derivatives are with respect to ``u`` (d = its size). The
    input map may be nonlinear, but the ``rows`` coordinates of ``u`` must enter it linearly and apart
    from the others (so ``∂²x/∂u_r∂u = 0`` for r in rows), as ``x = [cos q, sin q, qd / s]`` does for
    the qd rows: then only ``∂x/∂u`` is needed.
    """
    W, b = params[0]
    z = W @ x + b
    if x_jac is not None:
        W = W @ x_jac
    d, R, K = W.shape[1], len(rows), len(cols)
    sizes = np.cumsum([1, d, R * d, R * R * K])
    s, d1, d2, d3 = np_act(act, z, 3)
    WR, WK = W[:, rows], W[:, cols]
    w_ = W.shape[0]
    M = np.empty((w_, sizes[-1]))
    M[:, 0] = s
    M[:, 1:sizes[1]] = d1[:, None] * W
    M[:, sizes[1]:sizes[2]] = (d2[:, None, None] * (WR[:, :, None] * W[:, None, :])).reshape(w_, -1)
    M[:, sizes[2]:] = (d3[:, None, None, None]
                       * (WR[:, :, None, None] * WR[:, None, :, None] * WK[:, None, None, :])).reshape(w_, -1)
    for W, b in params[1:-1]:
        Z = W @ M
        w_ = W.shape[0]
        z = Z[:, 0] + b
        Jz = Z[:, 1:sizes[1]]
        HzR = Z[:, sizes[1]:sizes[2]].reshape(w_, R, d)
        Tz = Z[:, sizes[2]:].reshape(w_, R, R, K)
        s, d1, d2, d3 = np_act(act, z, 3)
        JR, JK = Jz[:, rows], Jz[:, cols]
        HRR, HRK = HzR[:, :, rows], HzR[:, :, cols]
        M = np.empty((w_, sizes[-1]))
        M[:, 0] = s
        M[:, 1:sizes[1]] = d1[:, None] * Jz
        M[:, sizes[1]:sizes[2]] = (d2[:, None, None] * (JR[:, :, None] * Jz[:, None, :])
                                   + d1[:, None, None] * HzR).reshape(w_, -1)
        M[:, sizes[2]:] = (d3[:, None, None, None] * (JR[:, :, None, None] * JR[:, None, :, None] * JK[:, None, None, :])
                           + d2[:, None, None, None] * (HRR[:, :, :, None] * JK[:, None, None, :]
                                                        + HRK[:, :, None, :] * JR[:, None, :, None]
                                                        + HRK[:, None, :, :] * JR[:, :, None, None])
                           + d1[:, None, None, None] * Tz).reshape(w_, -1)
    W, b = params[-1]
    out = W[0] @ M
    return (float(out[0] + b[0]), out[1:sizes[1]], out[sizes[1]:sizes[2]].reshape(R, d),
            out[sizes[2]:].reshape(R, R, K))


def np_mlp_taylor2_rows_batch(params: list[tuple[np.ndarray, np.ndarray]], act: str, x: np.ndarray,
                              rows: np.ndarray, x_jac: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value (B,), gradient (B, d) and Hessian rows ``hess[:, rows, :]`` (B, R, d) of an exported scalar
    MLP at a batch of inputs ``x`` (B, d_in), with respect to ``u`` where ``x_jac = ∂x/∂u`` (B, d_in, d).

    The batched second-order part of :func:`np_mlp_taylor3_sliced`, under the same condition: the
    ``rows`` coordinates of ``u`` enter ``x`` linearly and apart from the others, so ``∂x/∂u`` is all
    that is needed. The layer width is the last axis throughout, so that each layer is one matrix product
    over every state and derivative at once.
    """
    B, d, R = x.shape[0], x_jac.shape[2], len(rows)
    W, b = params[0]
    z = x @ W.T + b  # (B, w)
    J = np.swapaxes(x_jac, 1, 2) @ W.T  # (B, d, w)
    s, d1, d2 = np_act(act, z, 2)
    Hr = d2[:, None, None, :] * J[:, rows, None, :] * J[:, None, :, :]  # (B, R, d, w)
    Jh = d1[:, None, :] * J
    h = s
    for W, b in params[1:-1]:
        w = W.shape[0]
        z = h @ W.T + b
        Jz = (Jh.reshape(B * d, -1) @ W.T).reshape(B, d, w)
        Hz = (Hr.reshape(B * R * d, -1) @ W.T).reshape(B, R, d, w)
        s, d1, d2 = np_act(act, z, 2)
        Hr = d2[:, None, None, :] * Jz[:, rows, None, :] * Jz[:, None, :, :] + d1[:, None, None, :] * Hz
        Jh = d1[:, None, :] * Jz
        h = s
    W, b = params[-1]
    return h @ W[0] + b[0], Jh @ W[0], Hr @ W[0]


def torch_act2(name: str, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Activation and its first two derivatives at ``z`` (torch; :func:`np_act` to order 2)."""
    if name == "tanh":
        t = torch.tanh(z)
        d1 = 1.0 - t * t
        return t, d1, -2.0 * t * d1
    if name == "softplus":
        s = torch.sigmoid(z)
        return nn.functional.softplus(z), s, s * (1.0 - s)
    if name == "relu":
        return torch.relu(z), (z > 0).to(z.dtype), torch.zeros_like(z)
    raise ValueError(f"unknown activation {name!r}; choose from: {', '.join(ACTIVATIONS)}")


def mlp_taylor2_rows(layers: nn.ModuleList, act: str, x: torch.Tensor, J0: torch.Tensor,
                     rows: slice) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Value (B,), gradient (B, d) and Hessian rows ``hess[:, rows, :]`` (B, R, d) of a scalar MLP
    (torch) in some coordinates ``u``: :func:`np_mlp_taylor2_rows_batch`'s numbers, computed another way.

    ``x`` (B, d_in) is the MLP's input and ``J0 = ∂z₁/∂u`` (B, d, width) the first layer's
    pre-activation Jacobian, i.e. ``(W₁ ∂x/∂u)ᵀ``. The ``rows`` coordinates of ``u`` must enter ``x``
    linearly and apart from the others (``∂²x/∂u_r∂u = 0``), so that no second derivative of the input
    map appears in those rows.

    Each pre-activation ``z_l`` is linear in the previous layer's output, so the only curvature is the
    activations': ``∂²y/∂u² = Σ_l J_lᵀ diag(σ''(z_l) ⊙ δ_l) J_l`` with ``J_l = ∂z_l/∂u`` (carried
    forward, ``J_{l+1} = W_{l+1} diag(σ'(z_l)) J_l``) and ``δ_l = ∂y/∂σ(z_l)`` (carried backward,
    ``δ_l = W_{l+1}ᵀ (σ'(z_{l+1}) ⊙ δ_{l+1})``, ``δ_last = w_out``). The rows are then one batched
    matrix product per layer, (B, R, width) @ (B, width, d), and no (B, R, d, width) tensor is formed.
    Every operation is a plain tensor op, so autograd differentiates the results in the weights with one
    reverse pass (no autograd of autograd).
    """
    hidden = layers[:-1]
    Js, d1s, d2s = [], [], []
    h, J = x, J0
    for i, lin in enumerate(hidden):
        if i > 0:
            J = Ja @ lin.weight.T  # (B, d, w)
        h, d1, d2 = torch_act2(act, lin(h))
        Js.append(J)
        d1s.append(d1)
        d2s.append(d2)
        Ja = d1.unsqueeze(1) * J
    out = layers[-1]
    w = out.weight[0]
    delta: torch.Tensor = w
    hr = None
    for i in range(len(hidden) - 1, -1, -1):
        J = Js[i]
        term = (J[:, rows] * (delta * d2s[i]).unsqueeze(1)) @ J.transpose(1, 2)  # (B, R, d)
        hr = term if hr is None else hr + term
        if i > 0:
            delta = (delta * d1s[i]) @ hidden[i].weight
    return out(h)[:, 0], Ja @ w, hr


def mlp_taylor2_tangent(layers: nn.ModuleList, act: str, x: torch.Tensor, dx: torch.Tensor, x_rows: torch.Tensor,
                        hessian_graph: bool = True) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """A scalar MLP ``y(x(u))`` (torch) and the second-order terms a Lagrangian's inverse dynamics needs,
    without any (B, d, width) tensor: what :func:`mlp_taylor2_rows` gives, contracted with a tangent.

    Args:
        layers, act: the MLP.
        x: its input (B, d_in).
        dx: the input's tangent ``(∂x/∂u) v`` along a direction ``v`` of the coordinates, (B, d_in).
        x_rows: ``∂x/∂u_r`` for the R "row" coordinates, (R, d_in) or (B, R, d_in). Those coordinates
            must enter ``x`` linearly and apart from the others (``∂²x/∂u_r∂u = 0``).
        hessian_graph: ``False``: the Hessian block is computed outside autograd (detached), which
            saves its share of the graph when the caller only inspects it.

    Returns:
        ``y`` (B,); ``∂y/∂x`` (B, d_in) (the caller applies the input map's Jacobian); the row block of
        the Hessian ``∂²y/∂u_r∂u_s`` (B, R, R); and the Hessian rows applied to the tangent,
        ``Σ_j ∂²y/∂u_r∂u_j v_j`` (B, R).

    As in :func:`mlp_taylor2_rows`, ``∂²y/∂u_r∂u = Σ_l J_l[r]ᵀ diag(σ''(z_l) ⊙ δ_l) J_l``; here only the
    rows ``J_l[r]`` (B, R, width) and the tangent ``J_l v`` (B, width) are carried forward, and the
    adjoint ``δ_l`` backward. Plain tensor ops: autograd differentiates the results in the weights with
    one reverse pass.
    """
    hidden = layers[:-1]
    Jr, ts, d1s, d2s = [], [], [], []
    h = x
    for i, lin in enumerate(hidden):
        W = lin.weight
        if i == 0:
            r, t = x_rows @ W.T, dx @ W.T  # (…, R, w), (B, w)
        else:
            r, t = (d1.unsqueeze(-2) * r) @ W.T, (d1 * t) @ W.T
        h, d1, d2 = torch_act2(act, lin(h))
        Jr.append(r)
        ts.append(t)
        d1s.append(d1)
        d2s.append(d2)
    out = layers[-1]
    delta: torch.Tensor = out.weight[0]
    hrr = hv = None
    R = x_rows.shape[-2]
    for i in range(len(hidden) - 1, -1, -1):
        c = delta * d2s[i]  # (B, w)
        r = Jr[i]
        v = ((c * ts[i]) @ r.T) if r.dim() == 2 else (r * (c * ts[i]).unsqueeze(-2)).sum(-1)
        with torch.set_grad_enabled(hessian_graph and torch.is_grad_enabled()):
            if r.dim() == 2:  # rows the same for every sample (the first layer's): a plain matrix product
                rr = (c @ (r.unsqueeze(1) * r.unsqueeze(0)).reshape(R * R, -1).T).reshape(-1, R, R)
            else:  # (torch's batched matmul of such small matrices is slower than products and sums)
                rr = ((r * c.unsqueeze(-2)).unsqueeze(2) * r.unsqueeze(1)).sum(-1)
        hrr, hv = (rr, v) if hrr is None else (hrr + rr, hv + v)
        delta = (delta * d1s[i]) @ hidden[i].weight
    return out(h)[:, 0], delta, hrr, hv


class HessianRows:
    """The row block ``∂²y/∂u_r∂u_s`` (B, R, R) of a scalar MLP, built on demand from the quantities a
    :func:`mlp_grad_tangent` pass keeps (see there); call it with or without autograd."""

    def __init__(self, layers: nn.ModuleList, x_rows: torch.Tensor, d1s: list[torch.Tensor],
                 curvs: list[torch.Tensor]):
        self._layers, self._x_rows, self._d1s, self._curvs = layers, x_rows, d1s, curvs

    def __call__(self) -> torch.Tensor:
        """``Σ_l J_l[r] diag(σ''(z_l) ⊙ δ_l) J_l[r]ᵀ``, the rows ``J_l[r]`` carried forward
        (``J_0[r] = x_rows W_0ᵀ``, ``J_{l+1}[r] = (σ'(z_l) ⊙ J_l[r]) W_{l+1}ᵀ``), each term one batched
        matrix product."""
        hrr = None
        r = None
        for i, lin in enumerate(self._layers[:-1]):
            r = self._x_rows @ lin.weight.T if i == 0 else (self._d1s[i - 1].unsqueeze(-2) * r) @ lin.weight.T
            c = self._curvs[i]
            if r.dim() == 2:  # rows the same for every sample (the first layer's): (B, w) @ (w, R R)
                R = r.shape[0]
                rr = (c @ (r.unsqueeze(1) * r.unsqueeze(0)).reshape(R * R, -1).T).reshape(-1, R, R)
            else:
                rr = (r * c.unsqueeze(-2)) @ r.transpose(-1, -2)
            hrr = rr if hrr is None else hrr + rr
        return hrr


def mlp_grad_tangent(layers: nn.ModuleList, act: str, x: torch.Tensor, dx: torch.Tensor,
                     x_rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, HessianRows]:
    """A scalar MLP ``y(x)`` (torch), its input gradient and the gradient's derivative along a tangent,
    by forward-over-reverse by hand: what :func:`mlp_taylor2_tangent` gives, at a cost that does not
    grow with the number of rows.

    Args:
        layers, act: the MLP.
        x: its input (B, d_in).
        dx: the input's tangent ``(∂x/∂u) v`` along a direction ``v`` of the coordinates, (B, d_in).
        x_rows: ``∂x/∂u_r`` for the R "row" coordinates, (R, d_in); they must enter ``x`` linearly and
            apart from the others (``∂²x/∂u_r∂u = 0``), so that ``Σ_j ∂²y/∂u_r∂u_j v_j`` is
            ``x_rows`` applied to the derivative of ``∂y/∂x`` along ``dx``.

    Returns:
        ``y`` (B,); ``g = ∂y/∂x`` (B, d_in); its derivative along the tangent, ``(∂²y/∂x²) dx`` (B, d_in)
        (``ġ @ x_rowsᵀ`` is the Hessian rows applied to ``v``); and a :class:`HessianRows` that forms
        the row block ``∂²y/∂u_r∂u_s`` (B, R, R) when called (not before).

    The pass: forward ``z_l = W_l h_{l-1} + b_l``, ``h_l = σ(z_l)`` with the tangent
    ``ż_l = W_l ḣ_{l-1}``, ``ḣ_l = σ'(z_l) ż_l``; backward from ``δ = w_out`` with the cotangent
    ``γ_l = σ'(z_l) ⊙ δ_l`` and ``δ_{l-1} = W_lᵀ γ_l``, and its tangent
    ``γ̇_l = σ'(z_l) ⊙ δ̇_l + σ''(z_l) ⊙ ż_l ⊙ δ_l``, ``δ̇_{l-1} = W_lᵀ γ̇_l``. Every layer is a few
    (B, width) products: no (B, R, width) tensor, unlike the rows that :func:`mlp_taylor2_tangent`
    carries. Plain tensor ops: autograd differentiates the results in the weights with one reverse
    pass.
    """
    hidden = layers[:-1]
    d1s, d2s, tzs = [], [], []
    h, t = x, dx
    for lin in hidden:
        tz = t @ lin.weight.T
        h, d1, d2 = torch_act2(act, lin(h))
        t = d1 * tz
        d1s.append(d1)
        d2s.append(d2)
        tzs.append(tz)
    out = layers[-1]
    delta: torch.Tensor = out.weight[0]
    ddelta = None
    curvs: list[torch.Tensor] = [None] * len(hidden)  # type: ignore[list-item]
    for i in range(len(hidden) - 1, -1, -1):
        curvs[i] = delta * d2s[i]  # σ''(z_l) ⊙ δ_l: the layer's curvature weights
        gdot = curvs[i] * tzs[i] if ddelta is None else ddelta * d1s[i] + curvs[i] * tzs[i]
        W = hidden[i].weight
        delta, ddelta = (delta * d1s[i]) @ W, gdot @ W
    return out(h)[:, 0], delta, ddelta, HessianRows(layers, x_rows, d1s, curvs)
