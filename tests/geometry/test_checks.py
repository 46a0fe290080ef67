"""Validation and repairs of bad input shapes: each gets a clear ``ShapeError`` or a documented
repair, never a crash inside scipy or a C++ extension. Run through ``clean_shape``, through
``preprocess_arrays`` and, for the repairs that change vertex indices, through ``ShapeSet``."""

from __future__ import annotations

import logging

import numpy as np
import pytest
import trimesh

from rfmnet.baselines import ground_truth_p2p
from rfmnet.data.shapeset import ShapeSet
from rfmnet.errors import ShapeError
from rfmnet.geometry import preprocess as preprocess_mod
from rfmnet.geometry.cache import cache_key
from rfmnet.geometry.checks import clean_shape, has_coincident_vertices
from rfmnet.geometry.eigen import eigendecomposition
from rfmnet.geometry.io import read_shape, write_off
from rfmnet.geometry.laplacian import laplacian_and_mass
from rfmnet.geometry.normalize import normalize, point_cloud_areas
from rfmnet.geometry.preprocess import (
    PreprocessConfig,
    key_options,
    preprocess_arrays,
    preprocess_cached,
)
from rfmnet.metrics.evaluate import evaluate_pairs

CFG = PreprocessConfig(k=12, gradients=False)


def blob(subdivisions: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Asymmetric bumpy sphere (162 vertices at subdivisions=2)."""
    m = trimesh.creation.icosphere(subdivisions)
    v = np.asarray(m.vertices, dtype=np.float64)
    v = v * (1 + 0.2 * np.sin(2 * v[:, [0]] + 0.3) * np.cos(v[:, [1]]) + 0.1 * v[:, [2]] ** 3)
    return v * np.array([1.4, 1.0, 0.8]), np.asarray(m.faces, dtype=np.int64)


def _face_set(verts, faces):
    """Faces as sets of vertex positions: comparable across re-indexings."""
    return sorted(tuple(sorted(map(tuple, np.round(verts[f], 9)))) for f in faces)


def _finite_spectrum(shape):
    assert np.isfinite(shape.evals).all() and np.isfinite(shape.evecs).all()
    assert abs(shape.evals[0]) < 1e-4
    assert (np.diff(shape.evals) >= -1e-5).all()


# ---------------------------------------------------------------- non-manifold meshes
def _fin(v, f):
    """A third face on the edge (f[0, 0], f[0, 1]): an edge shared by three faces."""
    a, b = f[0, 0], f[0, 1]
    apex = (v[a] + v[b]) / 2 * 1.6  # outside the surface
    return np.concatenate([v, apex[None]]), np.concatenate([f, [[a, b, len(v)]]])


def _bowtie():
    """Two blobs touching at one vertex (the second is a point reflection of the first)."""
    v, f = blob()
    p = v[np.argmax(v[:, 0])]
    v2 = 2 * p - v  # vertex argmax lands exactly on p
    faces = np.concatenate([f, f[:, ::-1] + len(v)])
    return np.concatenate([v, v2]), faces, int(np.argmax(v[:, 0]))


def _spy_robust(monkeypatch):
    calls = []
    real = preprocess_mod.laplacian_and_mass

    def spy(*args, **kwargs):
        calls.append(kwargs.get("robust"))
        return real(*args, **kwargs)

    monkeypatch.setattr(preprocess_mod, "laplacian_and_mass", spy)
    return calls


def test_edge_shared_by_three_faces_uses_the_robust_laplacian(monkeypatch):
    v, f = _fin(*blob())
    clean = clean_shape(v, f)
    assert clean.nonmanifold and clean.n_components == 1
    assert any("non-manifold" in n for n in clean.notes)
    calls = _spy_robust(monkeypatch)
    shape = preprocess_arrays(v, f, CFG)
    assert calls == [True]
    _finite_spectrum(shape)
    mass_ortho = shape.evecs.T.astype(np.float64) * shape.mass @ shape.evecs
    np.testing.assert_allclose(mass_ortho, np.eye(CFG.k), atol=1e-4)


def test_touching_blobs_stay_two_components_and_a_shared_vertex_is_a_bowtie(monkeypatch):
    """Two closed blobs whose vertices touch at one position are two surfaces as given (no merge
    glues them into a bowtie); the same blobs sharing that vertex's index are one non-manifold
    mesh, which takes the robust Laplacian."""
    v, f, pinch = _bowtie()
    n = len(v) // 2
    with pytest.raises(ShapeError, match="2 connected components"):
        clean_shape(v, f)
    kept = clean_shape(v, f, components="keep")
    assert len(kept.verts) == 2 * n and kept.n_components == 2 and not kept.nonmanifold
    shared = f.copy()
    shared[shared == n + pinch] = pinch  # one vertex index for both blobs
    clean = clean_shape(v, shared)
    assert clean.vertex_map[n + pinch] == clean.vertex_map[pinch]  # its unused copy joins it
    assert clean.nonmanifold and clean.n_components == 1
    calls = _spy_robust(monkeypatch)
    shape = preprocess_arrays(v, shared, CFG)
    assert calls == [True]
    _finite_spectrum(shape)
    # two nearly separate lobes: the second eigenvalue is tiny compared to the third
    assert shape.evals[1] < 0.5 * shape.evals[2]


def _folded_pair(v, f):
    """The FAUST_r case: the far corner of the face across an edge moved onto the near corner of
    the face on the other side, so two vertices coincide two edges apart; the mesh stays closed
    and edge-manifold. Returns the moved copy of ``v`` and the two vertex indices."""
    edge_faces = {}
    for fi, face in enumerate(f):
        for c in range(3):
            key = tuple(sorted((int(face[c]), int(face[(c + 1) % 3]))))
            edge_faces.setdefault(key, []).append(fi)
    (c, d), (f0, f1) = next(iter(edge_faces.items()))
    a = int(next(x for x in f[f0] if x not in (c, d)))
    b = int(next(x for x in f[f1] if x not in (c, d)))
    moved = v.copy()
    moved[b] = v[a]
    return moved, a, b


def test_coincident_vertices_of_a_closed_manifold_mesh_stay_distinct(monkeypatch, caplog):
    """FAUST_r holds such pairs: merging them made 16 of its 20 test meshes non-manifold (a
    duplicate face, then the robust Laplacian), and renumbered the file's vertices."""
    v, f = blob()
    moved, a, b = _folded_pair(v, f)
    with caplog.at_level(logging.WARNING):
        clean = clean_shape(moved, f)
    assert not caplog.records and not clean.notes
    np.testing.assert_array_equal(clean.vertex_map, np.arange(len(v)))  # the file's indices
    np.testing.assert_array_equal(clean.faces, f)
    assert not clean.nonmanifold and clean.n_components == 1
    calls = _spy_robust(monkeypatch)
    shape = preprocess_arrays(moved, f, CFG)
    assert calls == [False]  # the cotan Laplacian of the mesh as given
    _finite_spectrum(shape)
    assert shape.n_verts == len(v)


def test_coincident_vertices_key_their_own_cache_entry():
    """Operators cached when such vertices were merged are never served for them; the keys of
    meshes without them do not change."""
    v, f = blob()
    moved, _, _ = _folded_pair(v, f)
    assert has_coincident_vertices(moved) and not has_coincident_vertices(v)
    saved = []

    class Spy:
        def load(self, key):
            return None

        def save(self, key, shape):
            saved.append(key)

    for verts in (moved, v):
        preprocess_cached(verts, f, CFG, Spy())
    assert saved[0] != cache_key(moved, f, key_options(CFG))  # the key of before
    assert saved[1] == cache_key(v, f, key_options(CFG))


def test_bare_bowtie_and_manifold_meshes():
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0.0]])
    assert clean_shape(v, [[0, 1, 2], [0, 3, 4]], components="keep").nonmanifold
    assert not clean_shape(*blob()).nonmanifold  # closed
    grid_v = np.array([[x, y, 0.0] for y in range(4) for x in range(4)])
    grid_f = [[i, i + 1, i + 5] for i in (0, 1, 2, 4, 5, 6, 8, 9, 10)]
    grid_f += [[i, i + 5, i + 4] for i in (0, 1, 2, 4, 5, 6, 8, 9, 10)]
    assert not clean_shape(grid_v, grid_f).nonmanifold  # open, with a boundary


