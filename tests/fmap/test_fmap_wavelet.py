"""Wavelet filtering of functional maps (Eq. 6) and the soft-map functional map (Eq. 4)."""

from __future__ import annotations

import pytest
import torch

from rfmnet.errors import ShapeError
from rfmnet.fmap.functional import (
    fmap_from_soft_map,
    meyer_filters,
    sinkhorn,
    wavelet_filter,
    wavelet_weights,
)


def _randn(*shape: int, seed: int) -> torch.Tensor:
    return torch.randn(*shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)


def _sorted_evals(k: int, scale: float, seed: int) -> torch.Tensor:
    ev = torch.sort(torch.rand(k, generator=torch.Generator().manual_seed(seed))).values
    ev = ev.double() * scale
    ev[0] = 0.0
    return ev


def test_weights_equal_the_sum_form_of_eq6():
    lx, ly = _sorted_evals(12, 40.0, 0), _sorted_evals(9, 55.0, 1)
    C = _randn(12, 9, seed=2)
    gx, gy = meyer_filters(lx), meyer_filters(ly)
    ref = sum(torch.diag(gx[s]) @ C @ torch.diag(gy[s]) for s in range(6))
    torch.testing.assert_close(wavelet_filter(C, lx, ly), ref)
    ref_wav = sum(torch.diag(gx[s]) @ C @ torch.diag(gy[s]) for s in range(1, 6))
    torch.testing.assert_close(wavelet_filter(C, lx, ly, include_scaling=False), ref_wav)


def test_same_spectrum_gives_unit_diagonal_and_keeps_identity():
    lam = _sorted_evals(30, 120.0, 3)
    W = wavelet_weights(lam, lam)
    torch.testing.assert_close(torch.diagonal(W), torch.ones(30, dtype=torch.float64))
    torch.testing.assert_close(W, W.T)
    assert float(W.max()) <= 1 + 1e-12 and float(W.min()) >= 0
    eye = torch.eye(30, dtype=torch.float64)
    torch.testing.assert_close(wavelet_filter(eye, lam, lam), eye)
    # Far-apart frequencies share no band: the filter damps off-diagonal high-low coupling.
    assert float(W[0, -1]) == 0.0


def test_without_scaling_function_constant_mode_is_removed():
    lam = _sorted_evals(10, 20.0, 4)
    W = wavelet_weights(lam, lam, include_scaling=False)
    assert float(W[0, 0]) == 0.0


def test_batched_equals_unbatched():
    lx = torch.stack([_sorted_evals(8, 10.0 * (s + 1), s) for s in range(3)])
    ly = torch.stack([_sorted_evals(7, 12.0 * (s + 1), 10 + s) for s in range(3)])
    C = _randn(3, 8, 7, seed=5)
    Cw = wavelet_filter(C, lx, ly, n_scales=4)
    for b in range(3):
        torch.testing.assert_close(Cw[b], wavelet_filter(C[b], lx[b], ly[b], n_scales=4))


def test_shape_mismatch_raises():
    with pytest.raises(ShapeError, match="C"):
        wavelet_filter(torch.eye(4), torch.ones(4), torch.ones(5))


def test_soft_map_identity_gives_identity(bumpy):
    spec = bumpy.spectrum.truncate(20)
    P = torch.eye(spec.n_verts, dtype=torch.float64)
    torch.testing.assert_close(
        fmap_from_soft_map(P, spec, spec), torch.eye(20, dtype=torch.float64)
    )


def test_soft_map_of_permutation_matches_dense_formula(random_spectrum):
    spec_x, spec_y = random_spectrum(20, 5, 6), random_spectrum(15, 4, 7)
    P = torch.softmax(_randn(20, 15, seed=8), dim=-1)
    ref = spec_x.evecs.T @ torch.diag(spec_x.mass) @ P @ spec_y.evecs
    torch.testing.assert_close(fmap_from_soft_map(P, spec_x, spec_y), ref)
    with pytest.raises(ShapeError, match="P"):
        fmap_from_soft_map(P.T, spec_x, spec_y)


def test_gradcheck_wavelet_fmap(random_spectrum):
    spec_x, spec_y = random_spectrum(6, 3, 9), random_spectrum(5, 3, 10)
    lx, ly = torch.tensor([0.0, 1.0, 2.0]).double(), torch.tensor([0.0, 1.5, 2.2]).double()
    fx = _randn(6, 2, seed=11).requires_grad_()
    fy = _randn(5, 2, seed=12).requires_grad_()

    def fn(a, b):
        P = sinkhorn(a, b, sigma=0.5, n_iter=5)
        return wavelet_filter(fmap_from_soft_map(P, spec_x, spec_y), lx, ly)

    assert torch.autograd.gradcheck(fn, (fx, fy))
