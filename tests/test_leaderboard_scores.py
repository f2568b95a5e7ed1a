"""The leaderboard's scores, intervals and headline tables on synthetic result trees."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from linn_bench.cli import main
from linn_bench.reports import scores
from linn_bench.reports.board import default_hash
from linn_bench.reports.leaderboard import write_leaderboard

JOINTS = {"two_joint": 2, "three_joint": 3, "ur5e": 6, "panda": 7, "iiwa14": 7}
PD, ORACLE = 0.05, 0.0005  # per-joint RMSE of the bounds (times a joint factor)
_HASHES: dict[tuple[str, str], str] = {}


def _rmse(task: str, level: float) -> list[float]:
    return [level * (1 + 0.5 * j) for j in range(JOINTS[task])]


def _put(root: Path, task: str, method: str, seed: int, rmse: list[float], status: str = "ok",
         bfr: float | None = 90.0, nmse: float | None = 0.01) -> None:
    key = (task, method)
    if key not in _HASHES:
        _HASHES[key] = default_hash(task, method)
    n = JOINTS[task]
    result = {"task": task, "method": method, "seed": seed, "status": status, "config_hash": _HASHES[key],
              "metrics": {"tracking_rmse_final": rmse, "bfr_qd_onestep_final": None if bfr is None else [bfr] * n},
              "timing": {"train_s": 2.0, "control_step_us_median": 20.0},
              "identification": None if nmse is None else {"test_tau_nmse": [nmse] * n, "test_tau_mse": [nmse] * n}}
    folder = root / "runs" / task / method / _HASHES[key] / f"seed{seed}"
    folder.mkdir(parents=True)
    (folder / "result.json").write_text(json.dumps(result))


def _bounds(root: Path, task: str) -> None:
    _put(root, task, "pd", 0, _rmse(task, PD), bfr=None, nmse=None)
    _put(root, task, "oracle", 0, _rmse(task, ORACLE), bfr=99.9, nmse=None)


def _linn(level: float) -> list[float]:
    return [level, 4 * level]


def _geomean(xs: list[float]) -> float:
    return math.prod(xs) ** (1 / len(xs))


def _score(rmse: list[float], task: str) -> float:
    """The tracking score of one seed, computed here from its definition."""
    r, lo, hi = _geomean(rmse), _geomean(_rmse(task, PD)), _geomean(_rmse(task, ORACLE))
    return max(-100.0, 100 * (math.log(lo) - math.log(r)) / (math.log(lo) - math.log(hi)))


def _csv(path: Path) -> dict[tuple[str, str], dict[str, str]]:
    with open(path, newline="") as fh:
        return {(r["task"], r["method"]): r for r in csv.DictReader(fh)}


def _headline(md: Path, title: str) -> dict[str, list[str]]:
    """The rows of one headline table, by method: [mean?, cells by arm...]."""
    lines = md.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith(f"### {title}"))
    out = {}
    for line in lines[start + 1:]:
        if line.startswith("##"):
            break
        if line.startswith("| ") and not line.startswith("| ---"):
            cells = [c.strip() for c in line.strip("|").split(" | ")]
            out[cells[0]] = cells[1:]
    return out


@pytest.fixture
def two_arms(tmp_path: Path) -> Path:
    for task in ("two_joint", "three_joint"):
        _bounds(tmp_path, task)
    for seed, level in enumerate((0.004, 0.002, 0.001)):  # a joint profile unlike the bounds': the aggregate matters
        _put(tmp_path, "two_joint", "linn", seed, _linn(level), bfr=80.0 + 5 * seed,
             nmse=0.01 * (seed + 1))
    _put(tmp_path, "three_joint", "linn", 0, _rmse("three_joint", 0.003))
    return tmp_path


def test_the_bounds_score_0_and_100_and_a_method_between_scores_the_formula(two_arms: Path) -> None:
    md, table = write_leaderboard(two_arms, "linn-bench leaderboard")
    rows = _csv(table)
    assert float(rows[("two_joint", "pd")]["tracking_score_mean"]) == pytest.approx(0.0, abs=1e-9)
    assert float(rows[("two_joint", "oracle")]["tracking_score_mean"]) == pytest.approx(100.0)
    expected = np.mean([_score(_linn(lv), "two_joint") for lv in (0.004, 0.002, 0.001)])
    assert 0 < expected < 100
    assert float(rows[("two_joint", "linn")]["tracking_score_mean"]) == pytest.approx(expected)
    assert float(rows[("two_joint", "linn")]["bfr_qd_onestep_final_joint_mean_mean"]) == pytest.approx(85.0)
    assert float(rows[("two_joint", "linn")]["test_tau_nmse_joint_mean_mean"]) == pytest.approx(0.02)
    head = _headline(md, "Tracking score")
    assert head["pd"][1:] == ["0", "0"] and head["oracle"][1:] == ["100", "100"]
    assert head["linn"][1].startswith(f"{expected:.0f} [")
    assert list(head) == ["method", "oracle", "linn", "pd"]  # sorted by the mean score over arms
    # a one-decade better RMSE than pd on every joint, with pd and the oracle two decades apart: 50
    assert _score(_rmse("two_joint", PD / 10), "two_joint") == pytest.approx(50.0)


def test_a_diverged_seed_lowers_the_score_and_is_counted(two_arms: Path) -> None:
    _, table = write_leaderboard(two_arms, "x")
    before = float(_csv(table)[("two_joint", "linn")]["tracking_score_mean"])
    _put(two_arms, "two_joint", "linn", 3, [9e9, 9e9], status="diverged")
    md, table = write_leaderboard(two_arms, "x")
    row = _csv(table)[("two_joint", "linn")]
    after = float(row["tracking_score_mean"])
    finished = [_score(_linn(lv), "two_joint") for lv in (0.004, 0.002, 0.001)]
    assert after == pytest.approx((sum(finished) + scores.FLOOR) / 4) and after < before
    assert row["tracking_score_n"] == "4" and row["tracking_score_n_diverged"] == "1"
    assert float(row["tracking_score_lo"]) <= after <= float(row["tracking_score_hi"])
    assert _headline(md, "Tracking score")["linn"][1].endswith("(1/4 div.)")
    assert "4 (1 diverged)" in md.read_text()
    # the identification score stays over the seeds that finished
    assert float(row["bfr_qd_onestep_final_joint_mean_n"]) == 3


def test_a_one_seed_method_says_so_instead_of_showing_a_spread(two_arms: Path) -> None:
    md, table = write_leaderboard(two_arms, "x")
    row = _csv(table)[("three_joint", "linn")]
    assert row["tracking_score_n"] == "1" and row["tracking_score_lo"] == row["tracking_score_hi"] == ""
    cell = _headline(md, "Tracking score")["linn"][2]
    assert cell == f"{_score(_rmse('three_joint', 0.003), 'three_joint'):.0f} (1 seed)" and "[" not in cell
    assert _headline(md, "Identification score")["linn"][1] == "90.0 (1 seed)"
    assert _headline(md, "Tracking score")["pd"][2] == "0"  # seed-independent: one value, no tag


def test_the_headline_fits_in_120_characters_with_five_arms(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    for task in JOINTS:
        _bounds(tmp_path, task)
        for method in ("linn", "linn-mlp", "linn-aug", "linn-convex", "linn-offline", "lnn", "delan"):
            for seed in range(3):
                _put(tmp_path, task, method, seed, _rmse(task, float(rng.uniform(3e-4, 0.2))),
                     bfr=float(rng.uniform(0, 100)), nmse=float(10 ** rng.uniform(-6, 0)))
        _put(tmp_path, task, "slotine-li", 0, _rmse(task, 0.001), nmse=None)
    _put(tmp_path, "panda", "linn-offline", 3, _rmse("panda", 0.01), status="diverged")
    md, _ = write_leaderboard(tmp_path, "x")
    text = md.read_text()
    head = text[text.index("## Headline"):text.index("## two_joint")]
    tables = [line for line in head.splitlines() if line.startswith("|")]
    assert len(tables) == 4 * (2 + 10)  # four tables, ten methods each
    assert max(len(line) for line in tables) <= 120, max(tables, key=len)
    assert list(_headline(md, "Tracking score")["method"][1:]) == list(JOINTS)


def test_the_bootstrap_interval_contains_the_mean_and_is_reproducible(two_arms: Path) -> None:
    values = [3.0, 7.0, 8.0, 15.0, 1.0]
    lo, hi = scores.bootstrap(values)
    assert lo < np.mean(values) < hi and (lo, hi) == scores.bootstrap(values)
    rng = np.random.default_rng(scores.RNG_SEED)  # the definition: percentile interval of resampled means
    means = np.asarray(values)[rng.integers(0, 5, size=(scores.N_RESAMPLES, 5))].mean(axis=1)
    assert (lo, hi) == pytest.approx(tuple(np.percentile(means, [2.5, 97.5])))
    assert scores.bootstrap([4.0]) == (4.0, 4.0)
    _, table = write_leaderboard(two_arms, "x")
    first = table.read_bytes()
    row = _csv(table)[("two_joint", "linn")]
    assert float(row["tracking_score_lo"]) < float(row["tracking_score_mean"]) < float(row["tracking_score_hi"])
    _, table = write_leaderboard(two_arms, "x")
    assert table.read_bytes() == first


def test_arm_and_method_views_leave_the_main_files_and_keep_the_bounds(two_arms: Path, capsys) -> None:
    md, table = write_leaderboard(two_arms, "x")
    main_md, main_csv = md.read_bytes(), table.read_bytes()
    assert (two_arms / "leaderboard.png").read_bytes()[:4] == b"\x89PNG"
    assert main(["leaderboard", "--method", "linn", "--results-dir", str(two_arms)]) == 0
    assert main(["leaderboard", "--arm", "three_joint", "--results-dir", str(two_arms)]) == 0
    assert md.read_bytes() == main_md and table.read_bytes() == main_csv
    view = _csv(two_arms / "leaderboard.method-linn.csv")
    assert set(view) == {("two_joint", "linn"), ("three_joint", "linn")}
    assert view[("two_joint", "linn")]["tracking_score_mean"] == _csv(table)[("two_joint", "linn")]["tracking_score_mean"]
    assert (two_arms / "leaderboard.method-linn.png").is_file()
    arm = _csv(two_arms / "leaderboard.arm-three_joint.csv")
    assert {t for t, _ in arm} == {"three_joint"} and "LEADERBOARD.arm-three_joint.md" in capsys.readouterr().out
    assert main(["leaderboard", "--arm", "nowhere", "--results-dir", str(two_arms)]) == 2


def test_the_joint_csv_has_one_row_per_joint_with_intervals(two_arms: Path) -> None:
    write_leaderboard(two_arms, "x")
    with open(two_arms / "leaderboard_joints.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    linn = [r for r in rows if (r["task"], r["method"]) == ("two_joint", "linn")]
    assert [r["joint"] for r in linn] == ["1", "2"] and all(r["n_seeds"] == "3" for r in linn)
    j2 = [lv * 4 for lv in (0.004, 0.002, 0.001)]
    assert float(linn[1]["tracking_rmse_final_mean"]) == pytest.approx(np.mean(j2))
    assert float(linn[1]["tracking_rmse_final_lo"]) <= np.mean(j2) <= float(linn[1]["tracking_rmse_final_hi"])
    assert linn[1]["tracking_rmse_final_status"] == "ok"
    assert len([r for r in rows if r["task"] == "three_joint"]) == 3 * 3  # pd, oracle, linn × 3 joints
