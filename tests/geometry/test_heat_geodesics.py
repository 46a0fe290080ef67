"""The batched heat method and its intrinsic triangulations, against potpourri3d's per-source
solvers (the same algorithm), great circles, and the invariants of the constructions."""

import numpy as np
import potpourri3d as pp3d
import pytest
import trimesh

from rfmnet.geometry.geodesics import geodesic_rows, heat, intrinsic
from rfmnet.geometry.geodesics.oracle import make_solver
from rfmnet.geometry.topology import has_nonmanifold_edges

NO_FACES = np.zeros((0, 3), np.int64)


def bumpy_sphere(subdivisions=3):
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(m.vertices, np.float64)
    v = v * (1 + 0.15 * np.sin(3 * v[:, [0]]) * np.cos(2 * v[:, [1]]))
    return v, np.asarray(m.faces, np.int64)


def open_stretched(v, f):
    """The bumpy sphere with its top cut off and squashed: a boundary and obtuse triangles."""
    keep = v[f].mean(1)[:, 2] < 0.4
    f = f[keep]
    used = np.unique(f)
    remap = np.full(len(v), -1)
    remap[used] = np.arange(len(used))
    return v[used] * np.array([1.0, 0.3, 1.0]), remap[f]


def pp3d_rows(solver, sources):
    return np.stack([solver.compute_distance(int(s)) for s in sources])


@pytest.fixture(scope="module")
def bumpy():
    return bumpy_sphere()


@pytest.mark.parametrize("robust", [True, False])
@pytest.mark.parametrize("kind", ["closed", "open", "misoriented"])
def test_mesh_rows_equal_potpourri3d(bumpy, robust, kind):
    v, f = bumpy
    if kind == "open":
        v, f = open_stretched(v, f)
    elif kind == "misoriented":
        if not robust:
            pytest.skip("the plain cotan solver needs an oriented mesh")
        f = f.copy()
        f[::2] = f[::2, ::-1]
    src = np.array([0, 5, 50, 200])
    ours = heat.mesh_solver(v, f, robust=robust).rows(src)
    ref = pp3d_rows(pp3d.MeshHeatMethodDistanceSolver(v, f, use_robust=robust), src)
    # measured: 7e-15 to 6e-14 (same triangulation, same constants, another factorization)
    np.testing.assert_allclose(ours, ref, atol=1e-9)


def test_cloud_rows_equal_potpourri3d_where_local_triangulations_agree(bumpy):
    v, _ = bumpy  # the vertices of a regular mesh: every neighbourhood sees the same triangles
    src = np.array([0, 17, 300, 641])
    ours = heat.cloud_solver(v).rows(src)
    ref = pp3d_rows(pp3d.PointCloudHeatSolver(v), src)
    np.testing.assert_allclose(ours, ref, atol=1e-9)  # measured 1.4e-14


def test_random_cloud_is_as_accurate_as_potpourri3d():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(1500, 3))
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    src = np.arange(0, 1500, 100)
    exact = np.arccos(np.clip(p[src] @ p.T, -1, 1))
    ours = np.abs(heat.cloud_solver(p).rows(src) - exact).mean()
    ref = np.abs(pp3d_rows(pp3d.PointCloudHeatSolver(p), src) - exact).mean()
    # on random samples the tufted covers differ (gluing order at non-manifold edges); measured
    # mean errors 0.032 (ours) / 0.033 (potpourri3d) at 2,000 points, 0.028 / 0.029 at 5,000
    assert ours < 0.05 and ours <= 1.05 * ref


def test_full_matrix_on_sphere_is_great_circle_and_nearly_symmetric():
    m = trimesh.creation.icosphere(subdivisions=3)
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    exact = np.arccos(np.clip(v @ v.T, -1, 1))
    for faces in (f, NO_FACES):
        d = make_solver(v, faces)(np.arange(len(v)))
        np.testing.assert_allclose(np.diag(d), 0.0, atol=1e-12)
        err = np.abs(d - exact)
        assert err.max() < 0.06 and err.mean() < 0.03  # measured 0.051 / 0.022
        asym = np.abs(d - d.T)
        assert asym.max() < 0.01 * d.max()  # measured 0.5 % of pi
        assert (d[~np.eye(len(v), dtype=bool)] > 0).all()


def test_block_size_does_not_change_rows(bumpy):
    v, f = bumpy
    src = np.random.default_rng(0).choice(len(v), 50, replace=False)
    a = heat.mesh_solver(v, f, block=7).rows(src)
    b = heat.mesh_solver(v, f, block=512).rows(src)
    np.testing.assert_allclose(a, b, atol=1e-12)


