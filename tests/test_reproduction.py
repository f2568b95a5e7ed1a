"""Issue 9: headline BFRs score the true model, adapted-weights checkpoints and warm starts, refits on
recorded closed-loop episodes, and the reproduce command's plan."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from linn_bench.cli import main
from linn_bench.control import SlidingModeController
from linn_bench.experiment import config
from linn_bench.experiment import run as experiment
from linn_bench.metrics import episode, simulation
from linn_bench.models.linn import build
from linn_bench.sim.recording import read_episode
from linn_bench.training import checkpoint, refit, warmstart
from tasks import closed_form

HEADLINE = ("bfr_q_onestep_final", "bfr_qd_onestep_final", "bfr_q_window", "bfr_qd_window")
SMALL = {"base_hidden": [8, 8, 8], "cg_hidden": [8, 8], "hidden": [8, 8]}


def _periods() -> list[float | None]:
    return [0.01, 0.001] if "period" in config.resolve("two_joint", "oracle")["control"] else [None]


@pytest.mark.parametrize("task", ["two_joint", "three_joint"])
@pytest.mark.parametrize("period", _periods())
def test_oracle_scores_at_least_99_on_every_headline_bfr(tmp_path: Path, task: str, period) -> None:
    sets = {"episode.record": False} | ({} if period is None else {"control.period": period})
    result = experiment.run(task, "oracle", 0, sets, duration=3.0, results_dir=tmp_path, progress=False)
    m = result["metrics"]
    for key in HEADLINE:
        assert len(m[key]) == (2 if task == "two_joint" else 3)
        assert min(m[key]) >= 99.0, (key, m[key])
    # the whole-episode open loop keeps its value, under a name saying what it is, off the headline
    assert "bfr_qd_openloop_episode" in m and "bfr_qd_sim" not in m


def test_leaderboard_shows_only_headline_bfrs() -> None:
    from linn_bench.reports.board import COLUMNS

    shown = {c.name for c in COLUMNS if c.name.startswith("bfr")}
    assert shown and shown <= set(HEADLINE)


def test_headline_bfr_scores_a_wrong_model_low_and_counts_failures() -> None:
    """A model with the wrong mass matrix scores well below the true one, on the same trajectory."""
    from linn_bench.models.base import ControlModel

    class Scaled(ControlModel):
        n_joints = 2

        def __init__(self, scale):
            self.scale = scale

        def torque(self, q, qd, a, v):
            H = closed_form.two_joint_H(q[None])[0] * self.scale
            C = closed_form.two_joint_C(q[None], qd[None])[0]
            return H @ a + C @ v + closed_form.two_joint_G(q[None])[0] + 0.02 * np.sign(qd)

        def mass_matrix(self, q, qd):
            return closed_form.two_joint_H(q[None])[0] * self.scale

    rng = np.random.default_rng(0)
    T, dt = 200, 0.01
    truth = Scaled(1.0)
    q, qd = np.zeros((T + 1, 2)), np.zeros((T + 1, 2))
    q[0] = [0.3, -0.2]
    tau = rng.normal(0, 3, size=(T, 2)) + closed_form.two_joint_G(np.tile(q[0], (T, 1)))
    for k in range(T):
        sim = simulation.simulate(truth, q[k], qd[k], tau[k:k + 1], dt, 10)
        q[k + 1], qd[k + 1] = sim.q[0], sim.qd[0]
    good = episode.headline_bfr(truth, q[:-1], qd[:-1], tau, q[1:], qd[1:], dt, 0.25)
    bad = episode.headline_bfr(Scaled(2.0), q[:-1], qd[:-1], tau, q[1:], qd[1:], dt, 0.25)
    assert min(good["bfr_qd_onestep_final"] + good["bfr_qd_window"]) > 99.9
    assert max(bad["bfr_qd_window"]) < 90.0 and max(bad["bfr_qd_onestep_final"]) < 99.0
    singular = episode.headline_bfr(Scaled(0.0), q[:-1], qd[:-1], tau, q[1:], qd[1:], dt, 0.25)
    assert singular["onestep_final_failed"] == 1.0 and singular["bfr_qd_window"] == [0.0, 0.0]


@pytest.mark.parametrize("cfg", [{"variant": "linear"}, {"variant": "mlp", **SMALL}, {"variant": "convex", **SMALL}])
def test_adapted_weights_round_trip(tmp_path: Path, cfg: dict) -> None:
    torch.manual_seed(3)
    model = build("two_joint", 2, cfg)
    cm = model.control_model()
    rng = np.random.default_rng(1)
    for W in cm.weights.values():
        W += rng.normal(0, 0.1, size=W.shape)  # what an adaptive episode does, in place
    warmstart.save_final(model, cm, tmp_path, "two_joint", model.method)
    loaded = checkpoint.load(tmp_path / warmstart.FINAL_MODEL_DIR, task="two_joint").control_model()
    for part, W in cm.weights.items():
        np.testing.assert_allclose(loaded.weights[part], W, rtol=0, atol=1e-15)
    q, qd, a, v = np.array([0.3, -0.2]), np.array([0.1, 0.5]), np.array([1.0, -2.0]), np.array([0.2, 0.3])
    np.testing.assert_allclose(loaded.torque(q, qd, a, v), cm.torque(q, qd, a, v), rtol=1e-13, atol=1e-13)
    assert not np.allclose(model.control_model().torque(q, qd, a, v), cm.torque(q, qd, a, v))


def test_init_from_is_checked(tmp_path: Path) -> None:
    assert main(["run", "two_joint", "--method", "linn", "--results-dir", str(tmp_path),
                 "--set", f"control.init_from={tmp_path / 'nowhere'}"]) == 2


@pytest.mark.slow
def test_final_weights_checkpoint_and_warm_start(session_results: Path, tmp_path: Path) -> None:
    first = experiment.run("two_joint", "linn", 0, {}, duration=2.0, results_dir=tmp_path / "a", progress=False)
    run_dir = tmp_path / "a" / "runs" / "two_joint" / "linn" / "seed0"
    if "run_dir" in first:
        run_dir = tmp_path / "a" / first["run_dir"]
    assert first["files"]["final_model"] == "final_model"
    saved = checkpoint.load(run_dir / "final_model", task="two_joint")
    meta = checkpoint.read_config(run_dir / "final_model")

    second = experiment.run("two_joint", "linn", 0, {"control.init_from": str(run_dir)}, duration=0.5,
                            results_dir=tmp_path / "b", progress=False)
    assert second["config"]["control"]["init_from_sha256"] == meta["tensors_sha256"]
    ep = read_episode((tmp_path / "b" / (second.get("run_dir") or "runs/two_joint/linn/seed0")) / "episode.mcap")
    js, ref, model_ch = ep.channel("/joint_state"), ep.channel("/reference"), ep.channel("/model")
    cfg = second["config"]
    expected = SlidingModeController(cfg["control"], saved.control_model(), 0.01).compute(
        js["q"][0], js["qd"][0], ref["q"][0], ref["qd"][0], ref["qdd"][0]).p_hat
    np.testing.assert_allclose(model_ch["p_hat"][0], expected, rtol=1e-12, atol=1e-12)
    offline = experiment.run("two_joint", "linn", 0, {}, duration=0.5, results_dir=tmp_path / "c", progress=False)
    ep_off = read_episode((tmp_path / "c" / (offline.get("run_dir") or "runs/two_joint/linn/seed0")) / "episode.mcap")
    assert not np.allclose(ep_off.channel("/model")["p_hat"][0], model_ch["p_hat"][0])  # the warm start took effect


@pytest.mark.slow
def test_refit_on_a_true_plant_episode_recovers_the_model_on_its_states(tmp_path: Path, capsys) -> None:
    """The oracle's episode obeys eq. (20); a linear fit on the augmented features (which span (20)) on
    that episode alone must give back eq. (20)'s torques on the states the episode visited."""
    result = experiment.run("two_joint", "oracle", 0, {}, duration=10.0, results_dir=tmp_path, progress=False)
    run_dir = tmp_path / (result.get("run_dir") or "runs/two_joint/oracle/seed0")
    out = tmp_path / "refit"
    assert main(["train", "two_joint", "--method", "linn-aug", "--results-dir", str(tmp_path), "--episodes",
                 str(run_dir), "--episodes-only", "--out", str(out)]) == 0
    assert "init_from" in capsys.readouterr().out
    model = checkpoint.load(out, task="two_joint")
    data = refit.episodes_dataset([run_dir], "two_joint")
    assert data.n_samples == 999
    t = {k: torch.as_tensor(getattr(data, k)) for k in ("q", "qd", "qdd")}
    with torch.no_grad():
        tau_hat = model.inverse_dynamics(t["q"], t["qd"], t["qdd"]).numpy()
    H = closed_form.two_joint_H(data.q)
    C = closed_form.two_joint_C(data.q, data.qd)
    tau_true = (np.einsum("bij,bj->bi", H, data.qdd) + np.einsum("bij,bj->bi", C, data.qd)
                + closed_form.two_joint_G(data.q) + 0.02 * np.sign(data.qd))
    rel = np.sqrt(np.mean((tau_hat - tau_true) ** 2, axis=0)) / np.sqrt(np.mean(tau_true ** 2, axis=0))
    assert np.all(rel < 0.01), rel
    train_json = json.loads((out / "train.json").read_text())
    assert train_json["n_recorded"] == 999 and train_json["training"]["n_train"] == 999


