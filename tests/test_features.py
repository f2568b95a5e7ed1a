"""Feature maps: torch and NumPy versions agree, eq. (21) by hand, and the dictionary spans three_joint."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from linn_bench.core.errors import UsageError
from linn_bench.models import analytic
from linn_bench.models import features as feat

CASES = [("eq21", 2), ("augmented", 2), ("eq21", 3), ("augmented", 3), ("dictionary", 3)]


@pytest.mark.parametrize("name,n", CASES)
def test_torch_and_numpy_agree(name: str, n: int) -> None:
    rng = np.random.default_rng(0)
    q, qd = rng.uniform(-3, 3, (20, n)), rng.uniform(-4, 4, (20, n))
    batch = feat.torch_features(name, torch.as_tensor(q), torch.as_tensor(qd))
    dims = feat.dims(name, n)
    for i in range(20):
        one = feat.numpy_features(name, q[i], qd[i])
        assert set(one) == set(feat.PARTS)
        for part in feat.PARTS:
            assert one[part].shape == (dims[part],)
            np.testing.assert_allclose(batch[part][i].numpy(), one[part], rtol=0, atol=1e-15)


def test_eq21_by_hand() -> None:
    q, qd = np.array([0.3, -1.2]), np.array([2.0, -0.5])
    phi = feat.numpy_features("eq21", q, qd)
    c, s = np.cos(q), np.sin(q)
    np.testing.assert_allclose(phi["H"], [0.3, -1.2, c[0], c[1], s[0], s[1]])
    np.testing.assert_allclose(phi["C"], [2.0 * c[0], -0.5 * c[1], 2.0 * s[0], -0.5 * s[1]])
    np.testing.assert_allclose(phi["G"], [c[0], c[1], s[0], s[1], c[0] ** 2, c[1] ** 2, s[0] ** 2, s[1] ** 2])
    np.testing.assert_allclose(phi["F"], [2.0, -0.5, 1.0, -1.0])
    aug = feat.numpy_features("augmented", q, qd)
    np.testing.assert_allclose(aug["C"][4:8], [2.0 * c[0], 2.0 * c[1], -0.5 * c[0], -0.5 * c[1]])
    np.testing.assert_allclose(aug["G"][-4:], [s[0] * s[0], s[0] * s[1], s[1] * s[0], s[1] * s[1]])


def _span_residual(phi: np.ndarray, target: np.ndarray) -> float:
    """Largest residual of the best affine fit of ``target`` (N, m) on ``phi`` (N, d)."""
    A = np.hstack([phi, np.ones((len(phi), 1))])
    coef, *_ = np.linalg.lstsq(A, target, rcond=None)
    return float(np.abs(A @ coef - target).max())


def test_dictionary_spans_three_joint() -> None:
    """Every entry of the true H, C and G is affine in the dictionary (zero residual)."""
    rng = np.random.default_rng(1)
    q, qd = rng.uniform(-np.pi, np.pi, (400, 3)), rng.uniform(-3, 3, (400, 3))
    phi = feat.torch_features("dictionary", torch.as_tensor(q), torch.as_tensor(qd))
    H, C, G = analytic.H("three_joint", q), analytic.C("three_joint", q, qd), analytic.G("three_joint", q)
    assert _span_residual(phi["H"].numpy(), H.reshape(400, -1)) < 1e-10
    assert _span_residual(phi["C"].numpy(), C.reshape(400, -1)) < 1e-10
    assert _span_residual(phi["G"].numpy(), G) < 1e-10
    # ...and eq. (21) does not span it (the dictionary is needed).
    eq21 = feat.torch_features("eq21", torch.as_tensor(q), torch.as_tensor(qd))
    assert _span_residual(eq21["H"].numpy(), H.reshape(400, -1)) > 1e-3


def test_augmented_spans_eq20_but_eq21_does_not() -> None:
    rng = np.random.default_rng(2)
    q, qd = rng.uniform(-np.pi, np.pi, (300, 2)), rng.uniform(-3, 3, (300, 2))
    G = analytic.G("two_joint", q)
    Cqd = np.einsum("bij,bj->bi", analytic.C("two_joint", q, qd), qd)
    for name, spans in (("augmented", True), ("eq21", False)):
        phi = {k: v.numpy() for k, v in feat.torch_features(name, torch.as_tensor(q), torch.as_tensor(qd)).items()}
        # C qd is affine in the products phi_C,k qd_b.
        prod = (phi["C"][:, :, None] * qd[:, None, :]).reshape(300, -1)
        res = max(_span_residual(phi["G"], G), _span_residual(prod, Cqd))
        assert (res < 1e-10) == spans, (name, res)


def test_bad_names() -> None:
    with pytest.raises(UsageError, match="choose from"):
        feat.dims("cubic", 2)
    with pytest.raises(UsageError, match="three_joint"):
        feat.dims("dictionary", 2)
