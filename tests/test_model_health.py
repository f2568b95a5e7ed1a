"""Metrics that show what happened to a model (issue 23, item 5): where its Ĥ stops being positive
definite, which predictions blew up, and the BFR over the predictions that did not."""

from __future__ import annotations

import numpy as np
import pytest

from linn_bench.core.dataset import Dataset
from linn_bench.metrics import episode, identification, simulation
from linn_bench.models.base import ControlModel
from tasks import closed_form


class TwoJoint(ControlModel):
    """two_joint's closed form (eq. (20)), with ``Ĥ`` divided by ``shrink`` where ``q1 > q1_bad``."""

    n_joints = 2

    def __init__(self, shrink: float = 1.0, q1_bad: float = np.inf):
        self.shrink, self.q1_bad = shrink, q1_bad

    def mass_matrix(self, q, qd):
        H = closed_form.two_joint_H(np.asarray(q)[None])[0]
        return H / self.shrink if q[0] > self.q1_bad else H

    def torque(self, q, qd, a, v):
        C = closed_form.two_joint_C(q[None], qd[None])[0]
        return self.mass_matrix(q, qd) @ a + C @ v + closed_form.two_joint_G(q[None])[0] + 0.02 * np.sign(qd)


class Diagonal(ControlModel):
    """``Ĥ = diag(1, cos q1)``: not positive definite where ``cos q1 <= 0``, smallest eigenvalue ``min(1, cos q1)``."""

    n_joints = 2

    def mass_matrix(self, q, qd):
        return np.diag([1.0, np.cos(q[0])])

    def torque(self, q, qd, a, v):
        return self.mass_matrix(q, qd) @ a


def _trajectory(T=300, dt=0.01, seed=0):
    """The true arm driven by random torques about gravity, stepped with the closed form."""
    rng = np.random.default_rng(seed)
    truth = TwoJoint()
    q, qd = np.zeros((T + 1, 2)), np.zeros((T + 1, 2))
    q[0] = [0.3, -0.2]
    tau = rng.normal(0, 3, size=(T, 2)) + closed_form.two_joint_G(np.tile(q[0], (T, 1)))
    for k in range(T):
        sim = simulation.simulate(truth, q[k], qd[k], tau[k:k + 1], dt, 10)
        q[k + 1], qd[k + 1] = sim.q[0], sim.qd[0]
    return q, qd, tau, dt


def test_blown_up_uses_the_stated_bounds():
    qd0 = np.zeros((4, 2))
    qd_hat = np.array([[1.0, 0.0], [0.0, 10.5], [np.nan, 0.0], [0.0, -9.5]])
    # one step of 10 ms: 10 rad/s of change is 1000 rad/s²
    assert episode.blown_up(qd_hat, qd0, 0.01).tolist() == [False, True, True, False]
    assert episode.blown_up(np.array([[99.0, 0.0], [0.0, -101.0], [np.inf, 0.0]])).tolist() == [False, True, True]


def test_robust_bfr_is_the_bfr_of_the_rows_that_did_not_blow_up():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(50, 2))
    x_hat = x + 0.1 * rng.normal(size=(50, 2))
    x_hat[[3, 17]] = 1e6
    blown = np.zeros(50, bool)
    blown[[3, 17]] = True
    keep = ~blown
    by_hand = 100 * (1 - np.linalg.norm(x[keep] - x_hat[keep], axis=0)
                     / np.linalg.norm(x[keep] - x[keep].mean(axis=0), axis=0))
    np.testing.assert_allclose(episode.robust_bfr(x, x_hat, blown), by_hand, rtol=1e-12)
    assert episode.blowup_share(x, blown) == pytest.approx(2 / 50)
    assert episode.robust_bfr(x, x_hat, np.ones(50, bool)) is None


def test_mass_matrix_metrics_against_the_closed_form():
    q1 = np.linspace(0.0, 2 * np.pi, 400, endpoint=False)
    q = np.stack([q1, np.zeros_like(q1)], axis=1)
    out = episode.mass_matrix_metrics(Diagonal(), q, np.zeros_like(q))
    assert out["H_not_pd_share"] == pytest.approx(np.mean(np.cos(q1) <= 0))
    assert out["H_min_eig"] == pytest.approx(np.min(np.minimum(1.0, np.cos(q1))))
    c = np.abs(np.cos(q1))
    assert out["H_cond_median"] == pytest.approx(np.median(np.maximum(1 / c, c)))  # diag(1, cos): max/min of |.|
    truth = episode.mass_matrix_metrics(TwoJoint(), q, np.zeros_like(q))
    H = closed_form.two_joint_H(q)
    assert truth["H_not_pd_share"] == 0.0
    assert truth["H_min_eig"] == pytest.approx(np.linalg.eigvalsh(H)[:, 0].min(), rel=1e-12)


def test_headline_tells_a_model_that_fails_at_a_few_states_from_one_that_predicts_nothing():
    q, qd, tau, dt = _trajectory()
    threshold = np.quantile(q[:-1, 0], 0.97)  # the top 3 % of the states in q1
    bad_rows = q[:-1, 0] > threshold
    few = episode.headline_bfr(TwoJoint(shrink=1e4, q1_bad=threshold), q[:-1], qd[:-1], tau, q[1:], qd[1:], dt, 0.25)
    # where Ĥ is 1e4 times too small, the predicted acceleration is about 1e4 times too large
    assert few["onestep_final_blowup"] == pytest.approx(bad_rows.mean())
    assert min(few["bfr_qd_onestep_final_robust"]) > 99.0
    assert min(few["bfr_qd_onestep_final"]) < 50.0  # the plain BFR is swamped by those few samples
    assert few["H_final_not_pd_share"] == 0.0  # a too-small Ĥ is still positive definite
    truth = episode.headline_bfr(TwoJoint(), q[:-1], qd[:-1], tau, q[1:], qd[1:], dt, 0.25)
    assert truth["onestep_final_blowup"] == 0.0 and truth["window_blowup"] == 0.0
    assert truth["bfr_qd_onestep_final_robust"] == truth["bfr_qd_onestep_final"]
    assert truth["bfr_qd_window_robust"] == truth["bfr_qd_window"]


def test_identification_onestep_counts_blowups_and_scores_the_rest():
    q, qd, tau, dt = _trajectory(T=200, seed=4)
    data = Dataset(t=np.arange(200) * dt, q=0.5 * (q[:-1] + q[1:]), qd=0.5 * (qd[:-1] + qd[1:]),
                   qdd=(qd[1:] - qd[:-1]) / dt, tau=tau, q0=q[:-1], qd0=qd[:-1], q1=q[1:], qd1=qd[1:],
                   segment=np.zeros(200, int), split={"all": [0, 200]}, meta={"dt": dt})
    threshold = np.quantile(q[:-1, 0], 0.95)
    out = identification.onestep_metrics(TwoJoint(shrink=1e4, q1_bad=threshold), data, robust=True)
    assert out["onestep_blowup"] == pytest.approx(np.mean(q[:-1, 0] > threshold))
    assert min(out["bfr_qd_onestep_robust"]) > 99.0 > min(out["bfr_qd_onestep"])
    plain = identification.onestep_metrics(TwoJoint(), data)
    assert set(plain) == {"bfr_q_onestep", "bfr_qd_onestep", "onestep_failed"}  # the keys of before, unchanged
