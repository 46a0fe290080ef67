"""Fixtures for the functional-map tests: tiny meshes with their eigenpairs.

The eigenpairs are computed here with a private helper (cotan Laplacian + lumped vertex areas +
shift-invert ``eigsh``) so that these tests do not depend on the geometry package.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import potpourri3d as pp3d
import pytest
import scipy.sparse as sp
import torch
import trimesh
from scipy.sparse.linalg import eigsh
from scipy.spatial.transform import Rotation

from rfmnet.fmap.spectrum import Spectrum
from rfmnet.geometry.normalize import normalize


@dataclass
class Spectral:
    """A mesh with its first k eigenpairs (torch float64)."""

    verts: np.ndarray  # [V, 3]
    faces: np.ndarray  # [F, 3]
    evals: torch.Tensor  # [k]
    evecs: torch.Tensor  # [V, k], mass-orthonormal
    mass: torch.Tensor  # [V]

    @property
    def spectrum(self) -> Spectrum:
        """The eigenpairs and areas as the fmap functions take them."""
        return Spectrum(self.evecs, self.evals, self.mass)


def eigenpairs(verts: np.ndarray, faces: np.ndarray, k: int) -> Spectral:
    """First ``k`` eigenpairs of ``L phi = lam A phi`` (cotan Laplacian, lumped areas)."""
    lap = pp3d.cotan_laplacian(verts, faces, denom_eps=1e-10)
    area = pp3d.vertex_areas(verts, faces)
    area = area + 1e-8 * area.mean()
    shifted = lap + 1e-8 * sp.identity(len(verts))
    evals, evecs = eigsh(shifted, k, M=sp.diags(area), sigma=1e-8, v0=np.ones(len(verts)))
    order = np.argsort(evals)
    return Spectral(
        verts,
        faces,
        torch.from_numpy(np.clip(evals[order], 0.0, None)),
        torch.from_numpy(np.ascontiguousarray(evecs[:, order])),
        torch.from_numpy(area),
    )


def bumpy_ellipsoid(subdivisions: int = 3, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A unit-area icosphere stretched to an ellipsoid with random smooth bumps (no symmetry)."""
    mesh = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    rng = np.random.default_rng(seed)
    dirs = rng.normal(size=(6, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    amp = rng.uniform(0.1, 0.3, size=6)
    bumps = (amp * np.exp(-((v[:, None, :] - dirs[None]) ** 2).sum(-1) / 0.3)).sum(1)  # [V]
    v = v * (1.0 + bumps)[:, None] * np.array([1.0, 0.8, 0.6])
    v, _, _ = normalize(v, f)
    return v, f


def heat_kernel_signature(evals: torch.Tensor, evecs: torch.Tensor, n: int = 16) -> torch.Tensor:
    """``HKS(x, t) = sum_i exp(-lam_i t) phi_i(x)^2``, ``t = logspace(-2, 0, n)``: ``[V, n]``."""
    t = torch.logspace(-2, 0, n, dtype=evals.dtype)
    return evecs.square() @ torch.exp(-evals[:, None] * t[None, :])


@pytest.fixture(scope="session")
def bumpy() -> Spectral:
    """Bumpy ellipsoid, 642 vertices, 60 eigenpairs."""
    v, f = bumpy_ellipsoid()
    return eigenpairs(v, f, 60)


@pytest.fixture(scope="session")
def bumpy_moved(bumpy: Spectral) -> tuple[Spectral, torch.Tensor]:
    """The bumpy ellipsoid rigidly rotated with its vertices shuffled, and the true map.

    Returns:
        ``(shape, gt)`` with ``gt [V]`` long: vertex ``i`` of ``bumpy`` is vertex ``gt[i]`` here.
    """
    rng = np.random.default_rng(1)
    rot = Rotation.random(random_state=2).as_matrix()
    perm = rng.permutation(len(bumpy.verts))  # new vertex r is old vertex perm[r]
    inv = np.argsort(perm)
    verts = (bumpy.verts @ rot.T)[perm]
    faces = inv[bumpy.faces]
    return eigenpairs(verts, faces, bumpy.evals.numel()), torch.from_numpy(inv)


def _mass_orthonormal_basis(n_verts: int, k: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Random ``Phi [V, k]`` and ``mass [V]`` (float64) with ``Phi^T diag(mass) Phi = I``."""
    gen = torch.Generator().manual_seed(seed)
    mass = torch.rand(n_verts, generator=gen, dtype=torch.float64) + 0.5
    q, _ = torch.linalg.qr(torch.randn(n_verts, k, generator=gen, dtype=torch.float64))
    return q / mass.sqrt()[:, None], mass


def _random_spectrum(n_verts: int, k: int, seed: int) -> Spectrum:
    """The basis of :func:`_mass_orthonormal_basis` with ascending random eigenvalues (0 first)."""
    phi, mass = _mass_orthonormal_basis(n_verts, k, seed)
    gen = torch.Generator().manual_seed(seed + 1000)
    evals = torch.sort(torch.rand(k, generator=gen, dtype=torch.float64)).values * 10
    evals[0] = 0.0
    return Spectrum(phi, evals, mass)


@pytest.fixture(scope="session")
def random_basis():
    """Factory ``(n_verts, k, seed) -> (Phi [V, k], mass [V])``, mass-orthonormal, float64."""
    return _mass_orthonormal_basis


@pytest.fixture(scope="session")
def random_spectrum():
    """Factory ``(n_verts, k, seed) -> Spectrum``: ``random_basis`` with random eigenvalues."""
    return _random_spectrum


@pytest.fixture(scope="session")
def hks():
    """Factory ``(evals [k], evecs [V, k]) -> HKS [V, 16]``."""
    return heat_kernel_signature


@pytest.fixture(scope="session")
def eigen():
    """Factory ``(verts [V, 3], faces [F, 3], k) -> Spectral``."""
    return eigenpairs
