"""Adam and AdamW for the trainer, the same updates as ``torch.optim.Adam`` / ``AdamW`` bit for bit,
without ``torch.optim``.

Why: every ``torch.optim`` optimizer imports ``torch._dynamo`` on its first use (``add_param_group``
and ``step`` are wrapped by ``torch._disable_dynamo`` / ``_use_grad_for_differentiable``), about 800
modules: 1.6 s of CPU time in a fresh process, and several seconds of wall time on a loaded machine,
inside every training's ``timing.train_cpu_s`` (for a 7-joint linn-mlp, DeLaN or LNN fit that was
20-30 % of it). This module does the same arithmetic with plain tensor ops:

* ``fused = False`` — torch's single-tensor path (its CPU default: no foreach kernels on CPU), op for
  op: the step count in a float32 scalar tensor read back as a number, bias corrections in Python
  floats, ``exp_avg.lerp_``, ``exp_avg_sq.mul_().addcmul_()``, ``(sqrt(v) / sqrt(bc2)).add_(eps)``,
  ``param.addcdiv_``; L2 weight decay added to the gradient (Adam) or the decoupled
  ``param.mul_(1 − lr·wd)`` (AdamW).
* ``fused = True`` — torch's fused kernels themselves (``torch._fused_adam_`` / ``_fused_adamw_``),
  called as ``torch.optim`` calls them.

``tests/test_training_cost.py`` checks the weights after many steps against ``torch.optim`` bit for
bit, in every combination the trainer uses.
"""

from __future__ import annotations

import torch

BETAS = (0.9, 0.999)
EPS = 1e-8


class Adam:
    """Adam (``decoupled = False``) or AdamW (``decoupled = True``) over ``params``, torch's defaults
    (betas 0.9, 0.999, eps 1e-8, no amsgrad); set :attr:`lr` between steps for a schedule."""

    def __init__(self, params: list[torch.Tensor], lr: float, weight_decay: float = 0.0,
                 decoupled: bool = False, fused: bool = False):
        self.params = [p for p in params if p.requires_grad]
        self.lr, self.weight_decay, self.decoupled, self.fused = float(lr), float(weight_decay), decoupled, fused
        step_dtype = torch.float32  # torch's: float32 for fused, the default dtype (float32) otherwise
        self._steps = [torch.zeros((), dtype=step_dtype) for _ in self.params]
        self._m = [torch.zeros_like(p, memory_format=torch.preserve_format) for p in self.params]
        self._v = [torch.zeros_like(p, memory_format=torch.preserve_format) for p in self.params]

    def zero_grad(self) -> None:
        """Drop every gradient (``set_to_none``, torch's default)."""
        for p in self.params:
            p.grad = None

    @torch.no_grad()
    def step(self) -> None:
        """One update of every parameter that has a gradient."""
        live = [i for i, p in enumerate(self.params) if p.grad is not None]
        if not live:
            return
        if self.fused:
            self._fused_step(live)
            return
        beta1, beta2 = BETAS
        lr, wd = self.lr, self.weight_decay
        for i in live:
            param, grad, exp_avg, exp_avg_sq, step_t = (self.params[i], self.params[i].grad, self._m[i],
                                                        self._v[i], self._steps[i])
            step_t += 1
            if wd != 0:
                if self.decoupled:
                    param.mul_(1 - lr * wd)
                else:
                    grad = grad.add(param, alpha=wd)
            exp_avg.lerp_(grad, 1 - beta1)
            exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
            step = step_t.item()
            bias_correction1 = 1 - beta1**step
            bias_correction2 = 1 - beta2**step
            step_size = lr / bias_correction1
            bias_correction2_sqrt = bias_correction2**0.5
            denom = (exp_avg_sq.sqrt() / bias_correction2_sqrt).add_(EPS)
            param.addcdiv_(exp_avg, denom, value=-step_size)

    def _fused_step(self, live: list[int]) -> None:
        params = [self.params[i] for i in live]
        steps = [self._steps[i] for i in live]
        torch._foreach_add_(steps, 1)
        kernel = torch._fused_adamw_ if self.decoupled else torch._fused_adam_
        kernel(params, [p.grad for p in params], [self._m[i] for i in live], [self._v[i] for i in live], [],
               steps, amsgrad=False, lr=self.lr, beta1=BETAS[0], beta2=BETAS[1], weight_decay=self.weight_decay,
               eps=EPS, maximize=False, grad_scale=None, found_inf=None)
