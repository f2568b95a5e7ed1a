"""The registry of methods: every controller / dynamics model a run can use.

A plain dict, in the style of rl-baselines3-zoo; per-method default hyperparameters live apart from
code, in ``linn_bench/hyperparams/<method>.toml``, one table per task.
"""

from __future__ import annotations

import dataclasses
import importlib

from linn_bench.core.errors import UsageError


@dataclasses.dataclass(frozen=True)
class Method:
    """One entry of the registry.

    Attributes:
        name: the name used on the command line.
        description: one line for ``linn-bench list``.
        model: ``"module:function"`` building the :class:`~linn_bench.models.base.DynamicsModel`
            (called as ``function(task, n_joints, model_config)``), or None for a method without a
            learned model.
        trained_as: the method whose trained model this one uses (``linn-offline`` uses ``linn``'s).
        adaptive: whether the controller adapts the last-layer weights online by default.
        hyperparams: name of the TOML file holding the defaults.
        seed_independent: True when a run does not depend on the seed (no learned model, no random
            draw): the leaderboard shows one value for it, not a spread over seeds.
    """

    name: str
    description: str
    model: str | None
    trained_as: str | None = None
    adaptive: bool = False
    hyperparams: str | None = None
    seed_independent: bool = False

    @property
    def learned(self) -> bool:
        """True when the method needs a trained model."""
        return self.model is not None

    @property
    def model_method(self) -> str:
        """The method name under which the model is trained and cached."""
        return self.trained_as or self.name

    def build_model(self, task: str, n_joints: int, model_config: dict):
        """Build an untrained model of this method."""
        if self.model is None:
            raise ValueError(f"method {self.name!r} has no learned model")
        module_name, func = self.model.split(":")
        return getattr(importlib.import_module(module_name), func)(task, n_joints, model_config)


METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method("linn", "LINN, linear sub-networks on eq. (21) features, online adaptive SMC (E1)",
               "linn_bench.models.linn:build", adaptive=True, hyperparams="linn"),
        Method("linn-mlp", "LINN, 4x64 tanh sub-networks, online adaptive SMC (E2)",
               "linn_bench.models.linn:build", adaptive=True, hyperparams="linn-mlp"),
        Method("linn-aug", "LINN, linear on augmented features, online adaptive SMC (E3)",
               "linn_bench.models.linn:build", adaptive=True, hyperparams="linn-aug"),
        Method("linn-convex", "LINN, convex combination of V = 4 positive definite H, update law (19) (E4)",
               "linn_bench.models.linn:build", adaptive=True, hyperparams="linn-convex"),
        Method("linn-offline", "the linn model in the same SMC without online fine-tuning",
               "linn_bench.models.linn:build", trained_as="linn", adaptive=False, hyperparams="linn-offline"),
        Method("lnn", "Lagrangian Neural Network (Cranmer et al. 2020), offline, in the same SMC",
               "baselines.lnn:build", hyperparams="lnn"),
        Method("delan", "Deep Lagrangian Network (Lutter et al. 2019), offline, in the same SMC",
               "baselines.delan:build", hyperparams="delan"),
        Method("slotine-li", "Slotine & Li (1987) adaptive control, exact regressor, parameters from a x0.8 mass guess",
               None, adaptive=True, hyperparams="slotine-li", seed_independent=True),
        Method("oracle", "SMC with p from MuJoCo's true M, bias and friction (upper bound)", None,
               hyperparams="oracle", seed_independent=True),
        Method("pd", "SMC feedback K_v s with no model (lower bound)", None, hyperparams="pd",
               seed_independent=True),
    )
}


def get_method(name: str) -> Method:
    """Look a method up by name.

    Raises:
        UsageError: naming the valid methods.
    """
    try:
        return METHODS[name]
    except KeyError:
        raise UsageError(f"unknown method {name!r}; choose from: {', '.join(METHODS)}") from None


def dynamics_methods() -> list[str]:
    """Methods that train a model of their own (what ``train`` and ``identify`` accept)."""
    return [m.name for m in METHODS.values() if m.learned and m.trained_as is None]
