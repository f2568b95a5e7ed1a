"""Paired comparisons over seeds (issue 22, item 5): what a ranking sentence of the leaderboard rests on.

The expected values are computed here from the definitions (the exact binomial tail, the differences
seed by seed), not read back from the code under test.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from linn_bench.reports import paired
from linn_bench.reports.board import default_hash
from linn_bench.reports.leaderboard import write_leaderboard
from linn_bench.reports.scores import FLOOR

PD, ORACLE = [0.05, 0.05], [0.0005, 0.0005]  # geometric means 0.05 and 0.0005: two decades


def _put(root: Path, method: str, seed: int, rmse: list[float], status: str = "ok") -> None:
    chash = default_hash("two_joint", method)
    result = {"task": "two_joint", "method": method, "seed": seed, "status": status, "config_hash": chash,
              "metrics": {"tracking_rmse_final": rmse}, "timing": {"train_s": 1.0, "control_step_us_median": 10.0}}
    folder = root / "runs" / "two_joint" / method / chash / f"seed{seed}"
    folder.mkdir(parents=True)
    (folder / "result.json").write_text(json.dumps(result))


def _score(r: float) -> float:
    """The tracking score of a joint-aggregated RMSE r, from its definition (pd 0.05 → 0, oracle 0.0005 → 100)."""
    return max(FLOOR, 100 * (math.log(0.05) - math.log(r)) / (math.log(0.05) - math.log(0.0005)))


def _board(tmp_path: Path, methods: dict[str, list[float]]) -> str:
    _put(tmp_path, "pd", 0, PD)
    _put(tmp_path, "oracle", 0, ORACLE)
    for method, levels in methods.items():
        for seed, r in enumerate(levels):
            if r is None:
                _put(tmp_path, method, seed, [1.0, 1.0], status="diverged")
            else:
                _put(tmp_path, method, seed, [r, r])
    md, _ = write_leaderboard(tmp_path, "linn-bench leaderboard")
    return md.read_text()


def _row(text: str, method: str) -> list[str]:
    section = text.split("## two_joint")[1].split("## ")[0]
    line = next(l for l in section.splitlines() if l.startswith("| ") and l.split(" | ")[0].strip("| ≈") == method)
    return [c.strip() for c in line.strip("|").split(" | ")]


@pytest.mark.parametrize("n,ahead,expected", [(3, 3, 1 / 8), (5, 5, 1 / 32), (5, 4, 6 / 32), (3, 0, 1.0)])
def test_the_sign_test_is_the_binomial_tail(n, ahead, expected):
    assert paired.sign_test(ahead, n) == pytest.approx(expected)


def test_pairing_separates_a_consistent_small_lead_that_the_unpaired_intervals_hide(tmp_path):
    # seed k is hard or easy for both methods alike: linn leads linn-mlp by 10 % of RMSE on every seed,
    # while the seeds' spread is a factor 4
    levels = [0.001, 0.004, 0.002, 0.0005, 0.003]
    text = _board(tmp_path, {"linn": levels, "linn-mlp": [1.1 * r for r in levels]})
    lead = _score(0.001) - _score(0.0011)  # the same on every seed (a ratio is a constant on the log scale)
    mlp = _row(text, "linn-mlp")
    assert not text.split("## two_joint")[1].count("| ≈ linn-mlp")  # separated: no marker
    assert mlp[3].startswith(f"{-lead:.0f} [") and mlp[3].endswith("best ahead on 5/5")
    finding = next(l for l in text.splitlines() if l.startswith("Highest tracking score"))
    assert "ahead on 5 of 5" in finding and "beyond the seed spread" in finding and "p = 0.031" in finding
    # the unpaired intervals of the two rows overlap (the spread over seeds is larger than the lead)
    lo_linn = float(_row(text, "linn")[2].split("[")[1].split(",")[0])
    hi_mlp = float(mlp[2].split(", ")[1].rstrip("]"))
    assert lo_linn < hi_mlp


def test_an_ordering_the_seeds_do_not_keep_is_marked_within_the_spread(tmp_path):
    text = _board(tmp_path, {"linn": [0.001, 0.004, 0.001], "linn-mlp": [0.002, 0.002, 0.002]})
    assert "| ≈ linn-mlp |" in text  # ahead on 2 of 3 seeds only
    finding = next(l for l in text.splitlines() if l.startswith("Highest tracking score"))
    assert "ahead on 2 of 3" in finding and "within the seed spread" in finding
    assert "≈" in text.split("## Headline")[0]  # the marker is defined in the header


def test_three_seeds_in_order_are_not_called_significant(tmp_path):
    text = _board(tmp_path, {"linn": [0.001, 0.001, 0.001], "linn-mlp": [0.01, 0.01, 0.01]})
    finding = next(l for l in text.splitlines() if l.startswith("Highest tracking score"))
    assert "ahead on 3 of 3" in finding and "not significant at 5 %" in finding and "p = 0.12" in finding


def test_a_diverged_seed_counts_against_its_method_in_the_pairing(tmp_path):
    # linn-mlp is better on two seeds and diverges on the third (scored at the floor)
    text = _board(tmp_path, {"linn": [0.002, 0.002, 0.002], "linn-mlp": [0.001, 0.001, None]})
    mean = (2 * _score(0.001) + FLOOR) / 3
    assert mean < _score(0.002)  # so linn leads on the mean
    row = _row(text, "linn-mlp")
    expected = mean - _score(0.002)
    assert row[3].startswith(f"{expected:.0f} [") and "best ahead on 1/3" in row[3]
    assert "| ≈ linn-mlp" in text


def test_a_seed_independent_best_pairs_with_every_seed(tmp_path):
    _put(tmp_path, "slotine-li", 0, [0.001, 0.001])
    text = _board(tmp_path, {"linn": [0.002, 0.002, 0.002]})
    row = _row(text, "linn")
    assert row[3] == f"{_score(0.002) - _score(0.001):.0f} [{_score(0.002) - _score(0.001):.0f}, " \
                     f"{_score(0.002) - _score(0.001):.0f}], best ahead on 3/3"
    assert _row(text, "slotine-li")[3] == "best" and _row(text, "pd")[3] == "bound"


def _put_family(root: Path, method: str, seed: int, rmse: list[float], overrides: dict) -> None:
    from linn_bench.core import paths
    from linn_bench.experiment import config

    cfg = config.resolve("two_joint", method, overrides)
    chash = paths.config_hash(cfg)
    result = {"task": "two_joint", "method": method, "seed": seed, "status": "ok", "config_hash": chash,
              "config": cfg, "metrics": {"tracking_rmse_final": rmse},
              "timing": {"train_s": 1.0, "control_step_us_median": 10.0}}
    folder = root / "runs" / "two_joint" / method / chash / f"seed{seed}"
    folder.mkdir(parents=True)
    (folder / "result.json").write_text(json.dumps(result))


def test_a_family_of_overrides_is_scored_and_compared_within_itself(tmp_path):
    heavy = {"plant.payload_kg": 1.0}
    for method, r in (("pd", 0.1), ("oracle", 0.001)):
        _put_family(tmp_path, method, 0, [r, r], heavy)
    for seed in range(3):
        _put_family(tmp_path, "linn", seed, [0.01, 0.01], heavy)
    text = _board(tmp_path, {"linn-mlp": [0.004, 0.004, 0.004]})  # the defaults: pd 0.05, oracle 0.0005
    section = text.split("## two_joint")[1].split("\n## ")[0]
    heavy_pd = next(l for l in section.splitlines() if l.startswith("| pd (") and "payload_kg = 1.0" in l)
    assert heavy_pd.split(" | ")[2] == "0"  # pd of the same change scores 0 by construction
    heavy_linn = next(l for l in section.splitlines() if l.startswith("| linn (") and "payload_kg = 1.0" in l)
    # scored against that family's pd 0.1 and oracle 0.001 (not the defaults'), and the best of its family
    assert heavy_linn.split(" | ")[2] == "50 [50, 50]" and heavy_linn.split(" | ")[3] == "best"
    assert _row(text, "linn-mlp")[3] == "best"
    assert "With plant.payload_kg = 1.0:" not in text  # one learned row in that family: nothing to rank
