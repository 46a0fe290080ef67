"""Geodesic rows, the .mat loader and the on-disk row cache."""

import logging

import numpy as np
import pytest
import scipy.io
import trimesh

from rfmnet.errors import ConfigError, ShapeError, ShapeReadError
from rfmnet.geometry.geodesics import GeodesicOracle, dist_mat_scale, geodesic_rows, load_dist_mat
from rfmnet.geometry.geodesics import oracle as geodesics

# Largest / mean absolute error against the great circle on the unit icosphere with 642 vertices
# (measured: heat 0.051 / 0.022, fast marching 0.044 / 0.023, point-cloud heat 0.051 / 0.022).
# Part of it is the polyhedron itself: its geodesics are shorter than the sphere's.
TOL_MAX = {"heat": 0.06, "exact": 0.06}
TOL_MEAN = {"heat": 0.03, "exact": 0.03}


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=3)
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


@pytest.fixture(scope="module")
def bumpy():
    m = trimesh.creation.icosphere(subdivisions=3)
    v = np.asarray(m.vertices, np.float64)
    v = v * (1 + 0.15 * np.sin(3 * v[:, [0]]) * np.cos(2 * v[:, [1]]))
    return v, np.asarray(m.faces, np.int64)


def great_circle(verts, sources):
    return np.arccos(np.clip(verts[sources] @ verts.T, -1.0, 1.0))


@pytest.mark.parametrize("method", ["heat", "exact"])
def test_rows_match_great_circle_and_vanish_at_source(sphere, method):
    v, f = sphere
    src = np.array([0, 17, 300, 641])
    d = geodesic_rows(v, f, src, method)
    assert d.shape == (4, len(v)) and d.dtype == np.float64
    np.testing.assert_allclose(d[np.arange(4), src], 0.0, atol=1e-9)
    err = np.abs(d - great_circle(v, src))
    assert err.max() < TOL_MAX[method]
    assert err.mean() < TOL_MEAN[method]
    # antipode of vertex 0 is about pi away
    assert abs(d[0].max() - np.pi) < TOL_MAX[method]


def test_point_cloud_heat_matches_great_circle(sphere):
    v, _ = sphere
    src = np.array([3, 200])
    d = geodesic_rows(v, np.zeros((0, 3), np.int64), src, "heat")
    np.testing.assert_allclose(d[np.arange(2), src], 0.0, atol=1e-9)
    err = np.abs(d - great_circle(v, src))
    assert err.max() < 0.06 and err.mean() < 0.03


@pytest.mark.parametrize("method", ["heat", "exact"])
def test_symmetric_within_tolerance(bumpy, method):
    v, f = bumpy
    src = np.random.default_rng(0).choice(len(v), 12, replace=False)
    d = geodesic_rows(v, f, src, method)[:, src]
    # measured: 0.019 (heat) / 0.020 (exact) for distances up to ~3
    assert np.abs(d - d.T).max() < 0.01 * d.max()
    assert np.all(d[~np.eye(12, dtype=bool)] > 0)


def test_bad_method_and_exact_on_cloud_raise(sphere):
    v, f = sphere
    with pytest.raises(ConfigError, match="unknown geodesic method"):
        geodesic_rows(v, f, np.array([0]), "dijkstra")
    with pytest.raises(ConfigError, match="point cloud"):
        geodesic_rows(v, np.zeros((0, 3), np.int64), np.array([0]), "exact")
    with pytest.raises(ValueError, match="0-based"):
        geodesic_rows(v, f, np.array([len(v)]), "heat")


def test_components_are_infinitely_far_apart(caplog):
    a = trimesh.creation.icosphere(subdivisions=1)
    b = a.copy()
    b.apply_translation([3.0, 0.0, 0.0])
    m = trimesh.util.concatenate([a, b])
    n_a = len(a.vertices)
    for method in ("heat", "exact"):
        with caplog.at_level(logging.WARNING):
            d = geodesic_rows(m.vertices, m.faces, np.array([0]), method)[0]
        assert np.isfinite(d[:n_a]).all() and np.isinf(d[n_a:]).all()
    assert "2 connected components" in caplog.text


