"""Leaderboard aggregation on synthetic result files."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import pytest

from linn_bench.core.errors import UsageError
from linn_bench.reports.leaderboard import write_leaderboard


def _result(task: str, method: str, seed: int, status: str = "ok", rmse: list | None = None,
            bfr: list | None = None, train_s: float | None = 1.0, us: float = 10.0) -> dict:
    return {
        "task": task, "method": method, "seed": seed, "status": status,
        "diverged_at_s": 3.2 if status == "diverged" else None, "config": {},
        "metrics": {"tracking_rmse": rmse, "tracking_rmse_final": rmse, "eps_max": [40.0, 5.0],
                    "bfr_qd_onestep_final": bfr, "bfr_q_onestep_final": bfr},
        "timing": {"train_s": train_s, "episode_wall_s": 2.0, "control_step_us_median": us,
                   "control_step_us_p99": 2 * us},
        "files": {},
    }


def _put(root: Path, result: dict) -> None:
    folder = root / "runs" / result["task"] / result["method"] / f"seed{result['seed']}"
    folder.mkdir(parents=True)
    (folder / "result.json").write_text(json.dumps(result))


def _sample_std(xs: list[float]) -> float:
    mean = sum(xs) / len(xs)
    return math.sqrt(sum((x - mean) ** 2 for x in xs) / (len(xs) - 1))


@pytest.fixture
def results(tmp_path: Path) -> Path:
    _put(tmp_path, _result("two_joint", "linn", 0, rmse=[0.001, 0.004], bfr=[90.0, 80.0], us=10.0))
    _put(tmp_path, _result("two_joint", "linn", 1, rmse=[0.002, 0.006], bfr=[92.0, 70.0], us=14.0))
    _put(tmp_path, _result("two_joint", "linn", 2, rmse=[0.006, 0.008], bfr=[94.0, 60.0], us=30.0))
    _put(tmp_path, _result("two_joint", "linn", 3, status="diverged", rmse=[9e9, 9e9], bfr=[0.0, 0.0], us=1e6))
    _put(tmp_path, _result("two_joint", "pd", 0, rmse=[0.05, 0.07], bfr=None, train_s=None, us=2.0))
    _put(tmp_path, _result("three_joint", "linn", 0, rmse=[0.01, 0.02, 0.03], bfr=[50.0, 91.4, 89.4]))
    return tmp_path


def _rows(csv_path: Path) -> dict[tuple[str, str], dict[str, str]]:
    with open(csv_path, newline="") as fh:
        return {(r["task"], r["method"]): r for r in csv.DictReader(fh)}


def test_mean_std_exclude_diverged(results: Path) -> None:
    md, table = write_leaderboard(results, "linn-bench leaderboard", every=True)
    assert md == results / "LEADERBOARD.all.md" and table == results / "leaderboard.all.csv"  # beside the main table
    rows = _rows(table)
    linn = rows[("two_joint", "linn")]
    assert linn["n_seeds"] == "4" and linn["n_diverged"] == "1"
    j1 = [0.001, 0.002, 0.006]
    assert float(linn["tracking_rmse_final_j1_mean"]) == pytest.approx(sum(j1) / 3)
    assert float(linn["tracking_rmse_final_j1_std"]) == pytest.approx(_sample_std(j1))
    assert float(linn["tracking_rmse_final_j2_mean"]) == pytest.approx(0.006)
    assert float(linn["tracking_rmse_final_j2_std"]) == pytest.approx(0.002)
    assert float(linn["bfr_qd_onestep_final_j2_mean"]) == pytest.approx(70.0)
    assert float(linn["control_step_us_median_mean"]) == pytest.approx(18.0)  # the 1e6 µs diverged run is out
    assert float(linn["control_step_us_median_std"]) == pytest.approx(_sample_std([10.0, 14.0, 30.0]))


def test_nulls_and_single_seeds(results: Path) -> None:
    md, table = write_leaderboard(results, "linn-bench leaderboard", every=True)
    rows = _rows(table)
    pd = rows[("two_joint", "pd")]
    assert pd["bfr_qd_onestep_final_j1_mean"] == "" and pd["train_s_mean"] == "" and pd["train_s_n"] == "0"
    assert pd["tracking_rmse_final_j1_std"] == ""  # one seed: no sample std
    three = rows[("three_joint", "linn")]
    assert float(three["bfr_qd_onestep_final_j3_mean"]) == pytest.approx(89.4)
    assert rows[("two_joint", "pd")]["tracking_rmse_final_j3_mean"] == ""

    text = md.read_text()
    assert "linn-bench leaderboard" in text and "cores" in text and "excluded" in text
    line = next(l for l in text.splitlines() if l.startswith("| two_joint | pd "))
    assert "—" in line and "0.05 / 0.07" in line
    line = next(l for l in text.splitlines() if l.startswith("| two_joint | linn "))
    assert "0.003 ± 0.002646 / 0.006 ± 0.002" in line
    assert "| 4 | 1 |" in line


def test_no_results_is_usage_error(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="no result files"):
        write_leaderboard(tmp_path, "linn-bench leaderboard")


def test_broken_result_is_skipped_with_one_warning(tmp_path: Path, capsys) -> None:
    folder = tmp_path / "runs" / "two_joint" / "linn" / "seed0"
    folder.mkdir(parents=True)
    (folder / "result.json").write_text("{not json")
    with pytest.raises(UsageError, match="none of the 1 result files"):
        write_leaderboard(tmp_path, "linn-bench leaderboard")
    assert capsys.readouterr().err.count("skipping") == 1
    _put(tmp_path, _result("two_joint", "pd", 0, rmse=[0.05, 0.07]))
    write_leaderboard(tmp_path, "linn-bench leaderboard", every=True)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "skipping" in err[0] and "linn/seed0/result.json" in err[0]
    assert set(_rows(tmp_path / "leaderboard.all.csv")) == {("two_joint", "pd")}


def _put_new(root: Path, result: dict, chash: str) -> None:
    folder = root / "runs" / result["task"] / result["method"] / chash / f"seed{result['seed']}"
    folder.mkdir(parents=True)
    (folder / "result.json").write_text(json.dumps({**result, "config_hash": chash}))


def test_configurations_are_never_averaged_and_the_default_view_shows_yours_and_the_reference_defaults(
        tmp_path: Path) -> None:
    from linn_bench.core import paths
    from linn_bench.experiment import config

    default = paths.config_hash(config.resolve("two_joint", "linn"))
    for seed, rmse in enumerate((0.001, 0.003)):
        _put_new(tmp_path, _result("two_joint", "linn", seed, rmse=[rmse, rmse]), default)
    for seed in range(2):  # runs of yours of another configuration: shown, never averaged with the default
        _put_new(tmp_path, _result("two_joint", "linn", seed, rmse=[0.5, 0.5]), "0123456789")
    # the reference's runs of another configuration: left out of the default view
    _put_new(tmp_path / "reference", _result("two_joint", "linn", 0, rmse=[0.7, 0.7]), "fedcba9876")
    # the earlier layout, with a stored config equal to the default: the same group
    old = _result("two_joint", "linn", 2, rmse=[0.002, 0.002])
    old["config"] = config.resolve("two_joint", "linn")
    _put(tmp_path, old)
    md, table = write_leaderboard(tmp_path, "linn-bench leaderboard")
    rows = {r["config_hash"]: r for r in csv.DictReader(open(table))}
    assert set(rows) == {default, "0123456789"} and rows[default]["n_seeds"] == "3"
    assert float(rows[default]["tracking_rmse_final_j1_mean"]) == pytest.approx(0.002)
    assert float(rows["0123456789"]["tracking_rmse_final_j1_mean"]) == pytest.approx(0.5)
    assert {r["origin"] for r in rows.values()} == {"yours"}
    text = md.read_text()
    assert default in text and "Not shown: 1 other configuration(s) of the reference" in text
    _, table = write_leaderboard(tmp_path, "linn-bench leaderboard --all", every=True)
    rows = {r["config_hash"]: r for r in csv.DictReader(open(table))}
    assert set(rows) == {default, "0123456789", "fedcba9876"}
    assert rows["fedcba9876"]["origin"] == "reference"
    _, table = write_leaderboard(tmp_path, "x", config="0123456789")
    assert [r["config_hash"] for r in csv.DictReader(open(table))] == ["0123456789"]
    with pytest.raises(UsageError, match="no result files of configuration"):
        write_leaderboard(tmp_path, "x", config="0000000000")


def test_seed_independent_methods_show_one_value(tmp_path: Path) -> None:
    for seed in range(3):
        _put(tmp_path, _result("two_joint", "pd", seed, rmse=[0.05, 0.07], train_s=None, us=2.0 + seed))
    md, table = write_leaderboard(tmp_path, "x", every=True)
    line = next(l for l in md.read_text().splitlines() if l.startswith("| two_joint | pd "))
    assert "3, seed-independent" in line and "0.05 / 0.07 |" in line and "± 0 " not in line
    assert "3 ± 1" in line  # timing still varies from run to run and keeps its spread
    assert next(csv.DictReader(open(table)))["seed_independent"] == "True"


def _failed(seed: int, at_s: float, rmse: list, legacy: bool = False) -> dict:
    result = _result("two_joint", "linn-aug", seed, rmse=rmse, bfr=None)
    reason = "forward model failed: learned H is singular at q = [1e145, 2e146]"
    if legacy:  # an older file: zeros, and the failure under sim_failed_*
        result["metrics"].update(bfr_qd_onestep_final=[0.0, 0.0], bfr_q_onestep_final=[0.0, 0.0], sim_failed_at_s=at_s, sim_failure=reason)
    else:
        result["metrics"]["failures"] = {"bfr_qd_onestep_final": {"at_s": at_s, "reason": reason},
                                         "bfr_q_onestep_final": {"at_s": at_s, "reason": reason}}
    return result


def _md_row(md: Path, task: str, method: str) -> list[str]:
    for line in md.read_text().splitlines():
        cells = [c.strip() for c in line.strip("|").split(" | ")]
        if cells[:2] == [task, method]:
            return cells
    raise AssertionError(f"no row {task} {method}")


# The legacy convention (zeros + sim_failed_at_s) only ever marked bfr_*_sim, which left the
# leaderboard in issue 9; the failure convention is tested on the headline column that replaced it.
@pytest.mark.parametrize("legacy", [False])
def test_a_failed_metric_is_never_a_number(tmp_path: Path, legacy: bool) -> None:
    _put(tmp_path, _failed(0, 3.58, [0.001, 0.002], legacy))
    md, table = write_leaderboard(tmp_path, "linn-bench leaderboard", every=True)
    assert "From 1 result file (" in md.read_text()
    header = _md_row(md, "task", "method")
    cell = _md_row(md, "two_joint", "linn-aug")[header.index("BFR q̇, one step, final model (%)")]
    assert cell == "failed at 3.58 s (singular Ĥ)"
    row = _rows(table)[("two_joint", "linn-aug")]
    assert row["bfr_qd_onestep_final_status"] == "failed" and row["bfr_qd_onestep_final_n_failed"] == "1"
    assert row["bfr_qd_onestep_final_failure"] == "failed at 3.58 s (singular Ĥ)"
    assert row["bfr_qd_onestep_final_j1_mean"] == "" and row["bfr_qd_onestep_final_j1_n"] == "0"  # no 0 for a failure
    assert row["tracking_rmse_final_status"] == "ok"


def test_partly_failed_mean_is_over_the_others(tmp_path: Path) -> None:
    _put(tmp_path, _failed(0, 3.58, [0.001, 0.002]))
    _put(tmp_path, _result("two_joint", "linn-aug", 1, rmse=[0.001, 0.002], bfr=[90.0, 80.0]))
    _put(tmp_path, _result("two_joint", "linn-aug", 2, rmse=[0.001, 0.002], bfr=[94.0, 60.0]))
    _put(tmp_path, _result("two_joint", "pd", 0, rmse=[0.05, 0.07], bfr=None, train_s=None))
    md, table = write_leaderboard(tmp_path, "linn-bench leaderboard", every=True)
    assert "From 4 result files" in md.read_text()
    header = _md_row(md, "task", "method")
    cell = _md_row(md, "two_joint", "linn-aug")[header.index("BFR q̇, one step, final model (%)")]
    assert cell.endswith("(failed in 1/3 seeds at 3.58 s: singular Ĥ)") and cell.startswith("92 ± 2.828 / 70 ± 14.14")
    row = _rows(table)[("two_joint", "linn-aug")]
    assert row["bfr_qd_onestep_final_status"] == "partly failed" and float(row["bfr_qd_onestep_final_j1_mean"]) == pytest.approx(92.0)
    assert row["bfr_qd_onestep_final_j1_n"] == "2"
    pd = _rows(table)[("two_joint", "pd")]
    assert pd["bfr_qd_onestep_final_status"] == "n/a" and pd["bfr_qd_onestep_final_failure"] == ""
    assert _md_row(md, "two_joint", "pd")[header.index("BFR q̇, one step, final model (%)")] == "—"


def test_pipes_in_a_reason_do_not_break_the_table(tmp_path: Path) -> None:
    result = _result("two_joint", "linn", 0, rmse=[0.001, 0.002], bfr=None)
    result["metrics"]["failures"] = {"bfr_qd_sim": {"at_s": 1.0, "reason": "custom | reason"}}
    _put(tmp_path, result)
    md, _ = write_leaderboard(tmp_path, "linn-bench leaderboard", every=True)
    line = next(l for l in md.read_text().splitlines() if l.startswith("| two_joint"))
    assert line.count(" | ") == len(_md_row(md, "task", "method")) - 1