# ---------------------------------------------------------------- degenerate faces, duplicates
def test_degenerate_and_duplicate_faces_are_removed(caplog):
    v, f = blob()
    a, b = f[0, 0], f[0, 1]
    mid = (v[a] + v[b]) / 2  # new vertex 162, on the edge: face (a, b, mid) has zero area
    v2 = np.concatenate([v, mid[None]])
    bad = np.array([[a, a, b], [a, b, len(v)], f[5][[1, 2, 0]], f[7][::-1]])
    with caplog.at_level(logging.WARNING, logger="rfmnet"):
        clean = clean_shape(v2, np.concatenate([f, bad]), name="damaged")
    np.testing.assert_array_equal(clean.faces, f)
    np.testing.assert_array_equal(clean.verts, v)
    assert clean.vertex_map[-1] == -1 and (clean.vertex_map[:-1] == np.arange(len(v))).all()
    notes = " | ".join(clean.notes)
    assert "removed 2 degenerate faces" in notes and "removed 2 duplicate faces" in notes
    assert "dropped 1 vertices used by no face" in notes
    assert "damaged: removed 2 degenerate faces" in caplog.text
    shape = preprocess_arrays(v2, np.concatenate([f, bad]), CFG)
    reference = preprocess_arrays(v, f, CFG)
    np.testing.assert_allclose(shape.evals, reference.evals, rtol=1e-4, atol=1e-6)


