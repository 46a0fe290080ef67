"""Laplacians, the truncated eigenbasis and the spectral descriptors, against an independent
dense implementation written here (cotan weights + barycentric lumped mass, ``scipy.linalg.eigh``).
"""

from __future__ import annotations

import logging

import numpy as np
import pytest
import scipy.linalg
import scipy.sparse as sp
import torch
import trimesh

from rfmnet.errors import ShapeError
from rfmnet.geometry import eigen as eigen_mod
from rfmnet.geometry.descriptors import DESCRIPTOR_DIMS, hks, hks_times, wks
from rfmnet.geometry.eigen import eigendecomposition
from rfmnet.geometry.laplacian import MASS_EPS, laplacian_and_mass
from rfmnet.geometry.normalize import normalize
from rfmnet.geometry.preprocess import PreprocessConfig, preprocess_arrays

K = 50


def asymmetric_blob(subdivisions: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """642 vertices at subdivisions=3, no symmetry (so no repeated eigenvalues)."""
    m = trimesh.creation.icosphere(subdivisions)
    v = np.asarray(m.vertices, dtype=np.float64)
    x, y, z = v.T
    r = 1 + 0.25 * np.sin(2 * x + 0.5) * np.cos(y) + 0.15 * z**3 + 0.1 * np.exp(-4 * (x - 0.7) ** 2)
    return v * r[:, None] * np.array([1.6, 1.0, 0.8]), np.asarray(m.faces, dtype=np.int64)


def reference_cotan(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dense cotan stiffness ``L [V, V]`` (PSD, ``L_ij = -(cot a + cot b) / 2``) and barycentric
    mass ``[V]`` (a third of the incident triangle areas), written from the formulas."""
    n = len(verts)
    L = np.zeros((n, n))
    mass = np.zeros(n)
    for tri in faces:
        for c in range(3):  # corner c, opposite edge (i, j)
            k, i, j = tri[c], tri[(c + 1) % 3], tri[(c + 2) % 3]
            e1, e2 = verts[i] - verts[k], verts[j] - verts[k]
            cot = e1 @ e2 / np.linalg.norm(np.cross(e1, e2))
            L[i, j] -= cot / 2
            L[j, i] -= cot / 2
            L[i, i] += cot / 2
            L[j, j] += cot / 2
        area = np.linalg.norm(
            np.cross(verts[tri[1]] - verts[tri[0]], verts[tri[2]] - verts[tri[0]])
        )
        mass[tri] += area / 6  # (area / 2) / 3
    return L, mass


@pytest.fixture(scope="module")
def blob_unit():
    v, f = asymmetric_blob()
    v, _, _ = normalize(v, f)
    return v, f


@pytest.fixture(scope="module")
def dense_reference(blob_unit):
    v, f = blob_unit
    L, mass = reference_cotan(v, f)
    mass = mass + MASS_EPS * mass.mean()
    evals, evecs = scipy.linalg.eigh(L, np.diag(mass), subset_by_index=[0, K + 5])
    return L, mass, evals, evecs


def test_laplacian_and_mass_match_the_formulas(blob_unit, dense_reference):
    v, f = blob_unit
    L_ref, mass_ref, _, _ = dense_reference
    L, mass = laplacian_and_mass(v, f)
    assert sp.issparse(L) and L.shape == (len(v), len(v))
    # potpourri3d computes cotangents from edge lengths: agreement to ~2e-7 of the largest entry
    np.testing.assert_allclose(L.toarray(), L_ref, atol=1e-6 * np.abs(L_ref).max())
    np.testing.assert_allclose(mass, mass_ref, rtol=1e-10)
    assert abs(mass.sum() - 1.0) < 1e-6  # unit area
    np.testing.assert_allclose(L @ np.ones(len(v)), 0.0, atol=1e-9)  # constants in the kernel


def test_first_50_eigenpairs_match_dense_eigh(blob_unit, dense_reference):
    v, f = blob_unit
    _, mass_ref, evals_ref, evecs_ref = dense_reference
    L, mass = laplacian_and_mass(v, f)
    evals, evecs = eigendecomposition(L, mass, K)
    assert evals.shape == (K,) and evecs.shape == (len(v), K)
    assert abs(evals[0]) < 1e-8 and (evals >= 0).all()
    np.testing.assert_allclose(evals[1:], evals_ref[1:K], rtol=1e-4)
    gram = evecs.T @ (mass[:, None] * evecs)
    np.testing.assert_allclose(gram, np.eye(K), atol=1e-8)
    # phi_0 is the constant 1 / sqrt(area) = 1 (up to sign)
    np.testing.assert_allclose(np.abs(evecs[:, 0]), 1.0, rtol=1e-6)
    # every well-separated eigenvector is the reference one up to sign
    rel_gap = (
        np.minimum(np.diff(evals_ref[: K + 1])[1:], np.diff(evals_ref[:K])) / evals_ref[1:K]
    )  # gap to both neighbours, for 1..K-1
    overlap = np.abs(np.einsum("vk,v,vk->k", evecs[:, 1:K], mass_ref, evecs_ref[:, 1:K]))
    separated = rel_gap > 1e-3
    assert separated.sum() > 30
    np.testing.assert_allclose(overlap[separated], 1.0, atol=1e-4)


def test_eigenbasis_is_the_same_bit_for_bit_in_every_call(blob_unit):
    # ARPACK's start vector is seeded: scipy's default (a fresh random vector per call) gave
    # eigenvalues 3e-12 and eigenvectors 6e-10 apart between two runs on a HUMANS mesh
    L, mass = laplacian_and_mass(*blob_unit)
    first, second = eigendecomposition(L, mass, K), eigendecomposition(L, mass, K)
    assert np.array_equal(first[0], second[0]) and np.array_equal(first[1], second[1])


def test_unit_sphere_spectrum(tmp_path):
    """Unit-area sphere: lambda_l = 4 pi l (l + 1) with multiplicity 2l + 1 (l <= 2), for the
    mesh Laplacian and the point-cloud Laplacian of a jittered sphere (jitter breaks the
    icosahedral symmetry, whose exact multiplicities Lanczos may under-count)."""
    m = trimesh.creation.icosphere(3)
    rng = np.random.default_rng(0)
    v = np.asarray(m.vertices) + 0.01 * rng.normal(size=(len(m.vertices), 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    expected = 4 * np.pi * np.array([0] + [2] * 3 + [6] * 5)
    cfg = PreprocessConfig(k=9, gradients=False)
    mesh = preprocess_arrays(v, np.asarray(m.faces), cfg)
    cloud = preprocess_arrays(v, None, cfg)
    np.testing.assert_allclose(mesh.evals[1:], expected[1:], rtol=0.03)
    np.testing.assert_allclose(cloud.evals[1:], expected[1:], rtol=0.06)
    assert cloud.evals[0] < 1e-3 and mesh.evals[0] < 1e-3


def test_point_cloud_laplacian_path(blob_unit, dense_reference):
    v, _ = blob_unit
    L, mass = laplacian_and_mass(v, np.zeros((0, 3), np.int64), n_neighbors=20)
    assert L.shape == (len(v), len(v)) and (mass > 0).all()
    np.testing.assert_allclose((L - L.T).toarray(), 0.0, atol=1e-12)
    np.testing.assert_allclose(L @ np.ones(len(v)), 0.0, atol=1e-8)
    assert abs(mass.sum() - 1.0) < 0.05  # the cloud of a unit-area surface is ~unit area
    evals, evecs = eigendecomposition(L, mass, 10)
    gram = evecs.T @ (mass[:, None] * evecs)
    np.testing.assert_allclose(gram, np.eye(10), atol=1e-8)
    # low frequencies of the cloud agree with the mesh ones
    np.testing.assert_allclose(evals[1:], dense_reference[2][1:10], rtol=0.08)
    # Regression: robust_laplacian alone depends on the origin (mass sum moved by 0.3 % for a
    # shift of a third of the shape); the cloud is centred first
    L2, mass2 = laplacian_and_mass(
        v + np.array([1.0, -30.0, 2.0]), np.zeros((0, 3), np.int64), n_neighbors=20
    )
    np.testing.assert_allclose(mass2, mass, rtol=1e-9)
    np.testing.assert_allclose(L2.toarray(), L.toarray(), atol=1e-9 * abs(L).max())


def test_robust_mesh_laplacian_agrees_on_a_good_mesh(blob_unit, dense_reference):
    v, f = blob_unit
    L, mass = laplacian_and_mass(v, f, robust=True)
    evals, _ = eigendecomposition(L, mass, 10)
    # intrinsic Delaunay flips change the operator a little on a fairly regular mesh
    np.testing.assert_allclose(evals[1:], dense_reference[2][1:10], rtol=0.02)


def test_retry_after_a_failed_factorization_logs_a_warning(blob_unit, monkeypatch, caplog):
    v, f = blob_unit
    L, mass = laplacian_and_mass(v, f)
    expected, _ = eigendecomposition(L, mass, 12)
    real_splu = eigen_mod.sla.splu
    calls = []

    def flaky(*args, **kwargs):
        calls.append(1)
        if len(calls) == 1:
            raise RuntimeError("Factor is exactly singular")
        return real_splu(*args, **kwargs)

    monkeypatch.setattr(eigen_mod.sla, "splu", flaky)
    with caplog.at_level(logging.WARNING, logger="rfmnet.geometry.eigen"):
        evals, evecs = eigendecomposition(L, mass, 12, name="flaky_shape")
    assert len(calls) == 2
    assert "flaky_shape: eigsh failed with shift 1.0e-08" in caplog.text
    assert "retrying" in caplog.text
    np.testing.assert_allclose(evals[1:], expected[1:], rtol=1e-8)  # no shift bias
    np.testing.assert_allclose(evecs.T @ (mass[:, None] * evecs), np.eye(12), atol=1e-8)


def test_every_retry_failing_is_a_shape_error(blob_unit, monkeypatch):
    v, f = blob_unit
    L, mass = laplacian_and_mass(v, f)

    def broken(*args, **kwargs):
        raise RuntimeError("Factor is exactly singular")

    monkeypatch.setattr(eigen_mod.sla, "splu", broken)
    with pytest.raises(ShapeError, match="bad: eigendecomposition failed after 3 attempts"):
        eigendecomposition(L, mass, 5, max_retries=2, name="bad")


def test_eigendecomposition_clips_round_off_negatives():
    # a path graph Laplacian (PSD) with unit mass: eigenvalues 2 - 2 cos(pi j / n)
    n = 40
    main = np.full(n, 2.0)
    main[[0, -1]] = 1.0
    L = sp.diags([main, -np.ones(n - 1), -np.ones(n - 1)], [0, 1, -1]).tocsc()
    evals, evecs = eigendecomposition(L, np.ones(n), 6)
    np.testing.assert_allclose(evals, 2 - 2 * np.cos(np.pi * np.arange(6) / n), atol=1e-7)
    assert evals[0] >= 0.0


# ---------------------------------------------------------------- descriptors
@pytest.fixture(scope="module")
def blob_and_permuted():
    v, f = asymmetric_blob()
    perm = np.random.default_rng(3).permutation(len(v))  # new vertex p is old vertex perm[p]
    inv = np.argsort(perm)
    cfg = PreprocessConfig(k=40, gradients=False)
    return preprocess_arrays(v, f, cfg), preprocess_arrays(v[perm], inv[f], cfg), perm


def test_hks_permutes_with_the_vertices(blob_and_permuted):
    a, b, perm = blob_and_permuted
    ha, hb = a.descriptor("hks"), b.descriptor("hks")
    assert ha.shape == (a.n_verts, 16) and ha.dtype == np.float32
    np.testing.assert_allclose(hb, ha[perm], rtol=2e-3, atol=1e-4 * ha.max())
    np.testing.assert_allclose(b.evals, a.evals, rtol=1e-4, atol=1e-5)


def test_wks_shape_and_permutation(blob_and_permuted):
    a, b, perm = blob_and_permuted
    wa, wb = a.descriptor("wks"), b.descriptor("wks")
    assert wa.shape == (a.n_verts, 100)
    assert np.isfinite(wa).all() and (wa >= 0).all()
    np.testing.assert_allclose(wb, wa[perm], rtol=1e-2, atol=1e-3 * wa.max())
    assert wks(torch.from_numpy(a.evals), torch.from_numpy(a.evecs), n_energies=128).shape == (
        a.n_verts,
        128,
    )


def test_hks_exact_values_and_batching(blob_and_permuted):
    a, _, _ = blob_and_permuted
    evals = torch.from_numpy(a.evals.astype(np.float64))
    evecs = torch.from_numpy(a.evecs.astype(np.float64))
    t = hks_times()
    assert t.shape == (16,) == (DESCRIPTOR_DIMS["hks"],)
    np.testing.assert_allclose(t.numpy(), np.logspace(-2, 0, 16))
    # only the constant eigenvector on a unit-area shape: HKS = phi_0^2 = 1 at every time
    np.testing.assert_allclose(hks(evals[:1], evecs[:, :1]).numpy(), 1.0, rtol=1e-5)
    # by hand: sum_i exp(-lambda_i t) phi_i(x)^2
    by_hand = (evecs.numpy() ** 2) @ np.exp(-np.outer(evals.numpy(), t.numpy()))
    np.testing.assert_allclose(hks(evals, evecs).numpy(), by_hand, rtol=1e-10)
    batched = hks(torch.stack([evals, evals]), torch.stack([evecs, evecs]))
    assert batched.shape == (2, a.n_verts, 16)
    np.testing.assert_allclose(batched[1].numpy(), by_hand, rtol=1e-10)
    wb = wks(torch.stack([evals, evals]), torch.stack([evecs, evecs]))
    np.testing.assert_allclose(wb[0].numpy(), wks(evals, evecs).numpy(), rtol=1e-10)
    assert wb.shape[-1] == DESCRIPTOR_DIMS["wks"]
