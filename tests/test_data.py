"""Datasets: consistency with the true inverse dynamics, determinism, caching and storage."""

from __future__ import annotations

import numpy as np
import pytest

import tasks
from linn_bench.core.errors import UsageError
from linn_bench.data import Dataset, get_dataset, resolve_data_config
from linn_bench.data import collect as collect_mod

A = np.array([2.9, 0.76, 0.87, 3.04, 0.87])
G = 9.8


def two_joint_inverse(q, qd, qdd):
    """Eq. (20) written out here, independently of the package, with its Coulomb friction."""
    c2, s2 = np.cos(q[:, 1]), np.sin(q[:, 1])
    h11 = A[0] + A[1] + 2 * A[2] * c2
    h12 = A[1] + A[2] * c2
    c_1 = -A[2] * s2 * (2 * qd[:, 0] * qd[:, 1] + qd[:, 1] ** 2)
    c_2 = A[2] * s2 * qd[:, 0] ** 2
    g2 = A[4] * G * np.cos(q[:, 0] + q[:, 1])
    g1 = A[3] * G * np.cos(q[:, 0]) + g2
    tau1 = h11 * qdd[:, 0] + h12 * qdd[:, 1] + c_1 + g1 + 0.02 * np.sign(qd[:, 0])
    tau2 = h12 * qdd[:, 0] + A[1] * qdd[:, 1] + c_2 + g2 + 0.02 * np.sign(qd[:, 1])
    return np.stack([tau1, tau2], axis=1)


@pytest.fixture(scope="module")
def datasets(session_results):
    out = {}
    for task, preset in (("two_joint", "paper"), ("two_joint", "workspace"), ("three_joint", "paper"),
                         ("three_joint", "identifiable")):
        out[(task, preset)] = get_dataset(task, {"preset": preset}, 0, session_results, progress=False)
    return out


def _rel_rms(err: np.ndarray, tau: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(err ** 2, axis=0)) / np.sqrt(np.mean(tau ** 2, axis=0))


def test_two_joint_sizes_split_and_ranges(datasets):
    for preset in ("paper", "workspace"):
        ds = datasets[("two_joint", preset)]
        assert ds.n_samples == 5000 and ds.split == {"train": [0, 4000], "test": [4000, 5000]}
        r = ds.meta["ranges"]
        np.testing.assert_allclose(r["q_min"], ds.q.min(axis=0))
        np.testing.assert_allclose(r["qd_max"], ds.qd.max(axis=0))
    paper = datasets[("two_joint", "paper")]
    assert paper.meta["restarts"] > 0  # the paper's signal spins the arm up: restarts are needed
    assert np.max(np.abs(paper.qd0)) <= 15.0 + 1e-9
    levels = np.asarray(resolve_data_config("two_joint", {})["levels"])
    for j in range(2):
        assert set(np.unique(paper.tau[:, j])) <= set(levels[j])


def test_three_joint_paper_is_five_closed_loop_periods_all_for_training(datasets):
    """Section 4.2: 5,000 samples of five trajectories train; a sixth (T = 12 s) is the held-out test."""
    ds = datasets[("three_joint", "paper")]
    assert ds.n_samples == 6200
    assert [e["samples"] for e in ds.meta["episodes"]] == [500, 700, 1000, 1300, 1500, 1200]
    assert ds.split == {"train": [0, 5000], "test": [5000, 6200]}
    assert len(ds.segments()) == 6
    # no dither: the logged torque is the PD + nominal-gravity law, a smooth function of time
    assert np.max(np.abs(np.diff(ds.tau[:500], axis=0))) < 5.0


def test_three_joint_identifiable_is_dithered_with_t15_as_test(datasets):
    ds = datasets[("three_joint", "identifiable")]
    assert [e["samples"] for e in ds.meta["episodes"]] == [500, 700, 1000, 1300, 1500]
    assert ds.split == {"train": [0, 3500], "test": [3500, 5000]}
    assert np.max(np.abs(np.diff(ds.tau[:500, 1]))) > 15.0  # the ±10 N m dither on joint 2


