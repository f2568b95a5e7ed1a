"""What a method is: the small protocol every method implements, the built-in ones and plugins alike.

A method is a :class:`Method` object. It says what it is in one of two ways:

* **a dynamics model**: ``build_model(task, n_joints, model_config)`` returns an untrained
  :class:`linn_bench.models.base.DynamicsModel` (a ``torch.nn.Module`` giving ``H``, ``C q̇``, ``G`` and
  friction, or overriding ``inverse_dynamics``). The suite trains it offline on the arm's logged data,
  caches it, and runs its :meth:`~linn_bench.models.base.DynamicsModel.control_model` in the
  sliding-mode controller of eq. (15). When that control model is an
  :class:`~linn_bench.models.base.AdaptiveControlModel` (an adaptive last layer with its features),
  ``adaptive = True`` turns the online update law (18)/(19) on.
* **a controller of its own**: ``build_controller(context)`` returns an object with the
  :class:`Controller` interface (``dt``, ``Lambda``, ``compute``, ``adapt``); it may also use the
  trained model of ``build_model``, handed over in the :class:`ControllerContext`.

Defaults (model, train and control sections, one table per arm) live in a TOML file named by
``hyperparams``: a bare name is a file of ``linn_bench/hyperparams/``; a path is a plugin's own file.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

from linn_bench.core.errors import UsageError
from linn_bench.models.base import ControlModel, DynamicsModel

if TYPE_CHECKING:
    import numpy as np

    from linn_bench.control.smc import StepInfo

#: ``(task, n_joints, model_config) -> DynamicsModel``: an untrained model. ``task`` is the arm's (or
#: the external dataset's) name, recorded with the model; ``model_config`` the resolved ``model`` section.
ModelBuilder = Callable[[str, int, dict], DynamicsModel]


@runtime_checkable
class Controller(Protocol):
    """The interface the closed loop (:func:`linn_bench.sim.runner.run_tracking`) drives every step.

    Attributes:
        dt: the control period it integrates its update law at (s); must equal ``control.period``.
        Lambda: the sliding-surface gains (n,), for the Lyapunov probe.
        adaptive: whether :meth:`adapt` changes anything.
        model: the :class:`~linn_bench.models.base.ControlModel` whose predictions the identification
            metrics score (None: no model to score).
    """

    dt: float
    Lambda: Any
    adaptive: bool

    def compute(self, q: "np.ndarray", qd: "np.ndarray", q_ref: "np.ndarray", qd_ref: "np.ndarray",
                qdd_ref: "np.ndarray") -> "StepInfo":
        """The torque to apply at this state, with the tracking error, surface and model terms."""

    def adapt(self) -> None:
        """Advance the online update law one control period (after :meth:`compute`)."""


@dataclasses.dataclass(frozen=True)
class ControllerContext:
    """What a method's ``build_controller`` gets.

    Attributes:
        task: the arm's name.
        config: the run's resolved configuration (read it, do not change it).
        model: the trained (or warm-started) torch model of ``build_model``, or None.
        control_model: that model's NumPy control model, or None.
    """

    task: str
    config: Mapping[str, Any]
    model: DynamicsModel | None = None
    control_model: ControlModel | None = None

    @property
    def period(self) -> float:
        """The control period (s)."""
        return float(self.config["control"]["period"])


#: ``(context) -> Controller``.
ControllerBuilder = Callable[[ControllerContext], Controller]


@dataclasses.dataclass(frozen=True)
class Method:
    """One method of the benchmark.

    Attributes:
        name: its name on the command line and in the results tree (letters, digits, ``._-``).
        description: one line for ``linn-bench list``.
        build_model: builds its untrained dynamics model (see :data:`ModelBuilder`), or None for a
            method without a learned model.
        build_controller: builds its controller (see :data:`ControllerBuilder`); None: the
            sliding-mode controller of eq. (15) around the model's control model (no model: PD).
        trained_as: the method whose trained model this one uses (``linn-offline`` uses ``linn``'s).
        adaptive: whether the controller adapts the model's last-layer weights online by default.
        hyperparams: the TOML file of its defaults: a name in ``linn_bench/hyperparams/`` or a path.
        seed_independent: True when a run does not depend on the seed (no learned model, no random
            draw): the leaderboard shows one value for it, not a spread over seeds.
        source: where it came from (``built-in``, ``entry point <dist>``, ``module:attr``); set by
            the registry.
        ref: what finds it again in another process (its name, or ``module:attribute``); set by the
            registry.
    """

    name: str
    description: str
    build_model: ModelBuilder | None = None
    build_controller: ControllerBuilder | None = None
    trained_as: str | None = None
    adaptive: bool = False
    hyperparams: str | os.PathLike | None = None
    seed_independent: bool = False
    source: str = "built-in"
    ref: str | None = None

    @property
    def learned(self) -> bool:
        """True when the method needs a trained model."""
        return self.build_model is not None

    @property
    def model_method(self) -> str:
        """The method name under which the model is trained and cached."""
        return self.trained_as or self.name

    @property
    def hyperparams_path(self) -> Path | None:
        """The plugin's own TOML file when ``hyperparams`` is a path, else None."""
        if isinstance(self.hyperparams, os.PathLike) or (isinstance(self.hyperparams, str)
                                                          and self.hyperparams.endswith(".toml")):
            return Path(self.hyperparams)
        return None

    def make_model(self, task: str, n_joints: int, model_config: dict) -> DynamicsModel:
        """Build an untrained model of this method, checking that the builder returned one.

        Raises:
            ValueError: for a method without a learned model.
            UsageError: naming the method and where it came from, when its builder returns something
                that is not a :class:`~linn_bench.models.base.DynamicsModel`.
        """
        if self.build_model is None:
            raise ValueError(f"method {self.name!r} has no learned model")
        model = self.build_model(task, n_joints, model_config)
        if not isinstance(model, DynamicsModel):
            raise UsageError(f"method {self.name!r} ({self.source}): build_model returned "
                             f"{type(model).__name__}, not a linn_bench.models.base.DynamicsModel")
        return model

    def make_controller(self, context: ControllerContext) -> Controller:
        """Build this method's own controller, checking its interface.

        Raises:
            UsageError: naming the method when ``build_controller`` returns an object without the
                :class:`Controller` interface.
        """
        if self.build_controller is None:
            raise ValueError(f"method {self.name!r} has no controller of its own")
        controller = self.build_controller(context)
        missing = [a for a in ("dt", "Lambda", "compute", "adapt") if not hasattr(controller, a)]
        if missing:
            raise UsageError(f"method {self.name!r} ({self.source}): build_controller returned "
                             f"{type(controller).__name__}, which lacks {', '.join(missing)} (see linn_bench.methods.protocol.Controller)")
        return controller
