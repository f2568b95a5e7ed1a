"""Lagrangian-informed neural networks (paper 3.1, 4.1): four variants behind one builder.

``tau_hat = H_hat(q) qdd + C_hat(q, qd) qd + G_hat(q) + F_hat(qd)``, each term from a sub-network on
physics-guided features (:mod:`linn_bench.models.features`). Variants (``model.variant``):

* ``"linear"`` — every sub-network is one affine layer from its features to ``vec(H)`` (n²),
  ``vec(C)`` (n²), ``G`` (n), ``F`` (n): methods ``linn`` (eq21 / dictionary) and ``linn-aug``
  (augmented). Linear in its weights, so :meth:`LINN.fit_least_squares` gives the exact minimiser of
  eq. (9).
* ``"mlp"`` — every sub-network has ``hidden`` tanh layers (default 4 × 64): method ``linn-mlp``.
* ``"convex"`` — eq. (7)–(8): ``H_hat = sum_v softmax(w)_v L_v L_v^T``, ``V`` factors (default 4)
  from a leaky-ReLU base network (``base_hidden``, default 3 × 64) with a linear head for the strictly
  lower triangle and a softplus head (plus ``diag_min``) for the diagonal of every ``L_v``; C and G
  from tanh networks (``cg_hidden``, default 4 × 64); F linear on ``phi_F``. H is symmetric positive
  definite by construction. Method ``linn-convex``.

The last-layer basis of every sub-network (its features plus a constant 1 when it is linear, its last
hidden layer plus 1 otherwise) and its last-layer weights are exported by :meth:`LINN.control_model`
as a NumPy :class:`LINNControlModel`, the fast path of the control loop and the object the online
update laws (18)–(19) adapt. Everything is float64.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch
from torch import nn

from linn_bench.core.errors import UsageError
from linn_bench.models import features as feat
from linn_bench.models.base import AdaptiveControlModel, Components, DynamicsModel

DTYPE = torch.float64
VARIANTS = ("linear", "mlp", "convex")
ACTIVATIONS = ("tanh", "leaky_relu")
LEAKY_SLOPE = 0.01
_ONE = np.ones(1)

#: Defaults filled in for keys a model config leaves out.
DEFAULTS: dict[str, Any] = {
    "variant": "linear",
    "features": "eq21",
    "hidden": [64, 64, 64, 64],  # mlp: hidden layers of every sub-network
    "activation": "tanh",  # mlp
    "V": 4,  # convex: number of L_v factors
    "base_hidden": [64, 64, 64],  # convex: leaky-ReLU base network of H
    "cg_hidden": [64, 64, 64, 64],  # convex: tanh networks of C and G
    "diag_min": 1e-3,  # convex: added to the softplus diagonal of every L_v
}


def build(task: str, n_joints: int, model_config: dict) -> "LINN":
    """Build an untrained LINN (the registry's builder for linn, linn-mlp, linn-aug, linn-convex).

    Args:
        task: ``two_joint`` or ``three_joint`` (recorded in the config; the features decide the rest).
        n_joints: number of joints.
        model_config: ``variant`` (linear | mlp | convex), ``features`` (eq21 | augmented | dictionary)
            and optionally the sizes in :data:`DEFAULTS`.

    Raises:
        UsageError: on an unknown key or value.
    """
    return LINN(task, n_joints, model_config)


def resolve_config(n_joints: int, model_config: dict) -> dict[str, Any]:
    """The model config with defaults filled in, validated."""
    unknown = sorted(set(model_config) - set(DEFAULTS))
    if unknown:
        raise UsageError(f"unknown model option(s) {', '.join(unknown)} for LINN; allowed: {', '.join(DEFAULTS)}")
    cfg = {**copy.deepcopy(DEFAULTS), **copy.deepcopy(dict(model_config))}
    if cfg["variant"] not in VARIANTS:
        raise UsageError(f"unknown model.variant {cfg['variant']!r}; choose from: {', '.join(VARIANTS)}")
    if cfg["activation"] not in ACTIVATIONS:
        raise UsageError(f"unknown model.activation {cfg['activation']!r}; choose from: {', '.join(ACTIVATIONS)}")
    feat.check(cfg["features"], n_joints)
    for key in ("hidden", "base_hidden", "cg_hidden"):
        sizes = cfg[key]
        if not isinstance(sizes, list) or not all(isinstance(h, int) and h > 0 for h in sizes):
            raise UsageError(f"model.{key} must be a list of positive integers, got {sizes!r}")
    if cfg["variant"] == "convex" and not cfg["base_hidden"]:
        raise UsageError("model.base_hidden must have at least one layer for the convex variant")
    if not isinstance(cfg["V"], int) or cfg["V"] < 1:
        raise UsageError(f"model.V must be a positive integer, got {cfg['V']!r}")
    if not float(cfg["diag_min"]) >= 0:
        raise UsageError(f"model.diag_min must be >= 0, got {cfg['diag_min']!r}")
    cfg["diag_min"] = float(cfg["diag_min"])
    return cfg


def softplus(x: torch.Tensor) -> torch.Tensor:
    """``log(1 + e^x)``, evaluated stably; the same formula as :func:`_np_softplus`."""
    return x.clamp(min=0) + torch.log1p(torch.exp(-x.abs()))


def _np_softplus(x: np.ndarray) -> np.ndarray:
    return np.maximum(x, 0) + np.log1p(np.exp(-np.abs(x)))


class SubNet(nn.Module):
    """Features -> hidden layers (possibly none) -> affine output layer."""

    def __init__(self, d_in: int, d_out: int, hidden: list[int], activation: str):
        super().__init__()
        sizes = [d_in, *hidden]
        self.hidden = nn.ModuleList(nn.Linear(a, b, dtype=DTYPE) for a, b in zip(sizes[:-1], sizes[1:]))
        self.out = nn.Linear(sizes[-1], d_out, dtype=DTYPE)
        self.activation = activation

    def last_hidden(self, x: torch.Tensor) -> torch.Tensor:
        """The input of the output layer (the features themselves when there is no hidden layer)."""
        act = torch.tanh if self.activation == "tanh" else (lambda z: nn.functional.leaky_relu(z, LEAKY_SLOPE))
        for layer in self.hidden:
            x = act(layer(x))
        return x

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(self.last_hidden(x))

    def export(self) -> tuple[list[tuple[np.ndarray, np.ndarray]], np.ndarray]:
        """NumPy copies: the hidden layers' ``(W, b)`` and the output layer as ``[W | b]``."""
        layers = [(l.weight.detach().numpy().copy(), l.bias.detach().numpy().copy()) for l in self.hidden]
        out = torch.cat([self.out.weight, self.out.bias.unsqueeze(-1)], dim=-1).detach().numpy().copy()
        return layers, out


class LINN(DynamicsModel):
    """A Lagrangian-informed neural network; see the module docstring for the variants."""

    def __init__(self, task: str, n_joints: int, model_config: dict):
        super().__init__()
        self.task = task
        self.n_joints = n = int(n_joints)
        self.cfg = resolve_config(n, model_config)
        self.variant: str = self.cfg["variant"]
        self.features: str = self.cfg["features"]
        self.method = {"linear": "linn-aug" if self.features == "augmented" else "linn",
                       "mlp": "linn-mlp", "convex": "linn-convex"}[self.variant]
        d = feat.dims(self.features, n)
        outs = {"H": n * n, "C": n * n, "G": n, "F": n}
        if self.variant == "linear":
            self.nets = nn.ModuleDict({p: SubNet(d[p], outs[p], [], "tanh") for p in feat.PARTS})
        elif self.variant == "mlp":
            self.nets = nn.ModuleDict({p: SubNet(d[p], outs[p], self.cfg["hidden"], self.cfg["activation"])
                                       for p in feat.PARTS})
        else:
            V = self.cfg["V"]
            self.nets = nn.ModuleDict({
                "C": SubNet(d["C"], outs["C"], self.cfg["cg_hidden"], "tanh"),
                "G": SubNet(d["G"], outs["G"], self.cfg["cg_hidden"], "tanh"),
                "F": SubNet(d["F"], outs["F"], [], "tanh"),
            })
            # The base network's output layer is the off-diagonal head; a second head gives the diagonal.
            self.h_base = SubNet(d["H"], V * n * (n - 1) // 2, self.cfg["base_hidden"], "leaky_relu")
            self.h_diag = nn.Linear(self.cfg["base_hidden"][-1], V * n, dtype=DTYPE)
            self.w_H = nn.Parameter(torch.zeros(V, dtype=DTYPE))  # alpha = softmax(w_H)
            rows, cols = torch.tril_indices(n, n, -1)
            self.register_buffer("_tril_rows", rows, persistent=False)
            self.register_buffer("_tril_cols", cols, persistent=False)

    # --- DynamicsModel ---------------------------------------------------------------------------

    def config(self) -> dict[str, Any]:
        """The resolved model config (``build(task, n_joints, config())`` rebuilds this model)."""
        return copy.deepcopy(self.cfg)

    def H_factors(self, phi_H: torch.Tensor) -> torch.Tensor:
        """Convex variant: the V matrices ``H_v = L_v L_v^T`` (B, V, n, n)."""
        n, V = self.n_joints, self.cfg["V"]
        h = self.h_base.last_hidden(phi_H)
        B = h.shape[0]
        L = torch.zeros(B, V, n, n, dtype=h.dtype)
        L[:, :, self._tril_rows, self._tril_cols] = self.h_base.out(h).view(B, V, -1)
        idx = torch.arange(n)
        L[:, :, idx, idx] = softplus(self.h_diag(h)).view(B, V, n) + self.cfg["diag_min"]
        return L @ L.transpose(-1, -2)

    def components(self, q: torch.Tensor, qd: torch.Tensor) -> Components:
        n, B = self.n_joints, q.shape[0]
        phi = feat.torch_features(self.features, q, qd)
        if self.variant == "convex":
            alpha = torch.softmax(self.w_H, dim=0)
            H = torch.einsum("v,bvij->bij", alpha, self.H_factors(phi["H"]))
        else:
            H = self.nets["H"](phi["H"]).view(B, n, n)
        C = self.nets["C"](phi["C"]).view(B, n, n)
        c = (C @ qd.unsqueeze(-1)).squeeze(-1)
        return Components(H=H, c=c, G=self.nets["G"](phi["G"]), F=self.nets["F"](phi["F"]), C=C)

    def control_model(self) -> "LINNControlModel":
        """A NumPy snapshot (weights copied now; later changes to this module do not reach it)."""
        return LINNControlModel(self)

    # --- exact least squares (linear variant) ----------------------------------------------------

    @property
    def linear_in_weights(self) -> bool:
        """True when tau_hat is linear in all trainable weights (the linear variant)."""
        return self.variant == "linear"

    def regressor(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> torch.Tensor:
        """Linear variant: ``Phi`` (B, p) with ``tau_hat[:, a] = Phi @ theta[:, a]``.

        Columns: ``phi_H,k qdd_b`` (k-major), ``phi_C,k qd_b``, ``phi_G,k``, ``phi_F,k``, each basis
        with its constant 1 last; ``theta[:, a]`` stacks ``W_H[a].ravel(), W_C[a].ravel(), W_G[a],
        W_F[a]`` (the index form of :class:`AdaptiveControlModel`).
        """
        phi = {p: _with_one(v) for p, v in feat.torch_features(self.features, q, qd).items()}
        B = q.shape[0]
        return torch.cat([(phi["H"].unsqueeze(-1) * qdd.unsqueeze(-2)).reshape(B, -1),
                          (phi["C"].unsqueeze(-1) * qd.unsqueeze(-2)).reshape(B, -1), phi["G"], phi["F"]], dim=-1)

    @torch.no_grad()
    def fit_least_squares(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor, tau: torch.Tensor) -> float:
        """Set the weights to the minimiser of eq. (9) on these samples; return the MSE it reaches.

        The minimiser is exact up to round-off (SVD least squares on column-scaled regressors); when
        features are collinear (the augmented set repeats terms) it is the minimum-norm one.

        Raises:
            UsageError: for a variant that is not linear in its weights.
        """
        if not self.linear_in_weights:
            raise UsageError(f"least squares needs a model linear in its weights; variant is {self.variant!r} "
                             "(use train.solver = 'adam')")
        Phi = self.regressor(q, qd, qdd).numpy()
        scale = np.linalg.norm(Phi, axis=0)
        scale[scale == 0] = 1.0
        theta, *_ = np.linalg.lstsq(Phi / scale, tau.numpy(), rcond=None)
        theta = theta / scale[:, None]  # (p, n)
        n = self.n_joints
        d = {p: self.nets[p].out.in_features + 1 for p in feat.PARTS}
        sizes = [d["H"] * n, d["C"] * n, d["G"], d["F"]]
        blocks = np.split(theta, np.cumsum(sizes)[:-1], axis=0)
        for part, block in zip(("H", "C"), blocks[:2]):
            W = block.reshape(d[part], n, n).transpose(2, 0, 1)  # theta[k*n+b, a] -> W[a, k, b]
            self._set_out(part, W.transpose(0, 2, 1).reshape(n * n, d[part]))  # row a*n+b, column k
        for part, block in zip(("G", "F"), blocks[2:]):
            self._set_out(part, block.T)  # (n, d)
        return float(np.mean((Phi @ theta - tau.numpy()) ** 2))

    def _set_out(self, part: str, full: np.ndarray) -> None:
        out = self.nets[part].out
        t = torch.as_tensor(full, dtype=DTYPE)
        out.weight.copy_(t[:, :-1])
        out.bias.copy_(t[:, -1])


def _with_one(x: torch.Tensor) -> torch.Tensor:
    return torch.cat([x, torch.ones_like(x[..., :1])], dim=-1)


class LINNControlModel(AdaptiveControlModel):
    """NumPy snapshot of a :class:`LINN`: last-layer bases and weights in the index form of base.py.

    ``basis(q, qd)`` returns ``{"H", "C", "G", "F"}`` 1-D bases (each ending with the constant 1), or
    for the convex variant ``"H_v"`` (V, n, n) in place of ``"H"``. ``weights`` holds ``"H"`` (n, d_H, n)
    or ``"w_H"`` (V,), ``"C"`` (n, d_C, n), ``"G"`` (n, d_G), ``"F"`` (n, d_F). No torch in the per-step
    path.
    """

    def __init__(self, model: LINN):
        n = model.n_joints
        self.features = model.features
        self.variant = model.variant
        self._hidden: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
        self._act = {p: model.nets[p].activation for p in model.nets}
        weights: dict[str, np.ndarray] = {}
        for part, net in model.nets.items():
            layers, out = net.export()
            self._hidden[part] = layers
            if part in ("H", "C"):
                weights[part] = out.reshape(n, n, -1).transpose(0, 2, 1).copy()  # [a*n+b, k] -> [a, k, b]
            else:
                weights[part] = out
        if self.variant == "convex":
            self._base, base_out = model.h_base.export()
            self._off = (base_out[:, :-1], base_out[:, -1])
            self._diag = (model.h_diag.weight.detach().numpy().copy(), model.h_diag.bias.detach().numpy().copy())
            self._V, self._diag_min = model.cfg["V"], model.cfg["diag_min"]
            self._tril = np.tril_indices(n, -1)
            weights["w_H"] = model.w_H.detach().numpy().copy()
        super().__init__(weights, convex=self.variant == "convex")

    def _last_hidden(self, part: str, x: np.ndarray) -> np.ndarray:
        tanh = self._act[part] == "tanh"
        for W, b in self._hidden[part]:
            z = W @ x + b
            x = np.tanh(z) if tanh else np.where(z > 0, z, LEAKY_SLOPE * z)
        return x

    def basis(self, q: np.ndarray, qd: np.ndarray) -> dict[str, np.ndarray]:
        phi = feat.numpy_features(self.features, q, qd)
        out = {p: np.concatenate((self._last_hidden(p, phi[p]) if self._hidden[p] else phi[p], _ONE))
               for p in self._hidden}
        if self.convex:
            out["H_v"] = self.H_factors(phi["H"])
        return out

    def basis_kernel(self, out: dict[str, np.ndarray]):
        """A function ``kernel(q, qd)`` writing :meth:`basis` into preallocated buffers, no allocation.

        Args:
            out: part → 1-D buffer of the basis' length (features or last hidden layer, then the
                constant 1), possibly a view into a larger array; for the convex variant also
                ``"H_v"`` (V, n, n). The constant 1 is written here, once.
        """
        d = feat.dims(self.features, self.n_joints)
        inputs = {p: (out[p] if not self._hidden[p] else np.empty(d[p])) for p in self._hidden}
        if self.convex:
            inputs["H"] = np.empty(d["H"])
        inputs["_trig"] = np.empty(5)  # scratch of the dictionary features
        for p in self._hidden:
            out[p][-1] = 1.0
        layers = []  # (W, b, x, z, tanh, last output or None)
        stacked = self._stacked_layers(inputs, out)
        for p, hidden in ({} if stacked else self._hidden).items():
            x = inputs[p]
            for i, (W, b) in enumerate(hidden):
                z = out[p][:-1] if i == len(hidden) - 1 else np.empty(W.shape[0])
                layers.append((W, b, x, z, self._act[p] == "tanh", np.empty(W.shape[0])))
                x = z
        features, q_qd = self.features, inputs
        if self.convex:
            H_v = out["H_v"]
            n, V = self.n_joints, self._V
            base = []
            h = inputs["H"]
            for W, b in self._base:
                z = np.empty(W.shape[0])
                base.append((W, b, h, z, np.empty(W.shape[0])))
                h = z
            L = np.zeros((V, n, n))
            off = np.empty(self._off[0].shape[0])
            diag = np.empty(self._diag[0].shape[0])
            tril, idx = self._tril, np.arange(n)
            Lt = L.transpose(0, 2, 1)

        def kernel(q: np.ndarray, qd: np.ndarray) -> None:
            feat.numpy_features_into(features, q, qd, q_qd)
            if stacked:
                stacked()
            for W, b, x, z, tanh, tmp in layers:
                np.dot(W, x, out=z)
                z += b
                if tanh:
                    np.tanh(z, out=z)
                else:  # leaky ReLU: max(z, slope z) == where(z > 0, z, slope z) for a slope below 1
                    np.multiply(z, LEAKY_SLOPE, out=tmp)
                    np.maximum(z, tmp, out=z)
            if self.convex:
                for W, b, x, z, tmp in base:
                    np.dot(W, x, out=z)
                    z += b
                    np.multiply(z, LEAKY_SLOPE, out=tmp)
                    np.maximum(z, tmp, out=z)
                np.dot(self._off[0], h, out=off)
                np.add(off, self._off[1], out=off)
                L[:, tril[0], tril[1]] = off.reshape(V, -1)
                np.dot(self._diag[0], h, out=diag)
                np.add(diag, self._diag[1], out=diag)
                L[:, idx, idx] = (_np_softplus(diag) + self._diag_min).reshape(V, n)
                np.matmul(L, Lt, out=H_v)

        return kernel

    def _stacked_layers(self, inputs: dict[str, np.ndarray], out: dict[str, np.ndarray]):
        """The hidden layers of all four sub-networks as stacked products, when they have the same
        widths and activation (the mlp variant): one ``matmul`` over the stack per layer after the
        first, one bias add and one activation, instead of one of each per sub-network. The first
        layer (inputs of different sizes) is one ``dot`` per sub-network into the stack. Returns a
        function writing every last hidden layer into ``out[part][:-1]``, or None.
        """
        parts = list(self._hidden)
        shapes = {tuple(W.shape[0] for W, _ in self._hidden[p]) for p in parts}
        acts = {self._act[p] for p in parts}
        if self.convex or len(shapes) != 1 or len(acts) != 1 or not next(iter(shapes)):
            return None
        widths, tanh = next(iter(shapes)), acts.pop() == "tanh"
        m = len(parts)
        first = [(self._hidden[p][0][0], inputs[p]) for p in parts]
        Z = [np.empty((m, w, 1)) for w in widths]
        heads = [Z[0][i, :, 0] for i in range(m)]
        B = [np.stack([self._hidden[p][i][1] for p in parts])[:, :, None] for i in range(len(widths))]
        Ws = [None] + [np.stack([self._hidden[p][i][0] for p in parts]) for i in range(1, len(widths))]
        tmp = [np.empty_like(z) for z in Z]
        last = [(Z[-1][i, :, 0], out[p][:-1]) for i, p in enumerate(parts)]
        layers = list(zip(Ws, B, Z, tmp))

        def run() -> None:
            for (W, x), z in zip(first, heads):
                np.dot(W, x, out=z)
            x = None
            for W, b, z, t in layers:
                if W is not None:
                    np.matmul(W, x, out=z)
                z += b
                if tanh:
                    np.tanh(z, out=z)
                else:  # leaky ReLU as below
                    np.multiply(z, LEAKY_SLOPE, out=t)
                    np.maximum(z, t, out=z)
                x = z
            for src, dst in last:
                dst[...] = src

        return run

    def forward_unchecked(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eq. (10) at one state on preallocated bases (the arithmetic of :meth:`forward`, untested H)."""
        fast = self.__dict__.get("_forward_buffers")
        if fast is None:
            d = feat.dims(self.features, self.n_joints)
            out = {p: np.empty((layers[-1][0].shape[0] if layers else d[p]) + 1) for p, layers in self._hidden.items()}
            if self.convex:
                out["H_v"] = np.empty((self._V, self.n_joints, self.n_joints))
            fast = self._forward_buffers = (self.basis_kernel(out), out)
        kernel, basis = fast
        kernel(q, qd)
        H, C, G, F = self.matrices(basis)
        return np.linalg.solve(H, tau - C @ qd - G - F), H

    def basis_batch(self, q: np.ndarray, qd: np.ndarray) -> dict[str, np.ndarray]:
        """:meth:`basis` at a batch of states (B, n), vectorised."""
        phi = feat.numpy_features_batch(self.features, q, qd)
        ones = np.ones((len(q), 1))
        out = {}
        for p, layers in self._hidden.items():
            x = phi[p]
            tanh = self._act[p] == "tanh"
            for W, b in layers:
                z = x @ W.T + b
                x = np.tanh(z) if tanh else np.where(z > 0, z, LEAKY_SLOPE * z)
            out[p] = np.concatenate((x, ones), axis=1)
        if self.convex:
            out["H_v"] = self.H_factors_batch(phi["H"])
        return out

    def H_factors_batch(self, phi_H: np.ndarray) -> np.ndarray:
        """Convex variant: :meth:`H_factors` at a batch of states (B, V, n, n)."""
        n, V, B = self.n_joints, self._V, len(phi_H)
        h = phi_H
        for W, b in self._base:
            z = h @ W.T + b
            h = np.where(z > 0, z, LEAKY_SLOPE * z)
        L = np.zeros((B, V, n, n))
        L[:, :, self._tril[0], self._tril[1]] = (h @ self._off[0].T + self._off[1]).reshape(B, V, -1)
        idx = np.arange(n)
        L[:, :, idx, idx] = (_np_softplus(h @ self._diag[0].T + self._diag[1]) + self._diag_min).reshape(B, V, n)
        return L @ L.transpose(0, 1, 3, 2)

    def H_factors(self, phi_H: np.ndarray) -> np.ndarray:
        """Convex variant: the frozen ``H_v = L_v L_v^T`` at one state (V, n, n)."""
        n, V = self.n_joints, self._V
        h = phi_H
        for W, b in self._base:
            z = W @ h + b
            h = np.where(z > 0, z, LEAKY_SLOPE * z)
        L = np.zeros((V, n, n))
        L[:, self._tril[0], self._tril[1]] = (self._off[0] @ h + self._off[1]).reshape(V, -1)
        idx = np.arange(n)
        L[:, idx, idx] = (_np_softplus(self._diag[0] @ h + self._diag[1]) + self._diag_min).reshape(V, n)
        return L @ L.transpose(0, 2, 1)
