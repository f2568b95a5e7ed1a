"""The plan of the reproduction: which runs each group makes, and the names of their settings.

A :class:`Job` is one tracking run (``linn-bench run ...``); a :class:`Plan` holds every job of the
groups whose runs do not depend on earlier results (all but ``refit``, see
:mod:`linn_bench.reproduction.stages`). The variant names (``paper-10ms``, ``V8-10ms``,
``gain-f1-k0.1-zero-10ms``, ...) are how the report finds a run's results.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from typing import Any

from linn_bench.experiment import config
from linn_bench.methods.registry import get_method

PERIODS = (0.01, 0.001)
SEEDS = (0, 1, 2)
DURATION = 20.0  # the default episode (s): runs of this length share the benchmark's run directories

#: The paper's methods per arm (the ``paper`` group; with lnn and delan for the cost claim).
PAPER_METHODS = {"two_joint": ("linn", "linn-offline", "linn-mlp", "linn-aug", "linn-convex", "oracle", "lnn", "delan"),
                 "three_joint": ("linn", "linn-offline", "oracle", "lnn", "delan")}
#: The methods reported at both control periods.
TWO_JOINT_METHODS = ("linn", "linn-offline", "linn-mlp", "linn-aug", "linn-convex", "oracle")
THREE_JOINT_METHODS = ("linn", "linn-offline", "oracle")
V_VALUES = (1, 2, 4, 8)
#: The E1 gain study, per control period: (f, kappa, leak). Chosen from a seed-0 scan (20 s episodes):
#: at 10 ms f in {1, 3, 10, 20, 50, 100} x kappa in {0.1, 0.01, 0.001} x leak in {zero, offline}; at
#: 1 ms f in {1, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000} (kappa 0.01) and f in {200, 500} at
#: kappa 0.1 with both leaks. kappa = 0.001 tracks as 0.01; the leak matters only at kappa = 0.1; the
#: reference is lost from f = 50 at 10 ms and f = 5000 at 1 ms (one point each marks that edge).
GAIN_GRID: dict[float, list[tuple[float, float, str]]] = {
    0.01: [(1.0, 0.1, "zero"), (1.0, 0.01, "zero"), (3.0, 0.01, "zero"), (10.0, 0.1, "zero"), (10.0, 0.01, "zero"),
           (20.0, 0.1, "zero"), (20.0, 0.01, "zero"), (50.0, 0.01, "zero"), (1.0, 0.1, "offline"),
           (10.0, 0.1, "offline")],
    0.001: [(1.0, 0.1, "zero"), (1.0, 0.01, "zero"), (10.0, 0.01, "zero"), (100.0, 0.01, "zero"),
            (500.0, 0.01, "zero"), (2000.0, 0.01, "zero"), (5000.0, 0.01, "zero"), (500.0, 0.1, "zero"),
            (500.0, 0.1, "offline"), (2000.0, 0.01, "offline")],
}
QUICK_GAIN_GRID = {0.01: [(1.0, 0.1, "zero"), (20.0, 0.01, "zero")], 0.001: [(20.0, 0.01, "zero")]}
#: Adam-trained models whose epochs ``--quick`` cuts to a few (the machinery, not the numbers).
QUICK_TRAIN = {(t, m): {"train.epochs": 3, "train.patience": 0} for t in ("two_joint", "three_joint")
               for m in ("linn-mlp", "linn-convex")} | {("three_joint", "linn"): {"train.epochs": 30, "train.patience": 0}}
#: ``--quick`` leaves LNN and DeLaN out (claim 13 is then not testable): their training dominates it.
QUICK_SKIP = ("lnn", "delan")
GROUPS: dict[str, str] = {
    "paper": "the paper's experiments at their default settings (the benchmark sweep's runs of these methods)",
    "period": "every paper experiment at the other control period",
    "presets": "three_joint: exact least squares on the paper's data; the identifiable preset (both periods)",
    "vsweep": "E4 (linn-convex) with V = 1, 2, 8; V = 4 is the paper run",
    "gains": "E1 gain study (f, κ, leak, control period)",
    "refit": "refit on the adaptive three_joint episodes; runs from the refit and from the final weights",
    "scores": "held-out identification scores (and models whose train.json the report reads); the simulated BFR "
              "against the horizon",
    "report": "the report and the figures",
}


@dataclasses.dataclass(frozen=True)
class Job:
    """One tracking run: ``linn-bench run TASK --method METHOD --seed SEED [--duration D] --set K=V ...``.

    Attributes:
        group: the group it belongs to (:data:`GROUPS`).
        variant: a name for the run's settings in the report (e.g. ``paper-10ms``, ``V8-10ms``).
        task, method, seed: the run.
        overrides: ``--set`` keys.
        duration: episode length (s).
    """

    group: str
    variant: str
    task: str
    method: str
    seed: int
    overrides: tuple[tuple[str, Any], ...] = ()
    duration: float = DURATION

    @property
    def sets(self) -> dict[str, Any]:
        """The ``--set`` keys as a dict."""
        return dict(self.overrides)

    def run_overrides(self) -> dict[str, Any]:
        """The overrides the run gets (the duration among them when it is not the default)."""
        out = self.sets
        if self.duration != DURATION:
            out["episode.duration"] = self.duration
        return out

    def command(self) -> str:
        """The ``linn-bench run`` command line of this run (training keys left out)."""
        parts = [f"linn-bench run {self.task} --method {self.method} --seed {self.seed}"]
        if self.duration != DURATION:
            parts.append(f"--duration {self.duration:g}")
        parts += [f"--set {k}={json.dumps(v)}" for k, v in self.overrides if not k.startswith("train.")]
        return " ".join(parts)


def _sets(**kw: Any) -> tuple[tuple[str, Any], ...]:
    """``--set`` keys from keyword arguments (``control__f`` is ``control.f``), sorted."""
    return tuple(sorted((k.replace("__", "."), v) for k, v in kw.items()))


def period_sets(period: float | None) -> tuple[tuple[str, Any], ...]:
    """The ``--set`` key of a control period (none for the task default)."""
    return () if period is None else (("control.period", period),)


def period_name(period: float | None) -> str:
    """A control period in a variant name: ``10ms``, ``1ms`` or ``default``."""
    return "default" if period is None else f"{period * 1000:g}ms"


def gain_variant(f: float, kappa: float, leak: str, period: float | None) -> str:
    """The variant name of one point of the E1 gain study."""
    return f"gain-f{f:g}-k{kappa:g}-{leak}-{period_name(period)}"


@functools.lru_cache(maxsize=None)
def default_period_of(task: str, method: str, periods: tuple[float | None, ...]) -> float | None:
    """The period this method runs at by default (``control.toml``), if it is one of ``periods`` (kept:
    resolving a configuration builds its model)."""
    value = config.resolve(task, method)["control"].get("period")
    return value if value in periods else periods[0]


@dataclasses.dataclass
class Plan:
    """Every run of the reproduction but those that depend on earlier results (the refit group)."""

    seeds: tuple[int, ...]
    duration: float
    periods: tuple[float | None, ...]
    quick: bool
    jobs: list[Job] = dataclasses.field(default_factory=list)
    #: extra ``--set`` keys per (task, model method), e.g. ``--quick``'s short trainings
    train_overrides: dict[tuple[str, str], dict[str, Any]] = dataclasses.field(default_factory=dict)
    gain_grid: dict[float, list[tuple[float, float, str]]] = dataclasses.field(default_factory=dict)

    def add(self, group: str, variant: str, task: str, method: str, sets: tuple = (),
            seeds: tuple[int, ...] | None = None) -> None:
        """Add one job per seed (the plan's seeds unless given), with the plan's training overrides."""
        extra = tuple(self.train_overrides.get((task, get_method(method).model_method), {}).items())
        for seed in seeds if seeds is not None else self.seeds:
            self.jobs.append(Job(group, variant, task, method, seed, tuple(sorted(sets + extra)), self.duration))

    def group(self, name: str) -> list[Job]:
        """The jobs of one group, in plan order."""
        return [j for j in self.jobs if j.group == name]


def make_plan(quick: bool = False) -> Plan:
    """The runs of every group but ``refit`` (whose runs start from the ``paper`` group's results).

    Args:
        quick: one seed, 3 s episodes, short trainings, a smaller gain grid, no LNN/DeLaN.

    Returns:
        The plan.
    """
    periods = PERIODS
    plan = Plan(seeds=(0,) if quick else SEEDS, duration=3.0 if quick else DURATION, periods=periods, quick=quick,
                train_overrides=QUICK_TRAIN if quick else {}, gain_grid=QUICK_GAIN_GRID if quick else GAIN_GRID)
    for task, methods in PAPER_METHODS.items():
        for method in methods:
            if quick and method in QUICK_SKIP:
                continue
            p = default_period_of(task, method, periods)
            plan.add("paper", f"paper-{period_name(p)}", task, method, period_sets(p))
    for task, methods in (("two_joint", TWO_JOINT_METHODS), ("three_joint", THREE_JOINT_METHODS)):
        for method in methods:
            for p in periods:
                if p != default_period_of(task, method, periods):
                    plan.add("period", f"paper-{period_name(p)}", task, method, period_sets(p))
    for p in periods:
        ps = period_sets(p)
        # exact least squares on the paper's (undithered) three_joint data
        plan.add("presets", f"lstsq-{period_name(p)}", "three_joint", "linn-offline", ps + (("train.solver", "lstsq"),))
        # beyond the paper: the identifiable preset (dither + exact least squares)
        for method in ("linn", "linn-offline"):
            plan.add("presets", f"identifiable-{period_name(p)}", "three_joint", method,
                     ps + (("data.preset", "identifiable"),))
    pV = default_period_of("two_joint", "linn-convex", periods)
    for V in V_VALUES:
        if V != 4:
            plan.add("vsweep", f"V{V}-{period_name(pV)}", "two_joint", "linn-convex", period_sets(pV) + (("model.V", V),))
    for p, grid in plan.gain_grid.items():
        for f, kappa, leak in grid:
            sets = period_sets(p) + _sets(control__f=f, control__kappa=kappa, control__leak=leak,
                                          episode__record=False)
            plan.add("gains", gain_variant(f, kappa, leak, p), "two_joint", "linn", sets)
    return plan


def episode_jobs(plan: Plan, group: str = "paper") -> list[Job]:
    """The runs of ``group`` whose recorded episode the reproduction reads.

    These are, in the ``paper`` group, the adaptive three_joint runs (the refit, the horizon scan) and
    the first seed of E1–E4 and of three_joint linn (the figures, the horizon scan); in the ``period``
    group, the first seed of E2–E4 at 1 ms (the Fig. 4 analogue at the period claims 6 and 8 are
    judged at).
    """
    out = []
    first = min(plan.seeds)
    for job in plan.group(group):
        if group == "paper" and job.task == "three_joint" and job.method == "linn":
            out.append(job)
        elif (job.seed == first and job.task == "two_joint" and job.method in ("linn", "linn-mlp", "linn-aug", "linn-convex")
              and (group == "paper" or (group == "period" and job.sets.get("control.period") == 0.001))):
            out.append(job)
    return out


def paper_variants(plan: Plan) -> dict[tuple[str, str], str]:
    """The ``paper`` variant (at its default control period) of every (task, method) of the paper group."""
    return {(j.task, j.method): j.variant for j in plan.group("paper")}