def test_reproduce_plan_covers_every_claim() -> None:
    from linn_bench.reproduction.plan import make_plan

    plan = make_plan(quick=False)
    assert plan.seeds == (0, 1, 2) and plan.duration == 20.0
    have = {(j.task, j.method) for j in plan.jobs}
    for need in [("two_joint", m) for m in ("linn", "linn-offline", "linn-mlp", "linn-aug", "linn-convex", "oracle",
                                            "lnn", "delan")] + [("three_joint", m) for m in ("linn", "linn-offline")]:
        assert need in have
    Vs = {dict(j.overrides).get("model.V", 4) for j in plan.jobs if j.method == "linn-convex"}
    assert Vs == {1, 2, 4, 8}
    # the gain study runs at both periods, every seed
    gains = plan.group("gains")
    assert {dict(j.overrides)["control.period"] for j in gains} == {0.01, 0.001}
    assert {j.seed for j in gains} == {0, 1, 2}
    # every (variant, task, method, seed) is one run
    keys = [(j.variant, j.task, j.method, j.seed) for j in plan.jobs]
    assert len(keys) == len(set(keys))


def test_paper_runs_are_the_benchmark_sweeps_runs(tmp_path: Path) -> None:
    """The paper group resolves to the run directories the benchmark sweep writes (same config hash),
    so after `linn-bench sweep benchmark` none of them runs again; the other groups' runs differ."""
    from linn_bench.methods.registry import get_method
    from linn_bench.reproduction.plan import make_plan
    from linn_bench.reproduction.runner import _sweep_job
    from linn_bench.sweeps.jobs import expand
    from linn_bench.sweeps.spec import load_spec

    bench = {j.run_dir for j in expand(load_spec("benchmark"), tmp_path)}
    plan = make_plan(quick=False)
    paper = {_sweep_job(j, tmp_path).run_dir for j in plan.group("paper")}
    assert len(paper) == len(plan.group("paper")) == 39
    # the benchmark runs a seed-independent method (oracle) at seed 0 only: its seeds 1-2 (4 runs) are
    # the only paper runs that reproduce makes after the benchmark
    extra = {_sweep_job(j, tmp_path).run_dir for j in plan.group("paper")
             if get_method(j.method).seed_independent and j.seed > 0}
    assert len(extra) == 4 and not extra & bench
    assert paper - extra <= bench
    others = {_sweep_job(j, tmp_path).run_dir for g in ("period", "presets", "vsweep")
              for j in plan.group(g)}
    assert not others & bench
    # the paper-gain point of the gain study at E1's default period is the benchmark's E1 run (record is cosmetic)
    gains = {_sweep_job(j, tmp_path).run_dir for j in plan.group("gains")}
    assert len(gains & bench) == 3