def test_exact_on_nonmanifold_mesh_raises_shape_error():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1.0]])
    f = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])  # edge (0, 1) has three faces
    with pytest.raises(ShapeError, match="method='heat'"):
        geodesic_rows(v, f, np.array([0]), "exact")
    assert np.isfinite(geodesic_rows(v, f, np.array([0]), "heat")).all()


def test_oracle_rows_and_distances(bumpy):
    v, f = bumpy
    oracle = GeodesicOracle(v, f, method="heat")
    rng = np.random.default_rng(1)
    j = rng.choice(np.array([5, 9, 11]), 40)  # the ground-truth side: 3 unique values
    i = rng.integers(0, len(v), 40)  # the predicted side: ~40 unique values
    d = oracle.distances(i, j)
    assert oracle.n_computed == 3  # rows of the j side only
    full = geodesic_rows(v, f, np.array([5, 9, 11]), "heat")
    # rows are kept as float32 (relative rounding 6e-8)
    np.testing.assert_allclose(d, full[np.searchsorted([5, 9, 11], j), i], rtol=1e-6)
    # rows are cached: asking again computes nothing, repeats are allowed
    np.testing.assert_allclose(oracle.rows(np.array([11, 5, 11])), full[[2, 0, 2]], rtol=1e-6)
    assert oracle.n_computed == 3
    # the same j set with another i (the next pair of this target) computes nothing
    oracle.distances(rng.integers(0, len(v), 40), j)
    assert oracle.n_computed == 3
    # an i side whose rows are all cached is read as it is when j's are not
    np.testing.assert_allclose(
        oracle.distances(np.array([5, 9, 5]), np.array([1, 2, 3])),
        full[[0, 1, 0], [1, 2, 3]],
        rtol=1e-6,
    )
    assert oracle.n_computed == 3
    # otherwise the j side is computed, in one batch, even when it is the larger one
    oracle.distances(np.array([1, 1, 1]), np.array([20, 21, 22]))
    assert oracle.n_computed == 6


def test_diameter_of_sphere_is_pi(sphere):
    v, f = sphere
    diam = GeodesicOracle(v, f, method="exact").diameter()
    assert abs(diam - np.pi) < 0.05


REAL_SOLVER = geodesics.make_solver


def write_mat(path, dist):
    scipy.io.savemat(path, {"dist": dist})


def test_dist_mat_is_used_and_validated(tmp_path):
    small = trimesh.creation.icosphere(subdivisions=1)
    v, f = np.asarray(small.vertices), np.asarray(small.faces)
    dist = great_circle(v, np.arange(len(v)))
    write_mat(tmp_path / "s.mat", dist)
    oracle = GeodesicOracle(v, f, dist_mat_path=tmp_path / "s.mat")
    np.testing.assert_allclose(oracle.rows(np.array([4, 1])), dist[[4, 1]])
    np.testing.assert_allclose(  # read as rows of the second (ground-truth) side
        oracle.distances(np.array([0, 3]), np.array([7, 3])), dist[[7, 3], [0, 3]]
    )
    assert oracle.diameter() == pytest.approx(dist.max())
    assert oracle.n_computed == 0

    write_mat(tmp_path / "small.mat", dist[:10, :10])
    with pytest.raises(ShapeReadError, match="10x10 but the shape has 42 vertices"):
        GeodesicOracle(v, f, dist_mat_path=tmp_path / "small.mat")
    scipy.io.savemat(tmp_path / "key.mat", {"D": dist})
    with pytest.raises(ShapeReadError, match="'dist'"):
        load_dist_mat(tmp_path / "key.mat")
    (tmp_path / "bad.mat").write_bytes(b"not a mat file at all" * 10)
    with pytest.raises(ShapeReadError):
        load_dist_mat(tmp_path / "bad.mat")
    with pytest.raises(ShapeReadError, match="does not exist"):
        load_dist_mat(tmp_path / "nope.mat")


