"""The run specification: an arm, a method, a seed and the resolved configuration, built once.

Names become objects here, at the boundary (the CLI, the Python API, a sweep worker): everything
below receives a :class:`RunSpec`. Its configuration dict and hash are exactly what
:func:`linn_bench.experiment.config.resolve` gives, so committed results, models and dataset caches
stay valid.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

import tasks
from linn_bench.core import paths
from linn_bench.experiment import config
from linn_bench.methods.protocol import Method
from linn_bench.methods.registry import get_method
from tasks.arm import Arm


def _freeze(node: Any) -> Any:
    """A read-only view of a JSON-like tree (dicts become mapping proxies, lists tuples)."""
    if isinstance(node, dict):
        return MappingProxyType({k: _freeze(v) for k, v in node.items()})
    if isinstance(node, list):
        return tuple(_freeze(v) for v in node)
    return node


@dataclasses.dataclass(frozen=True)
class RunSpec:
    """Everything that identifies one run, checked whole.

    Attributes:
        arm: the arm (:class:`tasks.arm.Arm`).
        method: the method (:class:`linn_bench.methods.protocol.Method`).
        seed: the seed of every random draw, in [0, 2^32).
        overrides: the ``--set`` overrides it was built from, as given.
        name: a name for the run's configuration folder instead of its hash, or None.
        config_json: the resolved configuration, canonical JSON (use :attr:`config` or :meth:`config_dict`).
    """

    arm: Arm
    method: Method
    seed: int
    overrides: tuple[tuple[str, Any], ...]
    name: str | None
    config_json: str

    @classmethod
    def build(cls, arm: str | Arm, method: str | Method, seed: int = 0, overrides: Mapping[str, Any] | None = None,
              duration: float | None = None, name: str | None = None) -> "RunSpec":
        """Resolve and check a run: the arm's defaults, the method's TOML, then ``overrides``.

        Args:
            arm: an arm or its name.
            method: a method, its name, or a plugin's ``package.module:attribute``.
            seed: in [0, 2^32).
            overrides: dotted keys to values, as ``--set`` gives them.
            duration: episode length in seconds (``episode.duration``), if given.
            name: a name for the run's configuration folder.

        Raises:
            UsageError: one line naming every bad key and what is allowed.
        """
        arm_obj = arm if isinstance(arm, Arm) else tasks.get_arm(arm)
        method_obj = get_method(method)
        seed = paths.check_seed(seed)
        if name is not None:
            paths.check_name(name)
        sets = dict(overrides or {})
        if duration is not None:
            sets["episode.duration"] = duration
        cfg = config.resolve(arm_obj, method_obj, sets)
        return cls(arm_obj, method_obj, seed, tuple(sets.items()), name, json.dumps(cfg, sort_keys=False))

    @classmethod
    def from_config(cls, arm: str | Arm, method: str | Method, seed: int, cfg: Mapping[str, Any],
                    name: str | None = None) -> "RunSpec":
        """The spec of a configuration that :func:`linn_bench.experiment.config.resolve` already gave
        (a stored ``result.json``'s, or one a benchmark script adjusted); it is not checked again."""
        arm_obj = arm if isinstance(arm, Arm) else tasks.get_arm(arm)
        return cls(arm_obj, get_method(method), paths.check_seed(seed), (), name, json.dumps(dict(cfg)))

    @property
    def task(self) -> str:
        """The arm's name (what the results tree and ``result.json`` call the task)."""
        return self.arm.name

    @property
    def config(self) -> Mapping[str, Any]:
        """The resolved configuration, read-only."""
        return _freeze(json.loads(self.config_json))

    def config_dict(self) -> dict[str, Any]:
        """A fresh, mutable copy of the resolved configuration (the dict ``result.json`` stores)."""
        return json.loads(self.config_json)  # parsed anew: a copy no caller can share

    @property
    def config_hash(self) -> str:
        """The configuration hash that names the run's folder and keys its caches."""
        return paths.config_hash(self.config_dict())

    def run_dir(self, results_dir) -> Any:
        """``runs/<task>/<method>/<name or config hash>/seed<k>/`` under ``results_dir``."""
        return paths.run_dir(results_dir, self.task, self.method.name, self.seed, self.config_dict(), self.name)
