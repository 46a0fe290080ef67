"""Closest points on a triangle mesh (``rfmnet.geometry.closest``), against brute force."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from rfmnet.geometry.closest import _closest_on_triangles, closest_points


def _ellipsoid(subdivisions: int = 3) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.icosphere(subdivisions)
    return np.asarray(m.vertices) * [1.0, 0.6, 0.4], np.asarray(m.faces, dtype=np.int64)


def test_point_triangle_distance_is_the_minimum_over_the_triangle():
    rng = np.random.default_rng(0)
    tri = rng.normal(size=(300, 3, 3))
    p = 2.0 * rng.normal(size=(300, 3))
    bary, dist = _closest_on_triangles(tri, p)
    assert np.all(bary >= -1e-12) and np.allclose(bary.sum(axis=1), 1.0)
    q = np.einsum("pc,pcd->pd", bary, tri)
    np.testing.assert_allclose(np.linalg.norm(p - q, axis=1), dist, atol=1e-12)
    samples = rng.dirichlet([1.0, 1.0, 1.0], size=20000)  # [S, 3] points of each triangle
    for i in range(len(tri)):
        sampled = np.linalg.norm(samples @ tri[i] - p[i], axis=1).min()
        assert dist[i] <= sampled + 1e-12  # never farther than a point of the triangle


def test_closest_points_equal_brute_force_everywhere():
    verts, faces = _ellipsoid()
    rng = np.random.default_rng(1)
    points = np.concatenate([0.8 * rng.normal(size=(300, 3)), 3.0 * rng.normal(size=(50, 3))])
    face, bary, dist = closest_points(verts, faces, points)
    _, all_dist = _closest_on_triangles(verts[faces][None], points[:, None])  # [P, F]
    np.testing.assert_allclose(dist, all_dist.min(axis=1), atol=1e-12)
    on_surface = np.einsum("pc,pcd->pd", bary, verts[faces[face]])
    np.testing.assert_allclose(np.linalg.norm(points - on_surface, axis=1), dist, atol=1e-12)


def test_points_on_the_surface_find_their_face_and_coordinates():
    verts, faces = _ellipsoid()
    rng = np.random.default_rng(2)
    face = rng.integers(0, len(faces), 500)
    bary = rng.dirichlet([2.0, 2.0, 2.0], size=500)
    points = np.einsum("pc,pcd->pd", bary, verts[faces[face]])
    got_face, got_bary, dist = closest_points(verts, faces, points)
    assert dist.max() < 1e-12
    np.testing.assert_array_equal(got_face, face)
    np.testing.assert_allclose(got_bary, bary, atol=1e-9)


@pytest.mark.parametrize("k", [1, 4])
def test_few_candidates_stay_exact(k):
    """The first ``k`` candidates only bound the search: any ``k`` gives the exact answer."""
    verts, faces = _ellipsoid(2)
    points = np.random.default_rng(3).normal(size=(200, 3))
    _, _, exact = closest_points(verts, faces, points, k=len(faces))
    _, _, got = closest_points(verts, faces, points, k=k)
    np.testing.assert_allclose(got, exact, atol=1e-12)