def test_all_faces_degenerate_is_an_error():
    v = np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3.0]])
    with pytest.raises(ShapeError, match="every face is degenerate.*point cloud"):
        clean_shape(v, [[0, 1, 2], [1, 2, 3], [0, 0, 1]])
    with pytest.raises(ShapeError, match="every face is degenerate"):
        preprocess_arrays(v, np.array([[0, 1, 2]]), PreprocessConfig(k=1))


def test_triangle_soup_is_merged_back_with_a_correct_vertex_map():
    v, f = blob()
    soup_v = v[f].reshape(-1, 3)  # every face with its own three vertices
    soup_f = np.arange(len(soup_v)).reshape(-1, 3)
    clean = clean_shape(soup_v, soup_f)
    assert len(clean.verts) == len(v) and len(clean.faces) == len(f)
    np.testing.assert_array_equal(clean.verts[clean.vertex_map], soup_v)
    assert _face_set(clean.verts, clean.faces) == _face_set(v, f)
    assert any(f"merged {len(soup_v) - len(v)} duplicate vertices" in n for n in clean.notes)
    np.testing.assert_allclose(
        preprocess_arrays(soup_v, soup_f, CFG).evals,
        preprocess_arrays(v, f, CFG).evals,
        rtol=1e-4,
        atol=1e-6,
    )


def test_merge_tolerance_is_relative_to_the_bounding_box():
    v, f = blob()
    diag = np.linalg.norm(v.max(0) - v.min(0))
    extra = np.stack([v[3] + 1e-12 * diag, v[4] + 1e-6 * diag])
    clean = clean_shape(np.concatenate([v, extra]), f, components="keep")
    assert clean.vertex_map[len(v)] == 3  # merged with vertex 3
    assert clean.vertex_map[len(v) + 1] == -1  # kept apart, then dropped as unreferenced
    assert len(clean.verts) == len(v)


def test_far_from_origin_mesh_is_not_collapsed():
    # Regression: integer keys (verts / tol) overflowed int64 for large offsets, and every
    # vertex then "merged" into one.
    v, f = blob()
    clean = clean_shape(v + 1e11, f)
    assert len(clean.verts) == len(v) and len(clean.faces) == len(f)
    assert not clean.notes


def test_merge_duplicates_can_be_disabled():
    v, f = blob()
    soup_v = v[f].reshape(-1, 3)
    clean = clean_shape(
        soup_v, np.arange(len(soup_v)).reshape(-1, 3), components="keep", merge_duplicates=False
    )
    assert len(clean.verts) == len(soup_v) and clean.n_components == len(f)


# ---------------------------------------------------------------- bad values
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_coordinates_are_an_error(bad):
    v, f = blob()
    v[7, 1] = bad
    with pytest.raises(ShapeError, match=r"1 vertices have NaN/Inf coordinates \(first: vertex 7"):
        clean_shape(v, f)
    with pytest.raises(ShapeError, match="NaN/Inf"):
        preprocess_arrays(v, f, CFG)
    with pytest.raises(ShapeError, match="NaN/Inf"):
        preprocess_arrays(v, np.zeros((0, 3), np.int64), CFG)  # as a point cloud


