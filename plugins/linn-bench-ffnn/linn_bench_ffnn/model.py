"""The FF-NN model: ``tau_hat = f(q, qd, qdd)``, a multilayer perceptron on standardised inputs.

Two faces, as every linn-bench model has: :class:`FFNN`, a ``torch.nn.Module`` the suite trains
offline on the MSE of the torque, and :class:`FFNNControlModel`, a NumPy snapshot that the control
loop calls once per step. Both compute the inverse dynamics and its Jacobian with respect to
``qdd`` (the learned inertia ``H_hat = df/dqdd``) in closed form, layer by layer.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import nn

from linn_bench.core.errors import UsageError
from linn_bench.models.base import Components, ControlModel, DynamicsModel, SingularModelError

#: The model options and their defaults.
DEFAULTS: dict[str, Any] = {"hidden": [64, 64], "activation": "tanh"}
ACTIVATIONS = ("tanh",)


def build(task: str, n_joints: int, model_config: dict) -> "FFNN":
    """The plugin's model builder (the ``build_model`` of its :class:`~linn_bench.methods.Method`).

    Raises:
        UsageError: naming an unknown option or a bad value.
    """
    unknown = sorted(set(model_config) - set(DEFAULTS))
    if unknown:
        raise UsageError(f"unknown model option(s) {', '.join(unknown)} for ffnn; allowed: {', '.join(DEFAULTS)}")
    cfg = {**DEFAULTS, **model_config}
    hidden = cfg["hidden"]
    if not (isinstance(hidden, list) and hidden and all(isinstance(h, int) and h >= 1 for h in hidden)):
        raise UsageError(f"model.hidden must be a non-empty list of positive integers, got {hidden!r}")
    if cfg["activation"] not in ACTIVATIONS:
        raise UsageError(f"model.activation must be one of: {', '.join(ACTIVATIONS)}; got {cfg['activation']!r}")
    return FFNN(task, n_joints, list(hidden), cfg["activation"])


class FFNN(DynamicsModel):
    """A black-box network ``(q, qd, qdd) -> tau``, inputs and output standardised on the training data.

    Args:
        task: the arm (recorded with the model).
        n_joints: degrees of freedom.
        hidden: widths of the hidden tanh layers.
        activation: ``"tanh"``.
    """

    method = "ffnn"

    def __init__(self, task: str, n_joints: int, hidden: list[int], activation: str = "tanh"):
        super().__init__()
        self.task, self.n_joints = task, int(n_joints)
        self._cfg = {"hidden": list(hidden), "activation": activation}
        n = self.n_joints
        widths = [3 * n, *hidden, n]
        self.layers = nn.ModuleList(nn.Linear(a, b, dtype=torch.float64) for a, b in zip(widths[:-1], widths[1:]))
        self.register_buffer("x_mean", torch.zeros(3 * n, dtype=torch.float64))
        self.register_buffer("x_std", torch.ones(3 * n, dtype=torch.float64))
        self.register_buffer("tau_mean", torch.zeros(n, dtype=torch.float64))
        self.register_buffer("tau_std", torch.ones(n, dtype=torch.float64))

    def prepare(self, train: Any) -> None:
        """Standardise inputs and torque with the training part's means and deviations."""
        x = np.concatenate([train.q, train.qd, train.qdd], axis=1)
        self.x_mean.copy_(torch.as_tensor(x.mean(axis=0)))
        self.x_std.copy_(torch.as_tensor(np.maximum(x.std(axis=0), 1e-6)))
        self.tau_mean.copy_(torch.as_tensor(train.tau.mean(axis=0)))
        self.tau_std.copy_(torch.as_tensor(np.maximum(train.tau.std(axis=0), 1e-6)))

    def _net(self, x: torch.Tensor) -> torch.Tensor:
        h = (x - self.x_mean) / self.x_std
        for layer in self.layers[:-1]:
            h = torch.tanh(layer(h))
        return self.layers[-1](h) * self.tau_std + self.tau_mean

    def inverse_dynamics(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor) -> torch.Tensor:
        """``f(q, qd, qdd)`` (B, n)."""
        return self._net(torch.cat([q, qd, qdd], dim=-1))

    def training_loss(self, q: torch.Tensor, qd: torch.Tensor, qdd: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """MSE of the standardised torque (every joint weighs the same, whatever its torque scale)."""
        return torch.mean(((self.inverse_dynamics(q, qd, qdd) - tau) / self.tau_std) ** 2)

    def components(self, q: torch.Tensor, qd: torch.Tensor) -> Components:
        """``H = df/dqdd`` at ``qdd = 0`` and the rest ``f(q, qd, 0)`` (as G: a black box has no C, G split)."""
        n = self.n_joints
        x = torch.cat([q, qd, torch.zeros_like(q)], dim=-1)
        h = (x - self.x_mean) / self.x_std
        J = torch.zeros(q.shape[0], 3 * n, n, dtype=q.dtype)
        J[:, 2 * n:, :] = torch.diag(1.0 / self.x_std[2 * n:])
        for layer in self.layers[:-1]:
            h = torch.tanh(layer(h))
            J = (1.0 - h ** 2).unsqueeze(-1) * (layer.weight @ J)
        out = self.layers[-1](h) * self.tau_std + self.tau_mean
        H = self.tau_std[:, None] * (self.layers[-1].weight @ J)
        zero = torch.zeros_like(out)
        return Components(H=H, c=zero, G=out, F=zero)

    def config(self) -> dict[str, Any]:
        return dict(self._cfg)

    def control_model(self) -> "FFNNControlModel":
        """A NumPy snapshot of the current weights and standardisation."""
        with torch.no_grad():
            return FFNNControlModel(
                [(layer.weight.numpy().copy(), layer.bias.numpy().copy()) for layer in self.layers],
                self.x_mean.numpy().copy(), self.x_std.numpy().copy(), self.tau_mean.numpy().copy(),
                self.tau_std.numpy().copy())


class FFNNControlModel(ControlModel):
    """The network at one state (or a batch), in NumPy: the controller's ``p_hat`` and ``H_hat``."""

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray]], x_mean: np.ndarray, x_std: np.ndarray,
                 tau_mean: np.ndarray, tau_std: np.ndarray):
        self.layers, self.x_mean, self.x_std = layers, x_mean, x_std
        self.tau_mean, self.tau_std = tau_mean, tau_std
        self.n_joints = n = len(tau_mean)
        self._dx = np.zeros((3 * n, n))
        self._dx[2 * n:] = np.diag(1.0 / x_std[2 * n:])

    def _value(self, x: np.ndarray) -> np.ndarray:
        h = (x - self.x_mean) / self.x_std
        for W, b in self.layers[:-1]:
            h = np.tanh(h @ W.T + b)
        W, b = self.layers[-1]
        return (h @ W.T + b) * self.tau_std + self.tau_mean

    def _value_and_H(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``f`` and ``df/dqdd`` at a batch of inputs (B, 3n): (B, n) and (B, n, n)."""
        h = (x - self.x_mean) / self.x_std
        J = np.broadcast_to(self._dx, (x.shape[0], *self._dx.shape))
        for W, b in self.layers[:-1]:
            h = np.tanh(h @ W.T + b)
            J = (1.0 - h ** 2)[..., None] * np.einsum("oi,bin->bon", W, J)
        W, b = self.layers[-1]
        return (h @ W.T + b) * self.tau_std + self.tau_mean, self.tau_std[:, None] * np.einsum("oi,bin->bon", W, J)

    def torque(self, q: np.ndarray, qd: np.ndarray, a: np.ndarray, v: np.ndarray) -> np.ndarray:
        """``f(q, qd, a)``: the velocity terms at the measured ``qd`` (a black box has no C to apply to ``v``)."""
        return self._value(np.concatenate([q, qd, a]))

    def mass_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """``H_hat = df/dqdd`` at ``qdd = 0``."""
        return self._value_and_H(np.concatenate([q, qd, np.zeros(self.n_joints)])[None])[1][0]

    def forward_batch(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
                      theta: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
        """``H_hat^-1 (tau - f(q, qd, 0))`` at a batch of states; rows that cannot be solved are NaN."""
        if theta is not None:
            raise TypeError("FFNNControlModel has no adaptive weights")
        q, qd, tau = (np.atleast_2d(np.asarray(a, dtype=float)) for a in (q, qd, tau))
        rest, H = self._value_and_H(np.concatenate([q, qd, np.zeros_like(q)], axis=1))
        out = np.full(q.shape, np.nan)
        ok = np.isfinite(H).all(axis=(1, 2)) & (np.abs(np.linalg.det(H)) > 0)
        if ok.any():
            try:
                out[ok] = np.linalg.solve(H[ok], (tau - rest)[ok][..., None])[..., 0]
            except np.linalg.LinAlgError as err:
                raise SingularModelError(str(err)) from err
        return out, H