def _claim_rows(text: str) -> list[str]:
    """The numbered rows of the report's claim table."""
    section = text.split("## Claims", 1)[1].split("\n## ", 1)[0]
    return [line for line in section.splitlines() if line.startswith("| ") and line.split("|")[1].strip().isdigit()]


def _fake(status="ok", **metrics) -> dict:
    return {"status": status, "metrics": {k: list(v) for k, v in metrics.items()}, "timing": {}}


def _row(rows: list[dict], start: str) -> dict:
    return next(r for r in rows if r["claim"].startswith(start))


def _ctx(entries: dict) -> "object":
    from linn_bench.reproduction.context import Ctx
    from linn_bench.reproduction.plan import Job, make_plan
    from linn_bench.reproduction.results import Results

    plan = make_plan(quick=False)
    res = Results()
    for (variant, task, method), by_seed in entries.items():
        for seed, result in by_seed.items():
            res.add(Job("x", variant, task, method, seed), result)
    return Ctx(plan, res, [], {})


@pytest.mark.parametrize("bfrs, verdict", [((40, 45, 50, 60), "reproduced"), ((40, 55, 50, 60), "partly"),
                                           ((60, 50, 45, 40), "not reproduced")])
def test_v_sweep_verdict_follows_the_numbers(bfrs, verdict) -> None:
    from linn_bench.reproduction.claims import claims

    entries = {}
    for V, b in zip((1, 2, 4, 8), bfrs):
        variant = "paper-10ms" if V == 4 else f"V{V}-10ms"
        entries[(variant, "two_joint", "linn-convex")] = {
            s: _fake(bfr_qd_window=(b + s, b - s), tracking_rmse_final=(1e-3, 1e-3), bfr_qd_onestep_final=(90, 90))
            for s in (0, 1, 2)}
    row = _row(claims(_ctx(entries)), "A larger V")
    assert row["verdict"] == verdict, row
    # one V missing: not testable
    del entries[("V2-10ms", "two_joint", "linn-convex")]
    assert _row(claims(_ctx(entries)), "A larger V")["verdict"] == "not testable"


