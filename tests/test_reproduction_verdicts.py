"""Issue 27: the reproduction's verdicts on the paper's own metric (the simulated BFR), verdicts and
reasons that agree, figures whose titles hold the claims' numbers, machine-dependent marks, the
summary line and the horizon scan."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from linn_bench.metrics import episode, simulation
from linn_bench.reproduction import horizons
from linn_bench.reproduction.claims import claims
from linn_bench.reproduction.claims_two import metric_check
from linn_bench.reproduction.context import Ctx
from linn_bench.reproduction.plan import Job, make_plan
from linn_bench.reproduction.render import render_report
from linn_bench.reproduction.results import Results, diverged_text, msr
from tasks import closed_form

ROOT = Path(__file__).resolve().parents[1]
REPORT = ROOT / "results" / "REPRODUCTION.md"
WORDS = ("not reproduced", "not testable", "reproduced", "partly")
TJ2 = ("linn", "linn-offline", "linn-mlp", "linn-aug", "linn-convex", "oracle", "lnn", "delan")
TH3 = ("linn", "linn-offline", "oracle", "lnn", "delan")


def _fake(rng, n: int, status: str = "ok", **fixed) -> dict:
    """A result.json with plausible random metrics (``fixed`` overrides them)."""
    m = {"tracking_rmse_final": rng.uniform(1e-4, 0.08, n), "bfr_qd_window": rng.uniform(0, 100, n),
         "bfr_qd_onestep_final": rng.uniform(50, 100, n), "bfr_qd_onestep": rng.uniform(0, 100, n),
         "bfr_q_window": rng.uniform(99, 100, n), "bfr_q_onestep_final": rng.uniform(99, 100, n),
         "eps_max": rng.uniform(1, 50, n), "chattering": rng.uniform(0, 1, n)}
    m.update({k: np.asarray(v, dtype=float) for k, v in fixed.items()})
    return {"status": status, "diverged_at_s": 1.234 if status != "ok" else None,
            "metrics": {k: list(map(float, v)) for k, v in m.items()},
            "timing": {"train_s": float(rng.uniform(0, 60)), "control_step_us_median": float(rng.uniform(10, 300))}}


def _ctx(rng, overrides: dict | None = None, heldout: dict | None = None) -> Ctx:
    """Every run the claims read, with random numbers (``overrides``: {(variant, task, method): {seed: result}})."""
    plan = make_plan(quick=False)
    entries = {}
    for period in ("10ms", "1ms"):
        for method in TJ2:
            entries[(f"paper-{period}", "two_joint", method)] = {
                s: _fake(rng, 2, "diverged" if rng.uniform() < 0.1 else "ok") for s in (0, 1, 2)}
        for method in TH3:
            entries[(f"paper-{period}", "three_joint", method)] = {
                s: _fake(rng, 3, "diverged" if rng.uniform() < 0.2 else "ok") for s in (0, 1, 2)}
    for V in (1, 2, 8):
        entries[(f"V{V}-10ms", "two_joint", "linn-convex")] = {s: _fake(rng, 2) for s in (0, 1, 2)}
    for method in ("linn", "linn-offline"):
        entries[("refit-1ms", "three_joint", method)] = {s: _fake(rng, 3) for s in (0, 1, 2)}
    entries[("warm-1ms", "three_joint", "linn-offline")] = {s: _fake(rng, 3) for s in (0, 1, 2)}
    entries.update(overrides or {})
    res = Results()
    for (variant, task, method), by_seed in entries.items():
        for seed, result in by_seed.items():
            res.add(Job("x", variant, task, method, seed), result)
    if heldout is None:
        heldout = {f"{v}|three_joint|{m}": {str(s): {k: list(rng.uniform(0, 100, 3)) for k in (
            "bfr_qd_window_heldout", "bfr_qd_onestep_final_heldout")} for s in (0, 1, 2)}
            for v in ("paper-1ms", "refit-1ms", "warm-1ms") for m in ("linn", "linn-offline")}
    return Ctx(plan, res, [], heldout)


def _row(rows: list[dict], n: int) -> dict:
    return next(r for r in rows if r["n"] == n)


# --- a claim whose paper figure is a simulation BFR is judged on the simulated BFR ----------------


def _claim11(window: tuple[float, float], onestep: tuple[float, float]) -> dict:
    rng = np.random.default_rng(0)
    runs = {s: _fake(rng, 3, tracking_rmse_final=(1e-3, 1e-2, 2e-2), bfr_qd_window=(90.0, *window),
                     bfr_qd_onestep_final=(99.0, *onestep)) for s in (0, 1, 2)}
    good, bad = {"bfr_qd_window_heldout": [90.0, 80.0, 70.0], "bfr_qd_onestep_final_heldout": [99.0, 97.0, 96.0]}, \
        {"bfr_qd_window_heldout": [10.0, 0.0, 0.0], "bfr_qd_onestep_final_heldout": [30.0, 20.0, 10.0]}
    heldout = {"paper-1ms|three_joint|linn": {str(s): good for s in (0, 1, 2)},
               "paper-1ms|three_joint|linn-offline": {str(s): bad for s in (0, 1, 2)}}
    return _row(claims(_ctx(rng, {("paper-1ms", "three_joint", "linn"): runs}, heldout)), 11)


def test_claim_11_is_judged_on_the_simulated_bfr():
    # the one-step BFR matches the paper's 91.40 / 89.40 %, the simulated one is far below it
    row = _claim11(window=(6.7, 0.14), onestep=(91.9, 89.4))
    assert row["verdict"] == "partly", row["why"]  # fine-tuning improves (✓), the paper's number not met (✗)
    assert [r.verdict for r in row["readings"]] == ["partly", "reproduced"]
    assert "on the one-step BFR: reproduced" in row["verdict_cell"]
    # the other way round: the simulated BFR matches the paper's, the one-step one does not
    row = _claim11(window=(91.0, 88.0), onestep=(60.0, 50.0))
    assert row["verdict"] == "reproduced" and row["readings"][1].verdict == "partly", row["why"]


@pytest.mark.parametrize("window, onestep, verdict, other", [
    ((50.0, 40.0), (99.0, 98.0), "not reproduced", "reproduced"),
    ((97.0, 96.0), (85.0, 70.0), "reproduced", "not reproduced"),
    ((90.0, 85.0), (99.0, 99.0), "partly", "reproduced"),
])
def test_e1_predictions_are_judged_on_the_simulated_bfr_and_say_the_paper_is_ambiguous(window, onestep, verdict, other):
    rng = np.random.default_rng(1)
    runs = {s: _fake(rng, 2, bfr_qd_window=window, bfr_qd_onestep_final=onestep) for s in (0, 1, 2)}
    row = _row(claims(_ctx(rng, {("paper-10ms", "two_joint", "linn"): runs})), 2)
    assert row["verdict"] == verdict and row["readings"][1].verdict == other
    assert "ambiguous" in row["verdict_cell"] and f"one-step BFR: {other}" in row["verdict_cell"]


def test_e2_like_e3_is_judged_on_the_simulated_bfr():
    rng = np.random.default_rng(2)
    e2 = {s: _fake(rng, 2, bfr_qd_window=(50.0, 30.0), bfr_qd_onestep_final=(96.0, 90.0)) for s in (0, 1, 2)}
    e3 = {s: _fake(rng, 2, bfr_qd_window=(96.0, 82.0), bfr_qd_onestep_final=(99.0, 92.0)) for s in (0, 1, 2)}
    row = _row(claims(_ctx(rng, {("paper-1ms", "two_joint", "linn-mlp"): e2,
                                 ("paper-1ms", "two_joint", "linn-aug"): e3})), 6)
    # E2 tracks (✓); simulated 40 vs 89 % (✗) → partly; one step 93 vs 95.5 % (✓) → reproduced
    assert row["verdict"] == "partly" and row["readings"][1].verdict == "reproduced", row["why"]


# --- the verdict word and its reason agree on every claim ---------------------------------------


_READING = re.compile(r"^(?:(?P<name>[^:]*?): )?(?P<word>not reproduced|not testable|reproduced|partly) — (?P<rest>.*)$")


def _rule(line: str) -> str:
    """The verdict the marks of one reading's line give (the report's rule, written again here)."""
    yes, no = line.count("✓"), line.count("✗")
    if yes + no == 0:
        return "not testable"
    return "reproduced" if no == 0 else "not reproduced" if yes == 0 else "partly"


def _check_agreement(verdict: str, verdict_cell: str, why: str) -> None:
    assert verdict_cell.startswith(f"**{verdict}**"), (verdict, verdict_cell)
    lines = why.split("<br>")
    readings = [_READING.match(line) for line in lines]
    first = next((m for m in readings if m), None)
    assert first is not None, why
    assert first["word"] == verdict, (verdict, why)
    for line, m in zip(lines, readings):
        if m:
            if m["word"] != "not testable":
                assert _rule(m["rest"]) == m["word"], line
        else:  # a note or the paper's words: never a verdict
            assert line.startswith(("Note: ", "Paper: ")) and not any(w in line for w in WORDS), line
    if " on the one-step BFR: " in verdict_cell:
        other = verdict_cell.rsplit(" on the one-step BFR: ", 1)[1]
        one_step = [m for m in readings if m and m["name"] == "one-step BFR"]
        assert one_step and one_step[0]["word"] == other, (verdict_cell, why)


@pytest.mark.parametrize("seed", range(6))
def test_the_verdict_and_its_reason_agree_on_every_claim(seed):
    c = _ctx(np.random.default_rng(seed))
    rows = [metric_check(c), *claims(c)]
    assert [r["n"] for r in rows] == list(range(14))
    seen = set()
    for r in rows:
        _check_agreement(r["verdict"], r["verdict_cell"], r["why"])
        seen.add(r["verdict"])
    assert len(seen) >= 2  # random numbers exercise more than one outcome


def _report_rows(text: str) -> list[list[str]]:
    section = text.split("## Claims", 1)[1].split("\n## ", 1)[0]
    rows = []
    for line in section.splitlines():
        cells = [x.strip() for x in re.split(r"(?<!\\)\|", line)[1:-1]]
        if cells and cells[0].isdigit():
            rows.append(cells)
    return rows


def test_the_committed_report_agrees_with_itself():
    """In results/REPRODUCTION.md: every verdict agrees with its why, the summary line opens the file and
    counts the verdicts, and every figure a claim names exists and its title holds the claim's number."""
    from linn_bench.reproduction.figbase import png_text

    text = REPORT.read_text()
    rows = _report_rows(text)
    assert [int(r[0]) for r in rows] == list(range(14))
    verdicts = []
    for n, claim, paper, ours, cell, why, figs, command in rows:
        verdict = re.match(r"\*\*(.+?)\*\*", cell)[1]
        _check_agreement(verdict, cell, why)
        verdicts.append(verdict)
        for link in figs.split("<br>"):
            if link == "—":
                continue
            m = re.match(r"\[(?P<name>[^\]]+)\]\(reproduction/(?P=name)\): (?P<number>.+)$", link)
            assert m, link
            path = REPORT.parent / "reproduction" / m["name"]
            assert path.is_file(), path
            assert m["number"] in png_text(path), (m["name"], m["number"])
            assert m["number"] in ours or m["number"] in why, (n, m["number"])
    lines = text.splitlines()
    assert lines[0].startswith("# ") and lines[2].startswith("**Summary: of the paper's 13 claims, ")
    for word in ("reproduced", "partly", "not reproduced", "not testable"):
        assert f"{verdicts[1:].count(word)} {word}" in lines[2], (word, lines[2])
    assert "simulated BFR" in _report_rows(text)[11][4]  # claim 11: judged on the paper's metric