def test_bad_face_indices_shapes_and_policy():
    v, f = blob()
    with pytest.raises(ShapeError, match=r"face indices range over \[0, 162\] with 162 vertices"):
        clean_shape(v, np.concatenate([f, [[0, 1, 162]]]))
    with pytest.raises(ShapeError, match="face indices range"):
        clean_shape(v, np.concatenate([f, [[0, 1, -1]]]))
    with pytest.raises(ShapeError, match=r"\[V, 3\]"):
        clean_shape(v[:, :2], f)
    with pytest.raises(ShapeError, match=r"\[V, 3\]"):
        clean_shape(np.zeros((0, 3)), None)
    with pytest.raises(ShapeError, match="components='biggest'.*largest"):
        clean_shape(v, f, components="biggest")


@pytest.mark.parametrize("scale", [0.0, 1e-40, 1e40])
def test_degenerate_or_extreme_bounding_boxes_are_an_error(scale):
    v, f = blob()
    with pytest.raises(ShapeError, match="bounding box of diagonal"):
        clean_shape(v * scale, f)
    with pytest.raises(ShapeError, match="bounding box of diagonal"):
        preprocess_arrays(v * scale, np.zeros((0, 3), np.int64), CFG)


def test_degenerate_point_clouds_are_errors_not_crashes():
    # Regression: these crashed inside robust_laplacian (RuntimeError, or a segfault for V=1).
    line = np.outer(np.linspace(0, 1, 40), [1.0, 2.0, 3.0])
    with pytest.raises(ShapeError, match="lie on one line"):
        preprocess_arrays(line, None, CFG)
    two = np.repeat(np.eye(3)[:2], 20, axis=0)  # 40 points at 2 places
    with pytest.raises(ShapeError, match="at least 3 distinct points, got 2"):
        preprocess_arrays(two, None, CFG)
    with pytest.raises(ShapeError, match="bounding box of diagonal 0"):
        preprocess_arrays(np.ones((1, 3)), None, PreprocessConfig(k=1, gradients=False))
    with pytest.raises(ShapeError, match="at least 3 points"):
        laplacian_and_mass(np.ones((1, 3)), np.zeros((0, 3), np.int64))
    with pytest.raises(ShapeError, match="at least 3 points"):
        point_cloud_areas(np.eye(3)[:2])
    with pytest.raises(ShapeError, match="Laplacian of this point cloud"):
        laplacian_and_mass(line, np.zeros((0, 3), np.int64))


def test_normalize_of_a_shape_without_area_is_a_shape_error():
    v = np.array([[0, 0, 0], [1, 1, 1], [2, 2, 2.0]])
    with pytest.raises(ShapeError, match="area 0"):
        normalize(v, np.array([[0, 1, 2]]))


# ---------------------------------------------------------------- components
def _two_blobs():
    v, f = blob()
    small = v * 0.5 + np.array([10.0, 0, 0])
    return np.concatenate([small, v]), np.concatenate([f, f + len(v)]), len(v)


def test_several_components_are_an_error_by_default():
    v, f, _ = _two_blobs()
    with pytest.raises(ShapeError, match=r"2 connected components.*components=largest"):
        clean_shape(v, f, name="pair")
    with pytest.raises(ShapeError, match="2 connected components"):
        preprocess_arrays(v, f, CFG)


