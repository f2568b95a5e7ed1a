"""``linn-bench reproduce``: the paper's experiments claim by claim, and the reproduction report.

Runs every experiment the claims need (seeds 0–2, the paper's settings, at the 10 ms and the 1 ms
control period), then writes ``REPRODUCTION.md`` (one row per claim: the paper's statement and
number, ours as mean ± std over seeds, a verdict with one line of why, and the command that
measures it) and paper-style figures into ``reproduction/``.

Every run is an ordinary run directory of the results tree (``runs/<task>/<method>/<config
hash>/seed<k>/``) and every model an entry of its model cache, so the runs of the benchmark sweep
(``linn-bench sweep benchmark``: every method's default configuration) are the reproduction's
``paper`` runs and are read back, not run again, and a run two groups share is run once. The runs go
through the sweep executor (:func:`linn_bench.sweeps.schedule.run_sweep`, a local pool of ``--workers``
processes) group by group, in this order:

``paper``    the paper's experiments at their defaults (= the benchmark's runs of these methods);
``period``   every paper experiment at the other control period;
``presets``  three_joint: exact least squares on the paper's data, and the ``identifiable`` preset;
``vsweep``   E4 with V = 1, 2, 8 (V = 4 is the paper run);
``gains``    the E1 gain study (f, κ, leak, control period) beyond the paper;
``refit``    the offline refit on the adaptive three_joint episodes, and runs from it and from the
             adaptive runs' final weights;
``scores``   held-out identification scores (and any model whose train.json the report reads), and the
             simulated BFR against the horizon along the recorded adaptive episodes
             (:mod:`~linn_bench.reproduction.horizons`);
``report``   the report and its figures.

Each group's wall time, machine load and counts (runs reused from before this command, runs shared
with an earlier group, runs run now, models trained) go into ``reproduction/summary.json`` and the
report. After ``--budget-min`` minutes no new group starts, and a group whose estimated cost
(:func:`linn_bench.sweeps.schedule.estimate_wall_s`) exceeds the budget left does not start either
(a group not started only reads back runs that are complete); ``--report-only`` starts nothing, and
refuses (writing nothing) when there is no finished run to report.

This module is the orchestration only; the pieces are

- :mod:`~linn_bench.reproduction.plan`: the groups' runs (:func:`~linn_bench.reproduction.plan.make_plan`);
- :mod:`~linn_bench.reproduction.runner`: running a group through the sweep executor, with its timings;
- :mod:`~linn_bench.reproduction.stages`: the refit group and the held-out scores;
- :mod:`~linn_bench.reproduction.results`: the results and the numbers read out of them;
- :mod:`~linn_bench.reproduction.claims`, :mod:`~linn_bench.reproduction.tables`,
  :mod:`~linn_bench.reproduction.figures` and :mod:`~linn_bench.reproduction.render`: the report.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from linn_bench.core.errors import UsageError
from linn_bench.core.fileio import jsonable, write_bytes_atomically
from linn_bench.reproduction.figures import make_figures
from linn_bench.reproduction.horizons import horizon_scan
from linn_bench.reproduction.plan import episode_jobs, make_plan, paper_variants
from linn_bench.reproduction.render import FIG_DIR, REPORT, render_report
from linn_bench.reproduction.runner import Runner
from linn_bench.reproduction.stages import heldout_scores, refit_stage

__all__ = ["FIG_DIR", "REPORT", "reproduce"]


def reproduce(results_dir: Path = Path("results"), quick: bool = False, workers: int = 2,
              out_dir: Path | None = None, budget_min: float | None = None, report_only: bool = False,
              progress: bool = True) -> Path:
    """Run every experiment and write ``REPRODUCTION.md`` and ``reproduction/``.

    Args:
        results_dir: root of the results tree (the benchmark's: its runs and models are reused).
        quick: 1 seed, 3 s episodes, short training of the Adam-trained models, no LNN/DeLaN (tests).
        workers: sweep executor pool size.
        out_dir: where the report and figures go (default ``results_dir``).
        budget_min: after this many minutes no new group starts; the report is written from the runs
            that finished (it says how many), and a rerun picks up the rest from their run dirs.
        report_only: run nothing; write the report from the runs that are complete.
        progress: progress on stderr.

    Returns:
        The report's path.
    """
    t_start = time.perf_counter()
    deadline = None if budget_min is None else time.monotonic() + 60.0 * budget_min
    results_dir = Path(results_dir)
    out_dir = Path(out_dir) if out_dir is not None else results_dir
    plan = make_plan(quick)
    runner = Runner(results_dir, workers, deadline, report_only, progress)
    refits: list[dict] = []
    try:
        runner.run_group("paper", plan.group("paper"), needs_episode=episode_jobs(plan, "paper"))
        for name in ("period", "presets", "vsweep", "gains"):
            runner.run_group(name, plan.group(name), needs_episode=episode_jobs(plan, name))
        refits, _ = refit_stage(plan, runner)
        entry = runner.start_group("scores")
        entry["models_trained"] = runner.ensure_models([j for j in plan.jobs if j.group in ("paper", "period", "presets")],
                                                       entry=entry)
    finally:
        runner.close()
    if report_only and runner.res.n_runs() == 0:
        make = f"linn-bench reproduce{' --quick' if quick else ''} --results-dir {results_dir}"
        raise UsageError(f"reproduce --report-only: {results_dir} holds no finished run of the reproduction to "
                         f"report; make them with `{make}` (or its paper runs with `linn-bench sweep benchmark`); "
                         "nothing was written")
    heldout = heldout_scores(runner.res, runner.results_dir)
    fig_dir = out_dir / FIG_DIR
    horizons = horizon_scan(runner.res, paper_variants(plan), workers, _previous(fig_dir / "summary.json"))
    entry["horizon_runs_scanned"] = sum(len(d) for d in horizons.values())
    runner.end_group(entry)

    fig_dir.mkdir(parents=True, exist_ok=True)
    entry = runner.start_group("report")
    figs = make_figures(plan, runner.res, refits, heldout, fig_dir, horizons)
    runner.end_group(entry)
    elapsed = time.perf_counter() - t_start
    report = render_report(plan, runner.res, refits, heldout, runner.groups, elapsed, figs, horizons)
    summary = {"elapsed_s": elapsed, "quick": quick, "workers": workers, "periods": plan.periods,
               "seeds": plan.seeds, "duration": plan.duration, "groups": runner.groups,
               "runs": {f"{v}|{t}|{m}": {str(s): _slim(r) for s, r in d.items()} for (v, t, m), d in runner.res.by.items()},
               "heldout": heldout, "refits": refits, "horizons": horizons}
    write_bytes_atomically(fig_dir / "summary.json", json.dumps(jsonable(summary), indent=1).encode())
    path = out_dir / REPORT
    write_bytes_atomically(path, report.encode())
    return path


def _previous(path: Path) -> dict:
    """The horizon scan of an earlier report (its ``summary.json``), to reuse what has not changed."""
    try:
        scan = json.loads(path.read_text()).get("horizons")
    except (OSError, ValueError, AttributeError):
        return {}
    return scan if isinstance(scan, dict) else {}


def _slim(result: dict) -> dict:
    """A result without its config and traceback (for summary.json)."""
    return {k: v for k, v in result.items() if k not in ("config", "trace")}
