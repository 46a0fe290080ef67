"""Least-squares functional maps (Eq. 2), plain and Laplacian-commutativity regularized."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rfmnet.errors import ConfigError, ShapeError
from rfmnet.fmap import Spectrum
from rfmnet.fmap.functional import fmap_lstsq, spectral_project


def _randn(*shape: int, seed: int) -> torch.Tensor:
    return torch.randn(*shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)


def test_spectral_project_of_basis_is_identity(random_basis):
    phi, mass = random_basis(50, 10, 0)
    torch.testing.assert_close(spectral_project(phi, phi, mass), torch.eye(10, dtype=phi.dtype))


def test_identity_pair_gives_identity(bumpy):
    spec = bumpy.spectrum.truncate(30)
    ev = spec.evecs
    eye = torch.eye(30, dtype=torch.float64)
    # Features = the eigenvectors themselves (q = k) ...
    torch.testing.assert_close(fmap_lstsq(ev, ev, spec, spec), eye, atol=1e-8, rtol=0)
    # ... or distinct random features (q > k), plain and regularized.
    feat = _randn(ev.shape[0], 48, seed=1)
    torch.testing.assert_close(fmap_lstsq(feat, feat, spec, spec), eye, atol=1e-8, rtol=0)
    C = fmap_lstsq(feat, feat, spec, spec, lambda_reg=1e-2)
    torch.testing.assert_close(C, eye, atol=1e-8, rtol=0)


def test_recovers_known_rectangular_map(random_spectrum):
    spec_x, spec_y = random_spectrum(40, 6, 0), random_spectrum(55, 9, 1)
    C0 = _randn(6, 9, seed=2)
    b = _randn(9, 20, seed=3)  # spectral coefficients on N of 20 features
    feat_y = spec_y.evecs @ b
    feat_x = spec_x.evecs @ (C0 @ b)  # the same features transported to M by C0
    C = fmap_lstsq(feat_x, feat_y, spec_x, spec_y)
    assert C.shape == (6, 9)
    torch.testing.assert_close(C, C0)


def test_regularized_matches_per_row_augmented_lstsq(random_basis):
    phi_x, mass_x = random_basis(30, 5, 4)
    phi_y, mass_y = random_basis(35, 7, 5)
    feat_x, feat_y = _randn(30, 4, seed=6), _randn(35, 4, seed=7)  # q = 4 < ky: needs the prior
    lx = torch.sort(torch.rand(5, dtype=torch.float64) * 10).values
    ly = torch.sort(torch.rand(7, dtype=torch.float64) * 10).values
    mu = 0.3
    spec_x, spec_y = Spectrum(phi_x, lx, mass_x), Spectrum(phi_y, ly, mass_y)
    C = fmap_lstsq(feat_x, feat_y, spec_x, spec_y, lambda_reg=mu)
    a = (phi_x.T * mass_x) @ feat_x  # [5, q]
    b = (phi_y.T * mass_y) @ feat_y  # [7, q]
    ref = np.zeros((5, 7))
    for i in range(5):  # min ||b^T c - a_i||^2 + mu sum_j (ly_j - lx_i)^2 c_j^2
        design = np.vstack([b.T.numpy(), np.sqrt(mu) * np.diag(np.abs((ly - lx[i]).numpy()))])
        target = np.concatenate([a[i].numpy(), np.zeros(7)])
        ref[i] = np.linalg.lstsq(design, target, rcond=None)[0]
    torch.testing.assert_close(C, torch.from_numpy(ref))


def test_batched_equals_unbatched(random_basis):
    bases = [random_basis(25, 6, s) for s in range(3)]
    phi = torch.stack([p for p, _ in bases])
    mass = torch.stack([m for _, m in bases])
    fx, fy = _randn(3, 25, 8, seed=8), _randn(3, 25, 8, seed=9)
    lam = torch.sort(torch.rand(3, 6, dtype=torch.float64), dim=-1).values
    spec = Spectrum(phi, lam, mass)
    for reg in (0.0, 0.1):
        C = fmap_lstsq(fx, fy, spec, spec, lambda_reg=reg)
        assert C.shape == (3, 6, 6)
        for i in range(3):
            one_spec = Spectrum(phi[i], lam[i], mass[i])
            torch.testing.assert_close(C[i], fmap_lstsq(fx[i], fy[i], one_spec, one_spec, reg))


def test_gradcheck_plain_and_regularized(random_basis):
    phi_x, mass_x = random_basis(9, 3, 10)
    phi_y, mass_y = random_basis(8, 4, 11)
    fx = _randn(9, 5, seed=12).requires_grad_()
    fy = _randn(8, 5, seed=13).requires_grad_()
    lx, ly = torch.tensor([0.0, 1.0, 2.5]).double(), torch.tensor([0.0, 0.7, 2.0, 3.0]).double()
    spec_x, spec_y = Spectrum(phi_x, lx, mass_x), Spectrum(phi_y, ly, mass_y)

    def plain(a, b):
        return fmap_lstsq(a, b, spec_x, spec_y)

    def reg(a, b):
        return fmap_lstsq(a, b, spec_x, spec_y, lambda_reg=0.5)

    assert torch.autograd.gradcheck(plain, (fx, fy))
    assert torch.autograd.gradcheck(reg, (fx, fy))


def test_underdetermined_raises_with_advice(random_spectrum):
    spec = random_spectrum(20, 8, 14)
    f = _randn(20, 5, seed=15)
    with pytest.raises(ConfigError, match="underdetermined.*lambda_reg"):
        fmap_lstsq(f, f, spec, spec)
    with pytest.raises(ConfigError, match=">= 0"):
        fmap_lstsq(f, f, spec, spec, lambda_reg=-1.0)
    with pytest.raises(ShapeError, match="feature dimensions"):
        fmap_lstsq(f, _randn(20, 6, seed=16), spec, spec, lambda_reg=1.0)