def test_largest_component_is_kept():
    v, f, n = _two_blobs()
    clean = clean_shape(v, f, components="largest")
    assert clean.n_components == 1 and len(clean.verts) == n
    assert (clean.vertex_map[:n] == -1).all()  # the small blob came first
    np.testing.assert_array_equal(clean.vertex_map[n:], np.arange(n))
    np.testing.assert_array_equal(clean.verts, v[n:])
    np.testing.assert_array_equal(clean.faces, f[len(f) // 2 :] - n)
    shape = preprocess_arrays(v, f, PreprocessConfig(k=12, gradients=False, components="largest"))
    np.testing.assert_allclose(
        shape.evals, preprocess_arrays(*blob(), CFG).evals, rtol=1e-4, atol=1e-6
    )


def test_keep_components_gives_one_zero_eigenvalue_per_component():
    v, f, n = _two_blobs()
    clean = clean_shape(v, f, components="keep")
    assert clean.n_components == 2 and len(clean.verts) == 2 * n
    shape = preprocess_arrays(v, f, PreprocessConfig(k=6, gradients=False, components="keep"))
    assert shape.evals[1] < 1e-4 < 0.1 < shape.evals[2]


# ---------------------------------------------------------------- too few vertices for k
def test_fewer_vertices_than_k_names_k():
    m = trimesh.creation.icosphere(0)  # 12 vertices
    v, f = np.asarray(m.vertices), np.asarray(m.faces)
    with pytest.raises(ShapeError, match=r"12 vertices.*k=20.*k <= 11"):
        preprocess_arrays(v, f, PreprocessConfig(k=20))
    with pytest.raises(ShapeError, match=r"12 vertices.*k=12"):
        preprocess_arrays(v, None, PreprocessConfig(k=12))
    L, mass = laplacian_and_mass(v, f)
    with pytest.raises(ShapeError, match=r"12 vertices but k=12"):
        eigendecomposition(L, mass, 12)
    with pytest.raises(ShapeError, match="k=0"):
        eigendecomposition(L, mass, 0)
    assert preprocess_arrays(v, f, PreprocessConfig(k=11, gradients=False)).k == 11


def test_too_small_point_cloud_names_the_shape_the_count_the_minimum_and_the_keys(tmp_path):
    """A 10-point OFF without faces: the error used to be potpourri3d's "k+1 is greater than
    number of points" (its neighbour count, not the run's k) at the first geodesic."""
    from rfmnet.geometry.geodesics import geodesic_rows
    from rfmnet.geometry.io import read_shape, write_off

    pts = np.random.default_rng(0).normal(size=(10, 3))
    write_off(tmp_path / "tiny.off", pts, None)
    v, f = read_shape(tmp_path / "tiny.off")
    assert len(f) == 0
    for cfg in (PreprocessConfig(k=5), PreprocessConfig(k=5, cloud_neighbors=8)):
        with pytest.raises(ShapeError) as err:
            preprocess_arrays(v, f, cfg, name="tiny")
        msg = str(err.value)
        assert msg.startswith("tiny: point cloud of 10 vertices") and "at least 31" in msg
        assert f"data.preprocess.cloud_neighbors={cfg.cloud_neighbors}" in msg
        assert "k=5" in msg and "data.preprocess.k" in msg and "\n" not in msg
    m = trimesh.creation.icosphere(0)  # 12 vertices dropped to a cloud: the same rule
    with pytest.raises(ShapeError, match="point cloud of 12 vertices"):
        preprocess_arrays(m.vertices, m.faces, PreprocessConfig(k=5, as_cloud=True))
    # the geodesics alone: the minimum, not potpourri3d's "k"
    with pytest.raises(ShapeError, match="point cloud of 10 points.*at least 31") as err:
        geodesic_rows(pts, np.zeros((0, 3), np.int64), np.array([0]))
    assert "k+1" not in str(err.value)
    big = np.random.default_rng(0).normal(size=(31, 3))
    assert geodesic_rows(big, np.zeros((0, 3), np.int64), np.array([0])).shape == (1, 31)
    assert preprocess_arrays(big, None, PreprocessConfig(k=5, gradients=False)).n_verts == 31


# ---------------------------------------------------------------- end to end through ShapeSet
def _shapeset(root, name, cfg, **kw):
    return ShapeSet(
        root, name, split="all", preprocess=cfg, cache_dir=None, n_workers=1, progress=False, **kw
    )


def _gt_error(ss):
    def predict(i, j):
        return ground_truth_p2p(ss[i], ss[j], *ss.pair_corres(i, ss, j))

    pairs = [(0, 1), (1, 0), (0, 2)]
    acc = evaluate_pairs(ss, ss, pairs, predict, progress=False)
    return acc.summary("x", "gt")["geo_err_mean"]


def test_shapeset_rejects_nan_and_too_small_meshes(make_dataset):
    folder = make_dataset("NANS", n_shapes=3, subdivisions=1)
    path = folder / "off" / "shape_001.off"
    v, f = read_shape(path)
    v[4] = np.nan
    write_off(path, v, f)
    with pytest.raises(ShapeError, match="shape_001: 1 vertices have NaN/Inf"):
        _shapeset(folder.parent, "NANS", PreprocessConfig(k=10, gradients=False))
    tiny = make_dataset("TINY0", n_shapes=2, subdivisions=0)
    with pytest.raises(ShapeError, match="shape_000: has 12 vertices.*k=20"):
        _shapeset(tiny.parent, "TINY0", PreprocessConfig(k=20, gradients=False))


def test_shapeset_with_floating_junk_and_split_seams_keeps_exact_ground_truth(make_dataset):
    """Each file gets a small floating piece (appended) and a seam of duplicated vertices that
    some faces and some .vts rows use; with components=largest the repairs are invisible to the
    evaluation: the ground-truth map still has zero error."""
    folder = make_dataset("DAMAGED", n_shapes=3, subdivisions=2)
    rng = np.random.default_rng(5)
    junk_v, junk_f = (
        np.asarray(trimesh.creation.icosphere(0).vertices) * 0.05,
        np.asarray(trimesh.creation.icosphere(0).faces),
    )
    for k in range(3):
        path = folder / "off" / f"shape_{k:03d}.off"
        v, f = read_shape(path)
        n = len(v)
        seam = rng.choice(n, 20, replace=False)  # duplicate these vertices at n .. n + 19
        copy_of = {int(s): n + i for i, s in enumerate(seam)}
        f = f.copy()
        for r in rng.choice(len(f), len(f) // 3, replace=False):
            f[r] = [copy_of.get(int(x), int(x)) for x in f[r]]
        v = np.concatenate([v, v[seam], junk_v + v.max(0) + 1.0])
        f = np.concatenate([f, junk_f + n + len(seam)])
        write_off(path, v, f)
        vts = folder / "corres" / f"shape_{k:03d}.vts"
        rows = np.loadtxt(vts, dtype=np.int64) - 1
        rows = np.array([copy_of.get(int(x), int(x)) for x in rows])  # some rows on copies
        np.savetxt(vts, rows + 1, fmt="%d")
    with pytest.raises(ShapeError, match="2 connected components"):
        _shapeset(folder.parent, "DAMAGED", PreprocessConfig(k=10, gradients=False))
    ss = _shapeset(
        folder.parent, "DAMAGED", PreprocessConfig(k=10, gradients=False, components="largest")
    )
    assert all(s.n_verts == 162 for s in ss.shapes)
    assert all((s.corres >= 0).all() for s in ss.shapes)
    assert _gt_error(ss) < 1e-6


def test_shapeset_with_fins_and_degenerate_faces(make_dataset, monkeypatch):
    """Every file gets a non-manifold fin (a third face on an edge, with a new vertex appended),
    a zero-area face and a duplicated face: the set loads through the robust Laplacian and the
    ground truth still evaluates to zero error."""
    folder = make_dataset("FINS", n_shapes=3, subdivisions=2)
    for k in range(3):
        path = folder / "off" / f"shape_{k:03d}.off"
        v, f = _fin(*read_shape(path))
        a, b = f[1, 0], f[1, 1]
        f = np.concatenate([f, [[a, b, a], f[2][[2, 0, 1]]]])
        write_off(path, v, f)
    calls = _spy_robust(monkeypatch)
    ss = _shapeset(folder.parent, "FINS", PreprocessConfig(k=10, gradients=False))
    assert calls == [True, True, True]
    for s in ss.shapes:
        _finite_spectrum(s)
        assert s.n_verts == 163 and len(s.faces) == 321
    assert _gt_error(ss) < 1e-6


def test_shapeset_logs_how_many_shapes_were_repaired(make_dataset, caplog):
    """A set whose meshes hold coincident-but-distinct vertices (FAUST_r) is read as given and
    says so; a set with open seams says how many shapes were stitched."""
    folder = make_dataset("FOLDED", n_shapes=3, subdivisions=2)
    for k in range(2):
        path = folder / "off" / f"shape_{k:03d}.off"
        write_off(path, *_folded_pair(*read_shape(path))[:1], read_shape(path)[1])
    with caplog.at_level(logging.INFO, logger="rfmnet.data.shapeset"):
        ss = _shapeset(folder.parent, "FOLDED", CFG)
    assert "FOLDED (test): 3 shapes, all read as given" in caplog.text
    assert all(s.n_verts == 162 and not s.repairs for s in ss.shapes)
    assert _gt_error(ss) < 1e-6
    soup = make_dataset("SOUP", n_shapes=3, subdivisions=1)
    path = soup / "off" / "shape_001.off"
    v, f = read_shape(path)
    write_off(path, v[f].reshape(-1, 3), np.arange(3 * len(f)).reshape(-1, 3))
    caplog.clear()
    with caplog.at_level(logging.INFO, logger="rfmnet.data.shapeset"):
        _shapeset(soup.parent, "SOUP", CFG)
    assert "SOUP (test): 1 of 3 shapes repaired: merged N duplicate vertices (1)" in caplog.text
