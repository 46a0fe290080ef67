"""Least-squares functional maps (Eq. 2), plain and Laplacian-commutativity regularized."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rfmnet.errors import ConfigError
from rfmnet.fmap.functional import fmap_lstsq, spectral_project


def _randn(*shape: int, seed: int) -> torch.Tensor:
    return torch.randn(*shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)


def test_spectral_project_of_basis_is_identity(random_basis):
    phi, mass = random_basis(50, 10, 0)
    torch.testing.assert_close(spectral_project(phi, phi, mass), torch.eye(10, dtype=phi.dtype))


def test_identity_pair_gives_identity(bumpy):
    ev, mass = bumpy.evecs[:, :30], bumpy.mass
    eye = torch.eye(30, dtype=torch.float64)
    # Features = the eigenvectors themselves (q = k) ...
    torch.testing.assert_close(fmap_lstsq(ev, ev, ev, ev, mass, mass), eye, atol=1e-8, rtol=0)
    # ... or distinct random features (q > k), plain and regularized.
    feat = _randn(ev.shape[0], 48, seed=1)
    torch.testing.assert_close(fmap_lstsq(feat, feat, ev, ev, mass, mass), eye, atol=1e-8, rtol=0)
    lam = bumpy.evals[:30]
    C = fmap_lstsq(feat, feat, ev, ev, mass, mass, lam, lam, lambda_reg=1e-2)
    torch.testing.assert_close(C, eye, atol=1e-8, rtol=0)


def test_recovers_known_rectangular_map(random_basis):
    phi_x, mass_x = random_basis(40, 6, 0)
    phi_y, mass_y = random_basis(55, 9, 1)
    C0 = _randn(6, 9, seed=2)
    b = _randn(9, 20, seed=3)  # spectral coefficients on N of 20 features
    feat_y = phi_y @ b
    feat_x = phi_x @ (C0 @ b)  # the same features transported to M by C0
    C = fmap_lstsq(feat_x, feat_y, phi_x, phi_y, mass_x, mass_y)
    assert C.shape == (6, 9)
    torch.testing.assert_close(C, C0)


def test_regularized_matches_per_row_augmented_lstsq(random_basis):
    phi_x, mass_x = random_basis(30, 5, 4)
    phi_y, mass_y = random_basis(35, 7, 5)
    feat_x, feat_y = _randn(30, 4, seed=6), _randn(35, 4, seed=7)  # q = 4 < ky: needs the prior
    lx = torch.sort(torch.rand(5, dtype=torch.float64) * 10).values
    ly = torch.sort(torch.rand(7, dtype=torch.float64) * 10).values
    mu = 0.3
    C = fmap_lstsq(feat_x, feat_y, phi_x, phi_y, mass_x, mass_y, lx, ly, lambda_reg=mu)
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
    for reg in (0.0, 0.1):
        C = fmap_lstsq(fx, fy, phi, phi, mass, mass, lam, lam, lambda_reg=reg)
        assert C.shape == (3, 6, 6)
        for i in range(3):
            one = fmap_lstsq(fx[i], fy[i], phi[i], phi[i], mass[i], mass[i], lam[i], lam[i], reg)
            torch.testing.assert_close(C[i], one)


def test_gradcheck_plain_and_regularized(random_basis):
    phi_x, mass_x = random_basis(9, 3, 10)
    phi_y, mass_y = random_basis(8, 4, 11)
    fx = _randn(9, 5, seed=12).requires_grad_()
    fy = _randn(8, 5, seed=13).requires_grad_()
    lx, ly = torch.tensor([0.0, 1.0, 2.5]).double(), torch.tensor([0.0, 0.7, 2.0, 3.0]).double()

    def plain(a, b):
        return fmap_lstsq(a, b, phi_x, phi_y, mass_x, mass_y)

    def reg(a, b):
        return fmap_lstsq(a, b, phi_x, phi_y, mass_x, mass_y, lx, ly, lambda_reg=0.5)

    assert torch.autograd.gradcheck(plain, (fx, fy))
    assert torch.autograd.gradcheck(reg, (fx, fy))


def test_underdetermined_raises_with_advice(random_basis):
    phi, mass = random_basis(20, 8, 14)
    f = _randn(20, 5, seed=15)
    with pytest.raises(ConfigError, match="underdetermined.*lambda_reg"):
        fmap_lstsq(f, f, phi, phi, mass, mass)
    with pytest.raises(ConfigError, match="evals"):
        fmap_lstsq(f, f, phi, phi, mass, mass, lambda_reg=1.0)
    with pytest.raises(ConfigError, match=">= 0"):
        fmap_lstsq(f, f, phi, phi, mass, mass, lambda_reg=-1.0)