# --- machine-dependent marks, the summary line ------------------------------------------------


def test_divergence_times_and_errors_of_lost_or_diverged_runs_are_marked():
    rng = np.random.default_rng(3)
    stable = {s: _fake(rng, 2, tracking_rmse_final=(1e-3, 2e-3)) for s in (0, 1)}
    lost = {0: _fake(rng, 2, tracking_rmse_final=(1.97, 1.39)), 1: _fake(rng, 2, "diverged")}
    assert "†" not in msr(stable, "tracking_rmse_final") and "†" not in diverged_text(stable)
    assert msr(lost, "tracking_rmse_final").endswith("†")  # the surviving run lost the reference
    assert "1.23 s†" in diverged_text(lost)
    # a diverged run's BFR, when counted, is marked; left out, the stable runs' numbers are not
    mixed = {0: stable[0], 1: lost[1]}
    assert msr(mixed, "bfr_qd_window", ok_only=False).endswith("†")
    assert not msr(mixed, "bfr_qd_window").endswith("†")


def test_the_summary_line_opens_the_report():
    c = _ctx(np.random.default_rng(4))
    text = render_report(c.plan, c.res, [], c.heldout_scores, [], 1.0, [])
    lines = text.splitlines()
    rows = claims(c)
    assert lines[2].startswith("**Summary: of the paper's 13 claims, ")
    counts = {w: int(re.search(rf"(\d+) {w}(?=[,*])", lines[2])[1]) for w in WORDS}
    assert counts == {w: sum(r["verdict"] == w for r in rows) for w in WORDS}
    assert text.index("## How the verdicts are reached") < text.index("## Claims")
    assert "`bfr_close` | 5 points" in text and "`oracle_min` | 99 %" in text