def test_translation_and_scale():
    v, f = bumpy_sphere(2)
    src = np.array([1, 30])
    d = heat.mesh_solver(v, f).rows(src)
    np.testing.assert_allclose(heat.mesh_solver(3 * v + 7, f).rows(src), 3 * d, rtol=1e-6)


def test_tufted_cover_is_a_closed_oriented_manifold():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1.0], [1, 1, 0.5]])
    f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4], [1, 5, 2], [0, 1, 2]])  # 4 faces on (0, 1)
    tri = intrinsic.tufted_cover(v, f)
    h = np.arange(len(tri.twin))
    t = tri.twin
    assert tri.n_faces == 2 * len(f)
    assert (t >= 0).all() and (t[t] == h).all() and (t != h).all()
    tail, tip = tri.faces.reshape(-1), tri.faces[:, [1, 2, 0]].reshape(-1)
    assert (tail[t] == tip).all() and (tip[t] == tail).all()
    np.testing.assert_array_equal(tri.length[t], tri.length)
    # a closed consistently oriented mesh becomes two copies: every face glued to its own sheet
    sv, sf = bumpy_sphere(1)
    cover = intrinsic.tufted_cover(sv, sf)
    front = cover.twin[: 3 * len(sf)]
    assert (front < 3 * len(sf)).all()


def test_flips_make_every_edge_delaunay_and_keep_area():
    v, f = open_stretched(*bumpy_sphere())
    tri = intrinsic.from_mesh(v, f)
    area = intrinsic.face_areas_from_lengths(tri.corner_lengths()).sum()
    n = intrinsic.flip_to_delaunay(tri)
    assert n > 0
    w = intrinsic._cot_weights(tri.corner_lengths()).reshape(-1)
    h = np.arange(len(tri.twin))
    inner = tri.twin > h
    edge_w = w[inner] + w[tri.twin[inner]]
    assert edge_w.min() >= -intrinsic.DELAUNAY_EPS
    new_area = intrinsic.face_areas_from_lengths(tri.corner_lengths()).sum()
    assert new_area == pytest.approx(area, rel=1e-12)
    assert (tri.twin[tri.twin[inner]] == h[inner]).all()


def test_mollify_gives_every_face_a_margin():
    v = np.array([[0, 0, 0], [1, 0, 0], [2, 1e-9, 0], [1, 1, 0.0]])
    f = np.array([[0, 1, 2], [0, 3, 1]])  # a needle face
    tri = intrinsic.from_mesh(v, f)
    delta = intrinsic.mollify(tri)
    assert delta > 0
    lc = tri.corner_lengths()
    slack = (np.roll(lc, 1, 1) + np.roll(lc, 2, 1) - lc).min()
    assert slack >= intrinsic.MOLLIFY_FACTOR * tri.mean_edge_length() * 0.999


def test_duplicate_faces_merge_without_changing_distances(bumpy):
    v, f = bumpy
    src = np.array([3, 99])
    tri = intrinsic.from_mesh(v, f)
    doubled = intrinsic.Triangulation(
        len(v),
        np.concatenate([f, f]),
        np.concatenate([tri.twin, tri.twin + 3 * len(f)]),
        np.concatenate([tri.length, tri.length]),
    )
    faces, _, count = heat.merge_duplicate_faces(doubled.faces, doubled.corner_lengths())
    assert len(faces) == len(f) and (count == 2).all()
    tri.sheets = 2  # the doubled operators are twice the single ones; so is the Poisson shift
    np.testing.assert_allclose(
        heat.HeatSolver(doubled).rows(src), heat.HeatSolver(tri).rows(src), atol=1e-9
    )


def test_nonmanifold_mesh_uses_the_per_source_solver():
    v, f = bumpy_sphere(2)
    fin = np.vstack([v, [[0, 0, 2.0]]])
    faces = np.vstack([f, [[f[0, 0], f[0, 1], len(v)]]])  # a fin on edge (f00, f01)
    assert has_nonmanifold_edges(faces, len(fin))
    d = geodesic_rows(fin, faces, np.array([f[0, 0]]))[0]
    straight = np.linalg.norm(fin[-1] - fin[f[0, 0]])
    assert d[-1] == pytest.approx(straight, rel=0.05)  # along the fin


def test_rows_on_device_equal_cpu(bumpy, device):
    v, f = bumpy
    src = np.arange(0, len(v), 3)
    for solver in (heat.mesh_solver, heat.cloud_solver):
        args = (v, f) if solver is heat.mesh_solver else (v,)
        cpu = solver(*args).rows(src)
        got = solver(*args, device=device).rows(src)
        np.testing.assert_allclose(got, cpu, atol=1e-9)
