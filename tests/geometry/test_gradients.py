"""Tests for rfmnet.geometry.gradients: normals, tangent frames, least-squares gradients."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse
import trimesh
from scipy.spatial.transform import Rotation

from rfmnet.errors import ShapeError
from rfmnet.geometry.gradients import (
    DEFAULT_EPS_REG,
    cloud_ring_edges,
    edge_tangent_vectors,
    frames_and_gradients,
    gradient_operators,
    knn_edges,
    knn_indices,
    mesh_edges,
    tangent_frames,
    vertex_normals,
)


def _grid(n: int = 12, jitter: float = 0.2, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Jittered triangulated unit square in the z = 0 plane."""
    rng = np.random.default_rng(seed)
    xs, ys = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    verts = np.stack([xs.ravel(), ys.ravel(), np.zeros(n * n)], 1)
    interior = (xs.ravel() > 0) & (xs.ravel() < 1) & (ys.ravel() > 0) & (ys.ravel() < 1)
    verts[interior, :2] += rng.uniform(-jitter, jitter, (interior.sum(), 2)) / (n - 1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:]
    d = d.ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return verts, faces


def _bumpy_sphere(subdiv: int = 3, amp: float = 0.15, seed: int = 0):
    rng = np.random.default_rng(seed)
    m = trimesh.creation.icosphere(subdivisions=subdiv)
    v = np.asarray(m.vertices, dtype=np.float64)
    k = rng.normal(size=(3, 3))
    r = 1.0 + amp * np.sin(v @ k[0] * 2.0) * np.cos(v @ k[1]) + 0.3 * v[:, 0] ** 2
    return v * r[:, None], np.asarray(m.faces, dtype=np.int64)


def _grad3d(frames: np.ndarray, gx, gy, f: np.ndarray) -> np.ndarray:
    """Gradient of ``f`` as a 3D vector: ``(gradX f) basis_x + (gradY f) basis_y``."""
    return (gx @ f)[:, None] * frames[:, 0] + (gy @ f)[:, None] * frames[:, 1]


def _loop_reference(verts, edges, frames, eps):
    """Slow per-vertex lstsq, for checking the vectorized assembly."""
    n = len(verts)
    gx, gy = np.zeros((n, n)), np.zeros((n, n))
    for i in range(n):
        nbrs = edges[1, edges[0] == i]
        e = (verts[nbrs] - verts[i]) @ frames[i, :2].T  # [n_i, 2]
        sol = np.linalg.solve(e.T @ e + eps * np.eye(2), e.T)  # [2, n_i]
        for row, g in ((0, gx), (1, gy)):
            np.add.at(g[i], nbrs, sol[row])
            g[i, i] -= sol[row].sum()
    return gx, gy


# ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("cloud", [False, True])
def test_linear_function_on_plane_is_exact(cloud: bool) -> None:
    verts, faces = _grid()
    rot = Rotation.from_euler("xyz", [0.3, -0.7, 1.1]).as_matrix()
    verts = verts @ rot.T  # a tilted plane, so no frame is axis aligned
    faces_in = np.zeros((0, 3), dtype=np.int64) if cloud else faces
    a = np.array([0.7, -1.3, 2.0])
    f = verts @ a
    normal = rot[:, 2]
    expected = a - (a @ normal) * normal  # the in-plane gradient, the same everywhere
    frames = tangent_frames(verts, faces_in, vertex_normals(verts, faces_in))
    np.testing.assert_allclose(np.abs(frames[:, 2] @ normal), 1.0, atol=1e-10)
    gx, gy = gradient_operators(verts, faces_in, frames, k_neighbors=8, eps_reg=0.0)
    exact = np.tile(expected, (len(f), 1))
    np.testing.assert_allclose(_grad3d(frames, gx, gy, f), exact, atol=1e-9)
    # the default regularization only shrinks the gradient slightly at this resolution
    gx, gy = gradient_operators(verts, faces_in, frames, k_neighbors=8)
    err = np.linalg.norm(_grad3d(frames, gx, gy, f) - expected, axis=1).max()
    assert err < 0.05 * np.linalg.norm(expected)


