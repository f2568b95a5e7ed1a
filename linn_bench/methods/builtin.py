"""The ten built-in methods, declared through the same protocol a plugin uses."""

from __future__ import annotations

import baselines.delan
import baselines.lnn
import tasks
from linn_bench.control import slotine_li
from linn_bench.control.plant import MujocoPlantModel
from linn_bench.control.smc import SlidingModeController
from linn_bench.methods.protocol import Controller, ControllerContext, Method
from linn_bench.models import linn


def sliding_mode(context: ControllerContext) -> Controller:
    """Eq. (15) around the method's control model (none: the PD lower bound ``K_v s``)."""
    control = context.config["control"]
    return SlidingModeController(control, context.control_model, context.period)


def oracle(context: ControllerContext) -> Controller:
    """Eq. (15) with ``p`` from MuJoCo's true mass matrix, bias and friction, perturbations included."""
    env = tasks.load(context.task, "track", perturbation=tasks.PlantPerturbation(**context.config["plant"]))
    return SlidingModeController(context.config["control"], MujocoPlantModel(env.physics.model.ptr), context.period)


def slotine_li_controller(context: ControllerContext) -> Controller:
    """Slotine & Li's adaptive law with the exact regressor, from a scaled-mass guess of the parameters."""
    control = context.config["control"]
    return slotine_li.build(context.task, control, context.period, mass_scale=control["guess_mass_scale"])


BUILTIN: tuple[Method, ...] = (
    Method("linn", "LINN, linear sub-networks on eq. (21) features, online adaptive SMC (E1)",
           linn.build, adaptive=True, hyperparams="linn"),
    Method("linn-mlp", "LINN, 4x64 tanh sub-networks, online adaptive SMC (E2)",
           linn.build, adaptive=True, hyperparams="linn-mlp"),
    Method("linn-aug", "LINN, linear on augmented features, online adaptive SMC (E3)",
           linn.build, adaptive=True, hyperparams="linn-aug"),
    Method("linn-convex", "LINN, convex combination of V = 4 positive definite H, update law (19) (E4)",
           linn.build, adaptive=True, hyperparams="linn-convex"),
    Method("linn-offline", "the linn model in the same SMC without online fine-tuning",
           linn.build, trained_as="linn", adaptive=False, hyperparams="linn-offline"),
    Method("lnn", "Lagrangian Neural Network (Cranmer et al. 2020), offline, in the same SMC",
           baselines.lnn.build, hyperparams="lnn"),
    Method("delan", "Deep Lagrangian Network (Lutter et al. 2019), offline, in the same SMC",
           baselines.delan.build, hyperparams="delan"),
    Method("slotine-li", "Slotine & Li (1987) adaptive control, exact regressor, parameters from a x0.8 mass guess",
           build_controller=slotine_li_controller, adaptive=True, hyperparams="slotine-li", seed_independent=True),
    Method("oracle", "SMC with p from MuJoCo's true M, bias and friction (upper bound)",
           build_controller=oracle, hyperparams="oracle", seed_independent=True),
    Method("pd", "SMC feedback K_v s with no model (lower bound)", hyperparams="pd", seed_independent=True),
)