def _corrupt(dist, how):
    d = dist.copy()
    if how == "nan":
        d[3, 5] = d[5, 3] = np.nan
    elif how == "negative":
        d[3, 5] = d[5, 3] = -0.5
    elif how == "asymmetric":  # rows of another vertex order: D[i, j] = d(perm[i], j)
        d = d[np.random.default_rng(0).permutation(len(d))]
    elif how == "one_entry":  # one entry off by half the diameter
        d[3, 5] += 0.5 * d.max()
    elif how == "diagonal":
        d[7, 7] = 0.1
    elif how == "inf_connected":  # inf on a connected mesh
        d[3, 5] = d[5, 3] = np.inf
    return d


@pytest.mark.parametrize(
    "how, match",
    [
        ("nan", r"2 NaN distances \(first: D\[3, 5\] = nan\)"),
        ("negative", r"negative distances \(first: D\[3, 5\] = -0.5\)"),
        ("asymmetric", r"not symmetric"),
        ("one_entry", r"not symmetric: \|D\[3, 5\] - D\[5, 3\]\|"),
        ("diagonal", r"nonzero diagonal: D\[7, 7\] = 0.1"),
        ("inf_connected", r"infinite distances between vertices of one connected component"),
    ],
)
def test_invalid_dist_mat_is_an_error_naming_the_file_and_the_fix(tmp_path, how, match):
    small = trimesh.creation.icosphere(subdivisions=1)
    v, f = np.asarray(small.vertices), np.asarray(small.faces)
    dist = great_circle(v, np.arange(len(v)))
    folder = tmp_path / "MINE" / "dist"
    folder.mkdir(parents=True)
    path = folder / "s.mat"
    write_mat(path, _corrupt(dist, how).astype(np.float32))
    with pytest.raises(ShapeReadError, match=match) as err:
        GeodesicOracle(v, f, dist_mat_path=path)
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith(f"{path}: ")
    assert f"python -m rfmnet.data.geodesics {tmp_path / 'MINE'} --in-place --overwrite" in msg
    assert "--shapes s" in msg and "or delete it" in msg
    if how != "inf_connected":  # without the faces, inf is judged by symmetry alone
        with pytest.raises(ShapeReadError, match=match):
            load_dist_mat(path)


def test_valid_dist_mat_variants_are_accepted(tmp_path):
    small = trimesh.creation.icosphere(subdivisions=1)
    v, f = np.asarray(small.vertices), np.asarray(small.faces)
    dist = great_circle(v, np.arange(len(v)))
    # float32 rounding, the heat method's own asymmetry (a few % of the diameter), and inf
    # between the two components of a two-sphere mesh: all accepted
    noisy = dist * (1 + 0.02 * np.random.default_rng(1).uniform(-1, 1, dist.shape))
    np.fill_diagonal(noisy, 0.0)
    write_mat(tmp_path / "a.mat", noisy.astype(np.float32))
    np.testing.assert_allclose(load_dist_mat(tmp_path / "a.mat", len(v), f), noisy, rtol=1e-6)
    n = len(v)
    two = np.full((2 * n, 2 * n), np.inf)
    two[:n, :n] = two[n:, n:] = dist
    write_mat(tmp_path / "two.mat", two)
    oracle = GeodesicOracle(np.vstack([v, v + 3.0]), np.vstack([f, f + n]), tmp_path / "two.mat")
    assert oracle.diameter() == pytest.approx(dist.max())
    bridged = np.vstack([f, f + n, [[0, n, 1]]])  # one face joins the spheres: one component
    with pytest.raises(ShapeReadError, match="infinite distances between vertices of one"):
        GeodesicOracle(np.vstack([v, v + 3.0]), bridged, tmp_path / "two.mat")


