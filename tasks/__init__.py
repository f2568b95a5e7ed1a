"""dm-control tasks for the arms of linn-bench, in the style of ``dm_control.suite``.

>>> import tasks
>>> env = tasks.load("two_joint", "track", seed=0)

Each domain module holds its MJCF's path, its defaults (the paper's initial states and references)
and a ``SUITE`` of task factories; this module gathers them into one registry.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before dm_control is imported: headless rendering only

from tasks import iiwa14, panda, three_joint, two_joint, ur5e  # noqa: E402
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

#: The arms the whole pipeline (data presets, hyperparameters, closed-form references, CLI) supports.
DOMAINS = {"two_joint": two_joint, "three_joint": three_joint}
#: Every registered dm-control arm domain: ``DOMAINS`` and the Menagerie arms, whose tasks load and
#: step like the others but which the pipeline does not run yet (issue 14: one arm object per arm).
ALL_DOMAINS = {**DOMAINS, "panda": panda, "ur5e": ur5e, "iiwa14": iiwa14}

#: Every registered (domain, task) pair.
ALL_TASKS = tuple((domain, name) for domain, module in ALL_DOMAINS.items() for name in module.SUITE)


def domain_names() -> tuple[str, ...]:
    """Names of the arm domains the pipeline runs (see ``ALL_DOMAINS`` for every registered one)."""
    return tuple(DOMAINS)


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
        domain: an arm of ``ALL_DOMAINS``.
        task: ``excite`` or ``track``.
        seed: seed of the task's random state (restart poses of ``excite``).
        **kwargs: passed to the task factory (reference, q0, qd0, perturbation, duration, ...).
    """
    module = _domain(domain)
    if task not in module.SUITE:
        raise ValueError(f"unknown task {task!r} for {domain}; choose from: {', '.join(module.SUITE)}")
    return module.SUITE[task](random=seed, **kwargs)
