"""dm-control tasks for the arms of linn-bench, in the style of ``dm_control.suite``.

>>> import tasks
>>> env = tasks.load("two_joint", "track", seed=0)

Each domain module holds its MJCF's path, its defaults (the paper's initial states and references)
and a ``SUITE`` of task factories; this module gathers them into one registry.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before dm_control is imported: headless rendering only

from tasks import three_joint, two_joint  # noqa: E402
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

DOMAINS = {"two_joint": two_joint, "three_joint": three_joint}

#: Every registered (domain, task) pair.
ALL_TASKS = tuple((domain, name) for domain, module in DOMAINS.items() for name in module.SUITE)


def domain_names() -> tuple[str, ...]:
    """Names of the registered arm domains."""
    return tuple(DOMAINS)


def task_names(domain: str) -> tuple[str, ...]:
    """Names of the tasks of a domain."""
    return tuple(_domain(domain).SUITE)


def _domain(domain: str):
    try:
        return DOMAINS[domain]
    except KeyError:
        raise ValueError(f"unknown task {domain!r}; choose from: {', '.join(DOMAINS)}") from None


def load(domain: str, task: str, seed: int | None = None, **kwargs):
    """Build the dm-control environment of ``task`` in ``domain``.

    Args:
        domain: an arm, ``two_joint`` or ``three_joint``.
        task: ``excite`` or ``track``.
        seed: seed of the task's random state (restart poses of ``excite``).
        **kwargs: passed to the task factory (reference, q0, qd0, perturbation, duration, ...).
    """
    module = _domain(domain)
    if task not in module.SUITE:
        raise ValueError(f"unknown task {task!r} for {domain}; choose from: {', '.join(module.SUITE)}")
    return module.SUITE[task](random=seed, **kwargs)
