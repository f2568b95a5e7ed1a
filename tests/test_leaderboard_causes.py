"""Every row worse than pd on the committed leaderboard is explained once, or says what was tried (issue 22, item 4).

The first test builds the leaderboard from the committed reference; the second checks the data facts
the Menagerie arms' cause quotes (``baselines/explanations.py``): if the Menagerie data preset or the
reference changes (issue 23), it fails, and the cause must be measured again.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

import tasks
from baselines import explanations
from linn_bench.data import get_dataset
from linn_bench.experiment import config
from linn_bench.reports.leaderboard import write_leaderboard

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def committed(tmp_path_factory) -> str:
    results = tmp_path_factory.mktemp("committed")
    shutil.copytree(ROOT / "results" / "reference", results / "reference")
    md, _ = write_leaderboard(results, "linn-bench leaderboard")
    return md.read_text()


def test_every_row_worse_than_pd_links_to_a_cause_written_once(committed: str):
    notes = [line for line in committed.splitlines() if re.match(r"- \*\*.+\*\* tracks joint .* worse than pd", line)]
    assert notes  # the committed results have such rows
    anchors = set(re.findall(r'<a id="(cause-[a-z0-9-]+)"></a>', committed))
    for line in notes:
        links = re.findall(r"\]\(#(cause-[a-z0-9-]+)\)", line)
        assert links and set(links) <= anchors, line  # no row without a cause
    assert "not explained yet" not in committed and "no cause recorded" not in committed
    for cause_id, cause in explanations.CAUSES.items():
        if f"cause-{cause_id}" in anchors:
            assert committed.count(cause.text) == 1  # each cause written once
            assert cause.measured or "tried" in cause.text  # a cause not measured says what was tried


@pytest.mark.parametrize("arm", ["ur5e", "panda", "iiwa14"])
def test_menagerie_training_data_lie_on_one_line_and_the_reference_far_off_it(session_results, arm):
    cfg = config.resolve(arm, "lnn")
    data = get_dataset(arm, cfg["data"], 0, session_results, progress=False)
    train, test = data.part("train").q, data.part("test").q
    corr = np.abs(np.corrcoef(train.T))[np.triu_indices(train.shape[1], 1)]
    assert corr.min() > 0.98  # every pair of joints moves in phase
    centred = train - train.mean(0)
    sv = np.linalg.svd(centred, compute_uv=False)
    assert sv[0] ** 2 / (sv ** 2).sum() > 0.99  # one direction holds the data
    ref = tasks.SinusoidReference.build(train.shape[1], **{k: cfg["reference"][k] for k in
                                                           ("offset", "amplitude", "omega", "phase")})
    q_ref = ref.sample(np.arange(0.0, cfg["episode"]["duration"], 0.01))[0]

    def nearest(points: np.ndarray) -> np.ndarray:
        return np.sqrt(((points[:, None, :] - train[None, ::2, :]) ** 2).sum(-1)).min(axis=1)

    d_ref, d_test = nearest(q_ref), nearest(test[::2])
    assert np.median(d_ref) > 0.6 and np.median(d_ref) > 10 * np.median(d_test)  # rad