@pytest.mark.parametrize("cloud", [False, True])
def test_vectorized_matches_loop_reference(cloud: bool) -> None:
    verts, faces = _bumpy_sphere(subdiv=1)
    faces_in = np.zeros((0, 3), dtype=np.int64) if cloud else faces
    frames = tangent_frames(verts, faces_in, vertex_normals(verts, faces_in))
    gx, gy = gradient_operators(verts, faces_in, frames, k_neighbors=10, eps_reg=1e-3)
    edges = knn_edges(verts, 10) if cloud else mesh_edges(faces, len(verts))
    rx, ry = _loop_reference(verts, edges, frames, 1e-3)
    np.testing.assert_allclose(gx.toarray(), rx, atol=1e-10)
    np.testing.assert_allclose(gy.toarray(), ry, atol=1e-10)
    assert isinstance(gx, scipy.sparse.csr_matrix) and gx.has_sorted_indices


def test_sparsity_and_constants() -> None:
    verts, faces = _bumpy_sphere(subdiv=2)
    frames, gx, gy = frames_and_gradients(verts, faces)
    ones = np.ones(len(verts))
    np.testing.assert_allclose(gx @ ones, 0.0, atol=1e-9)
    np.testing.assert_allclose(gy @ ones, 0.0, atol=1e-9)
    # pattern: 1-ring plus the diagonal
    adj = scipy.sparse.coo_matrix(
        (np.ones(mesh_edges(faces, len(verts)).shape[1]), tuple(mesh_edges(faces, len(verts))))
    )
    pattern = (adj + scipy.sparse.eye(len(verts))).tocsr()
    assert gx.nnz == pattern.nnz
    assert abs(abs(gx) - abs(gx).multiply(pattern.astype(bool))).sum() == 0


def _sphere_gradient_error(subdiv: int, cloud: bool) -> np.ndarray:
    m = trimesh.creation.icosphere(subdivisions=subdiv)
    verts, faces = np.asarray(m.vertices), np.asarray(m.faces)
    faces_in = np.zeros((0, 3), dtype=np.int64) if cloud else faces
    frames, gx, gy = frames_and_gradients(verts, faces_in, k_neighbors=12)
    n = verts / np.linalg.norm(verts, axis=1, keepdims=True)
    np.testing.assert_allclose(np.einsum("ij,ij->i", frames[:, 2], n), 1.0, atol=1e-2)
    a = np.array([0.3, -0.5, 0.8])
    expected = a - (n @ a)[:, None] * n  # gradient of the linear function on the sphere
    return np.linalg.norm(_grad3d(frames, gx, gy, verts @ a) - expected, axis=1) / 0.9899


@pytest.mark.parametrize("cloud", [False, True])
def test_sphere_gradient_close_to_projected(cloud: bool) -> None:
    coarse, fine = _sphere_gradient_error(2, cloud), _sphere_gradient_error(3, cloud)
    assert fine.max() < (0.07 if cloud else 0.035)  # measured 0.060 / 0.026 (relative)
    assert fine.mean() < (0.02 if cloud else 0.012)
    # first-order convergence: halving the edge length about halves the error
    assert fine.max() < 0.65 * coarse.max() and fine.mean() < 0.65 * coarse.mean()