def test_dist_mat_scale_is_one_or_sqrt_area_never_anything_else():
    rng = np.random.default_rng(0)
    ours = rng.uniform(0.1, 1.0, (3, 50))
    ours[:, 0] = 0.0  # the sources' own entries: ignored
    area = 9.0
    assert dist_mat_scale(ours * 1.02, ours, area, "f.mat") == 1.0
    assert dist_mat_scale(ours * 3.05, ours, area, "f.mat") == 3.0  # sqrt(area)
    # an area near 1: both factors are within the tolerance, the nearer one is taken
    assert dist_mat_scale(ours * 1.045, ours, 1.1, "f.mat") == np.sqrt(1.1)
    assert dist_mat_scale(ours * 1.01, ours, 1.1, "f.mat") == 1.0
    for wrong in (2.0, 0.5, 1.2, 3.5):
        with pytest.raises(ShapeReadError, match=rf"f.mat: its distances are {wrong:g} times"):
            dist_mat_scale(ours * wrong, ours, area, "f.mat")


def test_v73_mat_is_refused_with_advice(tmp_path):
    head = b"MATLAB 7.3 MAT-file, Platform: GLNXA64, Created on: Mon Jan  1 00:00:00 2024 HDF5"
    (tmp_path / "d.mat").write_bytes(head.ljust(512, b" ") + b"\x89HDF\r\n\x1a\n" + bytes(64))
    with pytest.raises(ShapeReadError, match="v7.3.*delete it.*-v7"):
        load_dist_mat(tmp_path / "d.mat", 42)


def test_cache_round_trip_without_recomputing(tmp_path, bumpy, monkeypatch):
    v, f = bumpy
    first = GeodesicOracle(v, f, cache_dir=tmp_path, method="heat")
    expected = first.rows(np.array([0, 5, 40]))
    assert first.cache_path.is_file() and first.n_computed == 3

    def no_solver(*args, **kwargs):
        raise AssertionError("the solver must not be built when rows are cached")

    monkeypatch.setattr(geodesics, "make_solver", no_solver)
    second = GeodesicOracle(v, f, cache_dir=tmp_path, method="heat")
    np.testing.assert_allclose(second.rows(np.array([40, 0])), expected[[2, 0]], rtol=1e-6)
    assert second.n_computed == 0

    calls = []

    def counting_solver(verts, faces, method):
        solve = REAL_SOLVER(verts, faces, method)
        return lambda s, dtype=np.float64: (calls.append(s.tolist()), solve(s, dtype))[1]

    monkeypatch.setattr(geodesics, "make_solver", counting_solver)
    second.rows(np.array([0, 7, 9, 7]))
    assert calls == [[7, 9]]  # only the missing rows are solved, in one batch
    with np.load(second.cache_path) as z:
        assert sorted(z["sources"].tolist()) == [0, 5, 7, 9, 40]

    # another method or another mesh never reuses these rows
    assert GeodesicOracle(v, f, cache_dir=tmp_path, method="exact").cache_path != first.cache_path
    assert GeodesicOracle(v * 2, f, cache_dir=tmp_path).cache_path != first.cache_path


def test_truncated_cache_is_recomputed_with_warning(tmp_path, bumpy, caplog):
    v, f = bumpy
    first = GeodesicOracle(v, f, cache_dir=tmp_path)
    expected = first.rows(np.array([2, 3]))
    path = first.cache_path
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    second = GeodesicOracle(v, f, cache_dir=tmp_path)
    with caplog.at_level(logging.WARNING, logger="rfmnet.geometry.geodesics"):
        got = second.rows(np.array([3, 2]))
    assert "corrupt" in caplog.text
    assert second.n_computed == 2
    np.testing.assert_allclose(got, expected[[1, 0]])
    with np.load(path) as z:  # rewritten whole
        assert sorted(z["sources"].tolist()) == [2, 3]
