"""The packaged DeLaN character dataset: it loads, splits as the authors do, and is self-consistent."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from linn_bench.data.external import load_delan_character, load_delan_character_truth


@pytest.fixture(scope="module")
def data():
    return load_delan_character()


def test_license_travels_with_the_data():
    text = resources.files("linn_bench.data.external").joinpath("LICENSE.delan").read_text()
    assert "MIT License" in text and "Michael Lutter" in text


def test_twenty_characters_each_a_segment(data):
    segs = data.segments()
    assert len(segs) == 20
    assert len(data.meta["labels"]) == 20 and len(set(data.meta["labels"])) == 20
    assert [s.stop - s.start for s in segs] == data.meta["lengths"]


def test_split_is_the_authors(data):
    assert data.n_samples == 2913 and data.n_joints == 2
    assert data.split == {"train": [0, 2913 - 454], "test": [2913 - 454, 2913]}
    test_labels = data.meta["labels"][-3:]
    assert test_labels == ["e", "v", "q"]
    assert data.part("test").n_samples == 454
    assert data.dt == pytest.approx(0.04)


def test_shifted_states_within_a_character(data):
    for seg in data.segments():
        np.testing.assert_array_equal(data.q1[seg][:-1], data.q[seg][1:])
        np.testing.assert_array_equal(data.qd1[seg][:-1], data.qd[seg][1:])
        np.testing.assert_array_equal(data.q0[seg], data.q[seg])
        np.testing.assert_allclose(np.diff(data.t[seg]), 0.04, atol=1e-9)


def test_tau_is_the_sum_of_its_stored_terms(data):
    truth = load_delan_character_truth()
    tau = np.einsum("nij,nj->ni", truth["mass_matrix"], data.qdd) + truth["c"] + truth["g"]
    np.testing.assert_allclose(tau, data.tau, rtol=0, atol=1e-9)


def test_stored_terms_match_the_closed_form_model(data):
    """The README's closed form (an independent statement of the arm), to the 4 printed digits."""
    q1, q2 = data.q[:, 0], data.q[:, 1]
    truth = load_delan_character_truth()
    h11 = 1.3727 + np.cos(q2)
    h12 = 0.5176 + 0.5 * np.cos(q2)
    np.testing.assert_allclose(truth["mass_matrix"][:, 0, 0], h11, atol=1e-3)
    np.testing.assert_allclose(truth["mass_matrix"][:, 0, 1], h12, atol=1e-3)
    np.testing.assert_allclose(truth["mass_matrix"][:, 1, 1], 0.5176, atol=1e-3)
    g = np.stack([2.625 * np.cos(q1) + 1.5 * np.cos(q1 + q2), 1.5 * np.cos(q1 + q2)], axis=1)
    np.testing.assert_allclose(truth["g"], g, atol=1e-3)