def test_frames_orthonormal_right_handed() -> None:
    verts, faces = _bumpy_sphere(subdiv=2)
    normals = vertex_normals(verts, faces)
    frames = tangent_frames(verts, faces, normals)
    gram = np.einsum("vij,vkj->vik", frames, frames)
    np.testing.assert_allclose(gram, np.tile(np.eye(3), (len(verts), 1, 1)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(frames), 1.0, atol=1e-12)
    np.testing.assert_allclose(frames[:, 2], normals, atol=1e-12)
    # normals along the global x axis use the y candidate and stay well defined
    x_axis = np.tile([1.0, 0.0, 0.0], (3, 1))
    fr = tangent_frames(np.zeros((3, 3)), None, x_axis)
    assert np.isfinite(fr).all()
    np.testing.assert_allclose(np.linalg.det(fr), 1.0)


@pytest.mark.parametrize("cloud", [False, True])
def test_rotation_equivariance(cloud: bool) -> None:
    verts, faces = _bumpy_sphere(subdiv=2)
    faces_in = np.zeros((0, 3), dtype=np.int64) if cloud else faces
    rot = Rotation.from_rotvec([0.4, -1.2, 0.9]).as_matrix()
    f = np.sin(3 * verts[:, 0]) + verts[:, 1] * verts[:, 2]  # any per-vertex function
    fr0, gx0, gy0 = frames_and_gradients(verts, faces_in, k_neighbors=12)
    fr1, gx1, gy1 = frames_and_gradients(verts @ rot.T, faces_in, k_neighbors=12)
    np.testing.assert_allclose(fr1[:, 2], fr0[:, 2] @ rot.T, atol=1e-10)
    g0, g1 = _grad3d(fr0, gx0, gy0, f), _grad3d(fr1, gx1, gy1, f)
    np.testing.assert_allclose(g1, g0 @ rot.T, atol=1e-9)
    np.testing.assert_allclose(
        np.hypot(gx1 @ f, gy1 @ f), np.hypot(gx0 @ f, gy0 @ f), rtol=1e-9, atol=1e-12
    )


def test_mesh_normals_unit_and_area_weighted_and_outward() -> None:
    # a pyramid apex: faces with normals +z (area 0.5) and +y (area 0.05) share vertex 0
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 0.1]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 3, 1]])
    n = vertex_normals(verts, faces, weighting="area")  # the big face dominates
    expected = np.array([0.0, 0.05, 0.5])
    np.testing.assert_allclose(n[0], expected / np.linalg.norm(expected), atol=1e-12)
    n = vertex_normals(verts, faces)  # default "unit", as the reference: both faces count once
    np.testing.assert_allclose(n[0], np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0), atol=1e-12)
    with pytest.raises(ValueError, match="weighting"):
        vertex_normals(verts, faces, weighting="angle")
    verts, faces = _bumpy_sphere(subdiv=2)
    n = vertex_normals(verts, faces)
    assert (np.einsum("ij,ij->i", n, verts) > 0).all()  # star-shaped: outward normals


def test_cloud_normals_consistent_on_torus() -> None:
    """A torus is not star-shaped: the orientation must come from propagation, not the centroid."""
    t = trimesh.creation.torus(
        major_radius=1.0, minor_radius=0.35, major_sections=48, minor_sections=20
    )
    verts, faces = np.asarray(t.vertices), np.asarray(t.faces)
    rng = np.random.default_rng(1)
    perm = rng.permutation(len(verts))
    mesh_n = vertex_normals(verts, faces)[perm]
    cloud_n = vertex_normals(verts[perm], None)
    dots = np.einsum("ij,ij->i", mesh_n, cloud_n)
    assert dots.min() > 0.95
    # two separate spheres: each piece oriented outwards on its own
    s = trimesh.creation.icosphere(subdivisions=2)
    pts = np.concatenate([s.vertices, s.vertices * 0.5 + [4.0, 0, 0]])
    cn = vertex_normals(pts, np.zeros((0, 3), dtype=np.int64), k_neighbors=10)
    centers = np.where(np.arange(len(pts))[:, None] < len(s.vertices), 0.0, [4.0, 0, 0])
    assert (np.einsum("ij,ij->i", cn, pts - centers) > 0).all()


def test_unreferenced_vertex_and_isolated_rows() -> None:
    verts, faces = _bumpy_sphere(subdiv=1)
    verts = np.concatenate([verts, [[0.0, 0.0, 5.0]]])  # not used by any face
    frames, gx, gy = frames_and_gradients(verts, faces)
    np.testing.assert_allclose(np.linalg.norm(frames[-1, 2]), 1.0)
    assert np.isfinite(gx.data).all() and np.isfinite(gy.data).all()
    assert gx[-1].nnz == 0 and gy[-1].nnz == 0


def test_knn_excludes_self_with_duplicates() -> None:
    pts = np.array([[0, 0, 0], [0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 3]], dtype=float)
    idx = knn_indices(pts, 2)
    assert idx.shape == (5, 2)
    assert not (idx == np.arange(5)[:, None]).any()
    assert set(idx[0]) == {1, 2} and set(idx[1]) == {0, 2}
    assert knn_indices(pts, 100).shape == (5, 4)  # clipped to V - 1


def test_edge_tangent_vectors_values() -> None:
    verts = np.array([[0.0, 0.0, 0.0], [2.0, 3.0, 0.0]])
    frames = np.tile(np.eye(3), (2, 1, 1))
    frames[1] = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    e = edge_tangent_vectors(verts, frames, np.array([[0, 1], [1, 0]]))
    np.testing.assert_allclose(e, [[2.0, 3.0], [-3.0, 2.0]])


