"""Normalization (unit area, zero area-weighted centroid) and the per-shape preprocessing."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh

from rfmnet.geometry.normalize import (
    centroid_and_area,
    face_areas,
    normalize,
    point_cloud_areas,
    surface_area,
)
from rfmnet.geometry.preprocess import PreprocessConfig, preprocess_arrays


def asymmetric_blob(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.icosphere(subdivisions)
    v = np.asarray(m.vertices, dtype=np.float64)
    v = v * (1 + 0.2 * np.sin(2 * v[:, [0]] + 0.3) * np.cos(v[:, [1]]) + 0.1 * v[:, [2]] ** 3)
    return v * np.array([1.4, 1.0, 0.8]) + np.array([3.0, -2.0, 0.5]), np.asarray(m.faces)


def rotation(seed: int) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_face_areas_and_centroid_exact_values():
    # right triangle with legs 3 and 4 (area 6) and a unit square in another plane
    v = np.array([[0, 0, 0], [3, 0, 0], [0, 4, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1.0]])
    f = np.array([[0, 1, 2], [3, 4, 5], [3, 5, 6]])
    np.testing.assert_allclose(face_areas(v, f), [6.0, 0.5, 0.5])
    assert surface_area(v, f) == pytest.approx(7.0)
    center, area = centroid_and_area(v, f)
    assert area == pytest.approx(7.0)
    # area-weighted mean of the face centroids: (6 * (1, 4/3, 0) + 1 * (0.5, 0.5, 1)) / 7
    np.testing.assert_allclose(center, [(6 + 0.5) / 7, (8 + 0.5) / 7, 1 / 7])


def test_normalize_mesh_to_unit_area_and_zero_centroid():
    v, f = asymmetric_blob()
    out, area, center = normalize(v * 5.0, f)
    assert area == pytest.approx(25.0 * surface_area(v, f), rel=1e-12)
    assert surface_area(out, f) == pytest.approx(1.0, abs=1e-12)
    c, a = centroid_and_area(out, f)
    np.testing.assert_allclose(c, 0.0, atol=1e-12)
    assert a == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(out * np.sqrt(area) + center, v * 5.0, atol=1e-12)


def test_normalize_point_cloud_uses_the_lumped_mass():
    v, _ = asymmetric_blob()
    out, area, center = normalize(v * 2.0, np.zeros((0, 3), np.int64))
    w = point_cloud_areas(out)
    assert w.sum() == pytest.approx(1.0, rel=1e-9)
    np.testing.assert_allclose((w[:, None] * out).sum(0), 0.0, atol=1e-9)
    np.testing.assert_allclose(out * np.sqrt(area) + center, v * 2.0, atol=1e-12)
    # the cloud's area estimate is close to the mesh area of the same surface
    assert area == pytest.approx(4.0 * surface_area(*asymmetric_blob()), rel=0.05)


@pytest.mark.parametrize("cloud", [False, True])
def test_spectrum_is_invariant_to_scale_rotation_and_translation(cloud):
    v, f = asymmetric_blob()
    f = np.zeros((0, 3), np.int64) if cloud else f
    cfg = PreprocessConfig(k=20, gradients=False)
    a = preprocess_arrays(v, f, cfg)
    moved = 7.3 * v @ rotation(1).T + np.array([100.0, -50.0, 3.0])
    b = preprocess_arrays(moved, f, cfg)
    np.testing.assert_allclose(b.evals, a.evals, rtol=1e-5, atol=1e-6)
    assert b.area == pytest.approx(7.3**2 * a.area, rel=1e-9)
    # same normalized shape up to the rotation
    np.testing.assert_allclose(b.verts, a.verts @ rotation(1).T.astype(np.float32), atol=1e-5)


def test_preprocess_arrays_fields():
    v, f = asymmetric_blob()
    s = preprocess_arrays(v, f, PreprocessConfig(k=16), name="blob")
    n = len(v)
    assert s.name == "blob" and s.n_verts == n and s.k == 16 and not s.is_cloud
    for arr in (s.verts, s.mass, s.evals, s.evecs):
        assert arr.dtype == np.float32
    assert s.faces.dtype == np.int64
    assert s.evecs.shape == (n, 16) and s.mass.shape == (n,)
    assert s.mass.sum() == pytest.approx(1.0, rel=1e-6)
    assert s.area == pytest.approx(surface_area(v, f), rel=1e-9)
    np.testing.assert_array_equal(s.vertex_map, np.arange(n))
    c, a = centroid_and_area(s.verts.astype(np.float64), s.faces)
    np.testing.assert_allclose(c, 0.0, atol=1e-6)
    assert a == pytest.approx(1.0, rel=1e-6)
    gram = s.evecs.T.astype(np.float64) @ (s.mass[:, None] * s.evecs)
    np.testing.assert_allclose(gram, np.eye(16), atol=1e-4)
    assert sp.issparse(s.gradX) and s.gradX.shape == (n, n) and s.gradY.shape == (n, n)
    # gradients of a constant vanish
    np.testing.assert_allclose(s.gradX @ np.ones(n), 0.0, atol=1e-4)
    np.testing.assert_array_equal(s.descriptor("xyz"), s.verts)
    with pytest.raises(KeyError, match="unknown descriptor 'shotgun'"):
        s.descriptor("shotgun")
    t = s.truncated(8)
    assert t.k == 8 and t.evecs.shape == (n, 8) and s.k == 16
    with pytest.raises(ValueError, match="16 eigenpairs, 20 requested"):
        s.truncated(20)


def test_normalize_off_keeps_the_coordinates():
    v, f = asymmetric_blob()
    s = preprocess_arrays(v, f, PreprocessConfig(k=5, gradients=False, normalize=False))
    np.testing.assert_allclose(s.verts, v, rtol=1e-6)
    assert s.area == 1.0
    assert s.mass.sum() == pytest.approx(surface_area(v, f), rel=1e-6)
    assert s.gradX is None and s.gradY is None


def test_point_cloud_preprocessing():
    v, _ = asymmetric_blob()
    s = preprocess_arrays(v, None, PreprocessConfig(k=10, cloud_neighbors=20))
    assert s.is_cloud and s.faces.shape == (0, 3)
    assert s.mass.sum() == pytest.approx(1.0, rel=1e-5)
    assert s.gradX.shape == (len(v), len(v))
    assert np.isfinite(s.evals).all() and abs(s.evals[0]) < 1e-4


def test_noise_option_is_seeded_scaled_and_keeps_vertex_indices():
    import trimesh

    from rfmnet.geometry.preprocess import PreprocessConfig, preprocess_arrays

    m = trimesh.creation.icosphere(3)
    v = np.asarray(m.vertices) * np.array([1.5, 1.0, 0.7])
    clean = preprocess_arrays(v, m.faces, PreprocessConfig(k=8, gradients=False), name="a")
    cfg = PreprocessConfig(k=8, gradients=False, noise=0.01)
    a = preprocess_arrays(v, m.faces, cfg, name="a")
    b = preprocess_arrays(v, m.faces, cfg, name="a")
    np.testing.assert_array_equal(a.verts, b.verts)  # seeded by name
    d = a.verts - clean.verts
    assert a.n_verts == clean.n_verts
    assert 0.008 < d.std() < 0.012  # sigma = 0.01 sqrt(area) on the unit-area shape
    cloud = preprocess_arrays(v, m.faces, PreprocessConfig(k=8, as_cloud=True), name="a")
    assert cloud.is_cloud and cloud.n_verts == clean.n_verts
