"""Sinkhorn soft maps: normalization, permutation recovery, reference values, guard, gradients."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rfmnet.errors import ConfigError
from rfmnet.fmap.functional import normalized_cost, pairwise_sq_dist, sinkhorn, sinkhorn_naive


def _feats(m: int, q: int, seed: int, dtype=torch.float64) -> torch.Tensor:
    return torch.randn(m, q, generator=torch.Generator().manual_seed(seed), dtype=dtype)


def _numpy_reference(x: np.ndarray, y: np.ndarray, sigma: float, n_iter: int) -> np.ndarray:
    """Exp-domain Sinkhorn written independently: rows, columns, ..., final rows."""
    d = ((x[:, None, :] - y[None, :, :]) ** 2).sum(-1)
    K = np.exp(-(d / d.mean()) / (2 * sigma**2))
    for _ in range(n_iter):
        K = K / K.sum(1, keepdims=True)
        K = K / K.sum(0, keepdims=True)
    return K / K.sum(1, keepdims=True)


def test_pairwise_sq_dist_exact_and_offset_robust():
    x, y = _feats(6, 3, 0), _feats(4, 3, 1)
    brute = ((x[:, None] - y[None]) ** 2).sum(-1)
    torch.testing.assert_close(pairwise_sq_dist(x, y), brute)
    # A large common offset must not cost precision (features are centred first): without
    # centring, float32 |x|^2 + |y|^2 - 2 x.y would be off by ~0.5 here.
    x32, y32 = x.float() + 1e3, y.float() + 1e3
    exact = ((x32.double()[:, None] - y32.double()[None]) ** 2).sum(-1)
    torch.testing.assert_close(pairwise_sq_dist(x32, y32).double(), exact, atol=1e-4, rtol=1e-4)


def test_normalized_cost_has_unit_mean():
    c = normalized_cost(_feats(9, 4, 0), _feats(7, 4, 1))
    assert float(c.mean()) == pytest.approx(1.0, rel=1e-12)


@pytest.mark.parametrize("n_iter", [0, 1, 3, 10])
@pytest.mark.parametrize("sigma", [0.1, 0.5])
def test_matches_independent_reference(n_iter: int, sigma: float):
    x, y = _feats(7, 3, 2), _feats(5, 3, 3)
    P = sinkhorn(x, y, sigma=sigma, n_iter=n_iter)
    ref = _numpy_reference(x.numpy(), y.numpy(), sigma, n_iter)
    torch.testing.assert_close(P, torch.from_numpy(ref), rtol=1e-9, atol=1e-12)


def test_rows_sum_to_one_and_columns_balanced():
    x, y = _feats(40, 8, 4, torch.float32), _feats(40, 8, 5, torch.float32)
    P = sinkhorn(x, y)
    assert P.shape == (40, 40)
    assert bool((P >= 0).all())
    torch.testing.assert_close(P.sum(-1), torch.ones(40), atol=1e-5, rtol=0)
    # Ten rounds do not converge at sigma = 0.1 (no convergence check, as in the authors' code),
    # but the columns are far better balanced than with a plain row softmax (0 rounds).
    P0 = sinkhorn(x, y, n_iter=0)
    assert float((P.sum(0) - 1).abs().max()) < 0.25 * float((P0.sum(0) - 1).abs().max())


def test_rectangular_rows_sum_to_one():
    P = sinkhorn(_feats(13, 5, 6), _feats(29, 5, 7))
    assert P.shape == (13, 29)
    torch.testing.assert_close(P.sum(-1), torch.ones(13, dtype=torch.float64))


def test_identical_separated_features_give_identity_and_permutations():
    x = _feats(60, 32, 8)
    P = sinkhorn(x, x)
    torch.testing.assert_close(P, torch.eye(60, dtype=torch.float64), atol=1e-8, rtol=0)
    perm = torch.randperm(60, generator=torch.Generator().manual_seed(0))
    Pp = sinkhorn(x, x[perm])  # vertex i of M is vertex argsort(perm)[i] of N
    torch.testing.assert_close(Pp.argmax(-1), torch.argsort(perm))
    assert float(Pp.max(-1).values.min()) > 1 - 1e-8


def test_invariant_to_feature_scale_and_translation():
    x, y = _feats(10, 4, 9), _feats(12, 4, 10)
    P = sinkhorn(x, y)
    torch.testing.assert_close(sinkhorn(3.7 * x + 2.0, 3.7 * y + 2.0), P)


def test_collapsed_features_give_uniform_map_and_finite_gradient():
    x = torch.ones(5, 3, dtype=torch.float64, requires_grad=True)
    y = torch.ones(4, 3, dtype=torch.float64, requires_grad=True)
    P = sinkhorn(x, y)
    torch.testing.assert_close(P, torch.full((5, 4), 0.25, dtype=torch.float64))
    (P * torch.arange(20.0, dtype=torch.float64).view(5, 4)).sum().backward()
    assert torch.isfinite(x.grad).all() and torch.isfinite(y.grad).all()


def test_batched_equals_unbatched():
    x = torch.stack([_feats(8, 3, s) for s in range(3)])
    y = torch.stack([_feats(6, 3, 10 + s) for s in range(3)])
    P = sinkhorn(x, y)
    assert P.shape == (3, 8, 6)
    for b in range(3):
        torch.testing.assert_close(P[b], sinkhorn(x[b], y[b]))


def test_gradcheck_float64():
    x = _feats(4, 2, 11).requires_grad_()
    y = _feats(3, 2, 12).requires_grad_()
    assert torch.autograd.gradcheck(lambda a, b: sinkhorn(a, b, sigma=0.5), (x, y))
    assert torch.autograd.gradcheck(lambda a, b: sinkhorn_naive(a, b, 0.3, 4), (x, y))


def test_invalid_sigma():
    with pytest.raises(ConfigError, match="sigma"):
        sinkhorn(_feats(3, 2, 0), _feats(3, 2, 1), sigma=0.0)