def test_mesh_edges_unique_both_directions() -> None:
    e = mesh_edges(np.array([[0, 1, 2], [0, 2, 3]]), 4)
    pairs = set(map(tuple, e.T))
    assert pairs == {(0, 1), (1, 0), (1, 2), (2, 1), (0, 2), (2, 0), (2, 3), (3, 2), (0, 3), (3, 0)}
    assert e.shape[1] == 10


def test_bad_inputs_raise_shape_error() -> None:
    verts, faces = _grid(4)
    with pytest.raises(ShapeError, match="0-based"):
        vertex_normals(verts, faces + 1)
    with pytest.raises(ShapeError, match=r"\[V, 3\]"):
        vertex_normals(verts[:, :2], faces)
    bad = verts.copy()
    bad[0, 0] = np.nan
    with pytest.raises(ShapeError, match="NaN"):
        vertex_normals(bad, faces)
    frames = tangent_frames(verts, faces, vertex_normals(verts, faces))
    with pytest.raises(ShapeError, match="frames"):
        gradient_operators(verts, faces, frames[:-1])
    with pytest.raises(ShapeError, match="zero"):
        tangent_frames(verts, faces, np.zeros_like(verts))
    assert DEFAULT_EPS_REG == 1e-5


def test_cloud_ring_edges_are_the_mesh_one_ring_of_a_delaunay_mesh() -> None:
    """On the vertices of a jittered planar Delaunay grid, each point's local Delaunay ring is
    its 1-ring: the cloud's ``ring`` gradients equal the mesh's."""
    import scipy.spatial

    verts, _ = _grid(n=10, jitter=0.15, seed=3)
    faces = scipy.spatial.Delaunay(verts[:, :2]).simplices.astype(np.int64)
    ring = cloud_ring_edges(verts)
    mesh = mesh_edges(faces, len(verts))
    interior = (verts[:, 0] > 0.15) & (verts[:, 0] < 0.85) & (verts[:, 1] > 0.15)
    interior &= verts[:, 1] < 0.85  # away from the border, where the local fans are cut off
    for i in np.flatnonzero(interior):
        np.testing.assert_array_equal(ring[1, ring[0] == i], mesh[1, mesh[0] == i])
    assert 5 <= np.bincount(ring[0]).mean() <= 7
    cloud = np.zeros((0, 3), dtype=np.int64)
    frames = tangent_frames(verts, cloud, vertex_normals(verts, cloud))
    f = verts @ np.array([0.7, -1.3, 0.0])
    gx, gy = gradient_operators(verts, cloud, frames, eps_reg=0.0, cloud_edges="ring")
    np.testing.assert_allclose(
        _grad3d(frames, gx, gy, f), np.tile([0.7, -1.3, 0], (100, 1)), atol=1e-9
    )
    with pytest.raises(ShapeError, match="cloud_edges"):
        gradient_operators(verts, cloud, frames, cloud_edges="radius")


def test_unit_normals_match_the_reference_formula() -> None:
    """Reference DiffusionNet: normalize every face normal, add it to its three vertices,
    normalize (``np.add.at``); here on an irregular mesh where the two weightings differ."""
    verts, faces = _bumpy_sphere(subdiv=2)
    rng = np.random.default_rng(3)
    verts = verts * rng.uniform(0.7, 1.3, size=(len(verts), 1))  # faces of very unequal areas
    tri = verts[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    fn /= np.linalg.norm(fn, axis=1, keepdims=True)
    ref = np.zeros_like(verts)
    for c in range(3):
        np.add.at(ref, faces[:, c], fn)
    ref /= np.linalg.norm(ref, axis=1, keepdims=True)
    np.testing.assert_allclose(vertex_normals(verts, faces), ref, atol=1e-12)
    area = vertex_normals(verts, faces, weighting="area")
    assert np.abs(area - ref).max() > 1e-3  # the two options are not the same operator
    _, gx_u, _ = frames_and_gradients(verts, faces)
    _, gx_a, _ = frames_and_gradients(verts, faces, normal_weighting="area")
    assert abs(gx_u - gx_a).max() > 1e-6
