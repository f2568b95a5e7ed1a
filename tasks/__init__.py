"""dm-control tasks for the arms of linn-bench, in the style of ``dm_control.suite``.

>>> import tasks
>>> env = tasks.load("two_joint", "track", seed=0)

Each domain module builds one :class:`tasks.arm.Arm` (``ARM``: joint count, MJCF, defaults, data
presets, feature sets, reference dynamics, controller gains where the paper gives none) and its
``SUITE`` of task factories; this module gathers them into one registry. Adding an arm is adding its
module (and MJCF) and naming it below.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before dm_control is imported: headless rendering only

from linn_bench.core.errors import UsageError
from tasks import iiwa14, panda, three_joint, two_joint, ur5e  # noqa: E402
from tasks.arm import Arm, MujocoDynamics, Preset  # noqa: E402,F401
from tasks.common import (  # noqa: E402,F401
    DATA_PERIOD,
    DEFAULT_CONTROL_PERIOD,
    DEFAULT_DURATION,
    PHYSICS_TIMESTEP,
    ArmPhysics,
    PlantPerturbation,
    SinusoidReference,
    control_substeps,
)

#: Every arm domain, by name: its module (``SUITE``, ``ARM``, the module constants).
DOMAINS = {module.ARM.name: module for module in (two_joint, three_joint, ur5e, panda, iiwa14)}
#: Kept for callers of the first Menagerie pass: every arm is in ``DOMAINS`` now.
ALL_DOMAINS = DOMAINS
#: The arm objects, by name.
ARMS: dict[str, Arm] = {name: module.ARM for name, module in DOMAINS.items()}

#: Every registered (domain, task) pair.
ALL_TASKS = tuple((domain, name) for domain, module in DOMAINS.items() for name in module.SUITE)


def domain_names() -> tuple[str, ...]:
    """Names of the arm domains."""
    return tuple(DOMAINS)


def get_arm(name: str) -> Arm:
    """The arm object of ``name``.

    Raises:
        UsageError: naming the arms.
    """
    try:
        return ARMS[name]
    except (KeyError, TypeError):
        raise UsageError(f"unknown task {name!r}; choose from: {', '.join(ARMS)}") from None


def task_names(domain: str) -> tuple[str, ...]:
    """Names of the tasks of a domain."""
    return tuple(_domain(domain).SUITE)


def _domain(domain: str):
    try:
        return ALL_DOMAINS[domain]
    except KeyError:
        raise ValueError(f"unknown task {domain!r}; choose from: {', '.join(ALL_DOMAINS)}") from None


def load(domain: str, task: str, seed: int | None = None, **kwargs):
    """Build the dm-control environment of ``task`` in ``domain``.

    Args:
        domain: an arm of ``DOMAINS``.
        task: ``excite`` or ``track``.
        seed: seed of the task's random state (restart poses of ``excite``).
        **kwargs: passed to the task factory (reference, q0, qd0, perturbation, duration, ...).
    """
    module = _domain(domain)
    if task not in module.SUITE:
        raise ValueError(f"unknown task {task!r} for {domain}; choose from: {', '.join(module.SUITE)}")
    return module.SUITE[task](random=seed, **kwargs)