@pytest.mark.parametrize("rmse, verdict", [(5e-4, "reproduced"), (5e-3, "partly"), (2e-2, "not reproduced")])
def test_e1_tracking_verdict_threshold(rmse, verdict) -> None:
    from linn_bench.reproduction.claims import claims

    entries = {("paper-10ms", "two_joint", "linn"): {s: _fake(tracking_rmse_final=(rmse, rmse / 2)) for s in (0, 1, 2)}}
    assert _row(claims(_ctx(entries)), "E1 (two_joint")["verdict"] == verdict


def test_gain_study_best_point_skips_lost_and_diverged_points() -> None:
    from linn_bench.reproduction.studies import gain_best, gain_rows

    def point(f, kappa, period, rmse, status="ok"):
        key = (f"gain-f{f:g}-k{kappa:g}-zero-{period * 1000:g}ms", "two_joint", "linn")
        return key, {s: _fake(status, tracking_rmse_final=(rmse, rmse), chattering=(0.1, 0.1),
                              bfr_qd_window=(50, 50)) for s in (0, 1, 2)}

    entries = dict([point(1.0, 0.1, 0.01, 8e-3), point(20.0, 0.01, 0.01, 5e-4), point(50.0, 0.01, 0.01, 1.5),
                    point(2000.0, 0.01, 0.001, 1e-4, status="diverged")])
    rows = gain_rows(_ctx(entries))
    assert [r["lost"] for r in rows] == [False, False, True, False]
    best = gain_best(rows)
    assert (best["f"], best["kappa"], best["period"]) == (20.0, 0.01, 0.01)
    assert rows[0]["paper"] and not rows[1]["paper"]