@pytest.mark.parametrize("preset,tolerance", [("paper", 0.02), ("workspace", 1e-3)])
def test_two_joint_true_inverse_dynamics_reproduces_the_torques(datasets, preset, tolerance):
    """q, qd, qdd and tau are consistent: eq. (20) at the midpoint state gives back the held torque.

    The stated tolerance is the RMS error relative to the torques' RMS: the midpoint pairing is
    second-order accurate, so its error grows with the velocities (|qd| up to 15 rad/s in the paper
    preset), and MuJoCo's friction is a soft constraint rather than an exact sgn(qd).
    """
    ds = datasets[("two_joint", preset)]
    err = two_joint_inverse(ds.q, ds.qd, ds.qdd) - ds.tau
    assert np.all(_rel_rms(err, ds.tau) < tolerance)


@pytest.mark.parametrize("preset", ["paper", "identifiable"])
def test_three_joint_mujoco_inverse_dynamics_reproduces_the_torques(datasets, preset):
    ds = datasets[("three_joint", preset)]
    physics = tasks.load("three_joint", "track").physics
    pred = np.empty_like(ds.tau)
    for i in range(ds.n_samples):
        physics.set_state_qqd(ds.q[i], ds.qd[i])
        pred[i] = physics.mass_matrix() @ ds.qdd[i] + physics.bias() + 0.02 * np.sign(ds.qd[i])
    # Stated tolerance: RMS error below 0.3 % of the torques' RMS (the soft friction near qd = 0 and the
    # second-order midpoint pairing under the PRBS dither are what is left).
    assert np.all(_rel_rms(pred - ds.tau, ds.tau)[1:] < 3e-3)
    assert np.sqrt(np.mean((pred - ds.tau)[:, 0] ** 2)) < 0.02  # joint 1 carries tiny torques


def test_segments_are_contiguous(datasets):
    ds = datasets[("two_joint", "paper")]
    for seg in ds.segments():
        np.testing.assert_array_equal(ds.q1[seg][:-1], ds.q0[seg][1:])


def test_same_seed_same_dataset_and_other_seed_differs():
    cfg = resolve_data_config("two_joint", {"n_samples": 300, "n_train": 200})
    a = collect_mod.collect("two_joint", cfg, seed=5)
    b = collect_mod.collect("two_joint", cfg, seed=5)
    c = collect_mod.collect("two_joint", cfg, seed=6)
    for field in ("q", "qd", "qdd", "tau"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert not np.array_equal(a.tau, c.tau)


def test_second_request_is_served_from_the_cache(tmp_path, monkeypatch):
    cfg = {"n_samples": 200, "n_train": 150}
    first = get_dataset("two_joint", cfg, 1, tmp_path, progress=False, record=False)

    def fail(*args, **kwargs):
        raise AssertionError("collected again")

    monkeypatch.setattr(collect_mod, "collect", fail)
    second = get_dataset("two_joint", cfg, 1, tmp_path, progress=False)
    np.testing.assert_array_equal(first.tau, second.tau)
    assert second.meta["config"]["n_samples"] == 200


def test_storage_is_plain_npz_with_json(tmp_path):
    cfg = resolve_data_config("two_joint", {"n_samples": 100, "n_train": 80})
    ds = collect_mod.collect("two_joint", cfg, seed=2)
    ds.save(tmp_path / "d.npz")
    with np.load(tmp_path / "d.npz", allow_pickle=False) as npz:
        assert npz["tau"].dtype == np.float64
    back = Dataset.load(tmp_path / "d.npz")
    np.testing.assert_array_equal(back.qdd, ds.qdd)
    assert back.meta["seed"] == 2 and back.split == {"train": [0, 80], "test": [80, 100]}
    assert set(back.meta["versions"]) >= {"python", "numpy", "mujoco", "dm-control"}
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="cannot read dataset"):
        Dataset.load(tmp_path / "bad.npz")


def test_bad_data_configuration_is_a_usage_error():
    with pytest.raises(UsageError, match="choose from: paper, workspace"):
        resolve_data_config("two_joint", {"preset": "chirp"})
    with pytest.raises(UsageError, match="allowed:"):
        resolve_data_config("three_joint", {"levels": [1, 2]})


def test_collection_episodes_are_recorded(tmp_path):
    from linn_bench.sim.recording import read_episode

    get_dataset("two_joint", {"n_samples": 120, "n_train": 100}, 0, tmp_path, progress=False)
    mcaps = list((tmp_path / "datasets" / "two_joint").glob("*/episode0.mcap"))
    assert len(mcaps) == 1
    episode = read_episode(mcaps[0])
    assert episode.channels["/command"]["tau"].shape[1] == 2
    assert len(episode.channels["/joint_state"]["t"]) >= 120