# --- the horizon scan -------------------------------------------------------------------------


def test_the_horizon_scan_scores_as_the_runs_do_and_finds_the_longest_good_horizon():
    from linn_bench.models.base import ControlModel

    class Arm(ControlModel):
        n_joints = 2

        def __init__(self, scale):
            self.scale = scale

        def torque(self, q, qd, a, v):
            H = closed_form.two_joint_H(q[None])[0] * self.scale
            return H @ a + closed_form.two_joint_C(q[None], qd[None])[0] @ v + closed_form.two_joint_G(q[None])[0]

        def mass_matrix(self, q, qd):
            return closed_form.two_joint_H(q[None])[0] * self.scale

    rng = np.random.default_rng(0)
    T, dt = 200, 0.002  # 0.4 s; the scan integrates with RK4 at 1 ms, 2 steps a sample, as the truth here
    truth = Arm(1.0)
    q, qd = np.zeros((T + 1, 2)), np.zeros((T + 1, 2))
    q[0] = [0.3, -0.2]
    tau = rng.normal(0, 3, size=(T, 2)) + closed_form.two_joint_G(np.tile(q[0], (T, 1)))
    for k in range(T):
        sim = simulation.simulate(truth, q[k], qd[k], tau[k:k + 1], dt, simulation.sim_substeps(dt))
        q[k + 1], qd[k + 1] = sim.q[0], sim.qd[0]
    arrays = {"q": q[:-1], "qd": qd[:-1], "tau": tau, "q_next": q[1:], "qd_next": qd[1:]}
    hs = (0.02, 0.1, 0.4)
    wrong = {}
    for model in (truth, Arm(1.5)):
        s = horizons.scan(model, arrays, dt, hs)
        for h in hs:
            ref = episode.headline_bfr(model, q[:-1], qd[:-1], tau, q[1:], qd[1:], dt, h)
            np.testing.assert_allclose(s["window"][f"{h:g}"], ref["bfr_qd_window"], rtol=0, atol=1e-9)
            np.testing.assert_allclose(s["onestep"], ref["bfr_qd_onestep_final"], rtol=0, atol=1e-9)
        wrong = s
    assert min(horizons.scan(truth, arrays, dt, (0.4,))["window"]["0.4"]) > 99.9
    assert max(wrong["window"]["0.4"]) < max(wrong["window"]["0.02"]) < 99.9  # a wrong model drifts with the horizon
    # longest: an unbroken run of horizons from the shortest at which every joint of every seed is >= 99 %
    entries = {"0": {"true": {"window": {"0.1": [99.9, 99.5], "0.5": [99.2, 99.0], "1": [98.0, 99.5], "2": [99.9, 99.9]}}},
               "1": {"true": {"window": {"0.1": [99.9, 99.9], "0.5": [99.9, 99.9], "1": [99.9, 99.9], "2": [99.9, 99.9]}}}}
    assert horizons.longest_horizon(entries, 99.0) == 0.5
    entries["1"]["true"]["window"]["0.1"] = [98.9, 99.9]
    assert horizons.longest_horizon(entries, 99.0) is None