def test_report_renders_every_claim_without_runs(tmp_path: Path) -> None:
    """With no finished run (a budget that ran out at once) every claim still gets its row and a verdict."""
    from linn_bench.reproduction.plan import make_plan
    from linn_bench.reproduction.render import render_report
    from linn_bench.reproduction.results import Results

    plan = make_plan(quick=True)
    res = Results()
    res.planned = len(plan.jobs)
    text = render_report(plan, res, [], {}, [], 1.0, [])
    rows = _claim_rows(text)
    assert len(rows) == 14  # the metric check and the 13 claims of issue 9
    assert all("not testable" in r for r in rows), [r[:80] for r in rows if "not testable" not in r]
    assert "0 of" in text and "time budget ran out" in text


@pytest.mark.slow
def test_reproduce_quick_end_to_end_and_resume(tmp_path: Path) -> None:
    """`reproduce --quick` writes the report, its figures and the per-group timings; a run that an
    earlier command made (as the benchmark sweep would) is read back, not run again, and a second
    reproduce runs nothing."""
    from linn_bench.core import paths

    results = tmp_path / "results"
    before = experiment.run("two_joint", "oracle", 0, {"control.period": 0.01}, duration=3.0, results_dir=results,
                            progress=False)
    result_file = results / before["run_dir"] / "result.json"
    stamp = result_file.stat().st_mtime_ns
    assert main(["reproduce", "--quick", "--results-dir", str(results), "--out-dir", str(tmp_path / "out")]) == 0
    assert result_file.stat().st_mtime_ns == stamp  # read back, not rewritten
    text = (tmp_path / "out" / "REPRODUCTION.md").read_text()
    rows = _claim_rows(text)
    assert len(rows) == 14
    verdicts = [re.match(r"\*\*(.+?)\*\*", line.split("|")[5].strip())[1] for line in rows]
    assert set(verdicts) <= {"reproduced", "partly", "not reproduced", "not testable"}
    assert verdicts[0] == "reproduced"  # the oracle's headline BFRs
    summary = json.loads((tmp_path / "out" / "reproduction" / "summary.json").read_text())
    groups = {g["group"]: g for g in summary["groups"]}
    assert list(groups) == ["paper", "period", "presets", "vsweep", "gains", "refit", "scores", "report"]
    assert all(g["wall_s"] >= 0 and g["load_before"] for g in groups.values())
    assert groups["paper"]["reused_before"] == 1 and groups["paper"]["failed"] == 0
    assert groups["gains"]["reused_within"] >= 1  # the paper-gain point is the paper group's E1 run
    assert groups["refit"]["refits"] == 1 and groups["refit"]["runs"] == 3
    figs = {p.name for p in (tmp_path / "out" / "reproduction").glob("*.png")}
    assert {"fig3_two_joint_E1_tracking.png", "fig4_two_joint_predictions.png", "fig4_two_joint_predictions_1ms.png",
            "fig5_three_joint_tracking.png", "fig6_three_joint_windows.png", "fig_horizon_scan.png",
            "fig_e1_gain_frontier.png", "fig_e4_v_sweep.png"} <= figs
    # every figure a claim names holds, in its title, the number the claim quotes
    from linn_bench.reproduction.figbase import png_text

    for line in rows:
        cells = [x.strip() for x in re.split(r"(?<!\\)\|", line)[1:-1]]
        for link in cells[6].split("<br>"):
            if link != "—":
                name, number = link.split("](reproduction/", 1)[1].split("): ", 1)
                assert number.strip() in png_text(tmp_path / "out" / "reproduction" / name), (name, number)
    assert summary["horizons"] and groups["scores"]["horizon_runs_scanned"] >= 1
    # the refit runs start from the refit checkpoint: their config carries its hash
    warm = [r for key, d in summary["runs"].items() if key.startswith("refit-") for r in d.values()]
    assert warm and all(r["status"] in ("ok", "diverged") for r in warm)
    # a second reproduce reads everything back
    assert main(["reproduce", "--quick", "--results-dir", str(results), "--out-dir", str(tmp_path / "out2")]) == 0
    again = json.loads((tmp_path / "out2" / "reproduction" / "summary.json").read_text())
    for g in again["groups"]:
        if "runs" in g:
            assert g["run_now"] == 0 and g["reused_before"] + g["reused_within"] == g["runs"], g
    assert paths.config_hash(before["config"]) in json.dumps(again["runs"])
