"""The dataset reader: layouts, split specs, missing data, ``.vts`` ground truth, pairs, and
evaluation of exact / random maps on datasets made here (finer meshes, point clouds, a
``dist/*.mat`` with exact geodesics)."""

from __future__ import annotations

import logging
import shutil
import warnings

import numpy as np
import pytest
import scipy.io
import trimesh

from rfmnet.baselines import ground_truth_p2p
from rfmnet.data.datamodule import ShapePairDataModule
from rfmnet.data.layout import locate_dataset
from rfmnet.data.shapeset import ShapeSet
from rfmnet.data.splits import category, make_pairs, resolve_split
from rfmnet.data.vts import check_row_counts, read_vts
from rfmnet.errors import (
    ConfigError,
    CorrespondenceError,
    DatasetError,
    DatasetNotFoundError,
    ShapeReadError,
)
from rfmnet.geometry.io import write_off
from rfmnet.geometry.normalize import normalize
from rfmnet.geometry.preprocess import PreprocessConfig
from rfmnet.metrics.evaluate import evaluate_pairs

SMALL = PreprocessConfig(k=10, gradients=False)


def _shapeset(root, name, split="all", cfg=SMALL, **kw):
    return ShapeSet(root, name, split=split, preprocess=cfg, n_workers=1, progress=False, **kw)


def _gt_predictor(ss_x, ss_y):
    def predict(i, j):
        return ground_truth_p2p(ss_x[i], ss_y[j], *ss_x.pair_corres(i, ss_y, j))

    return predict


def _random_predictor(ss_x, ss_y, seed=0):
    rng = np.random.default_rng(seed)

    def predict(i, j):
        return rng.integers(0, ss_y[j].n_verts, ss_x[i].n_verts)

    return predict


# ---------------------------------------------------------------- layouts
def test_community_layout(make_dataset):
    folder = make_dataset("COMM", n_shapes=4, subdivisions=1, split=(3, 1))
    files = locate_dataset(folder.parent, "COMM")
    assert files.layout == "community" and files.folder == folder
    assert list(files.shapes) == ["shape_000", "shape_001", "shape_002", "shape_003"]
    assert files.shapes["shape_002"] == folder / "off" / "shape_002.off"
    assert files.corres_dir == folder / "corres" and files.dist_dir is None
    assert files.split_files == {"train": folder / "train.txt", "test": folder / "test.txt"}
    assert files.vts_path("shape_001") == folder / "corres" / "shape_001.vts"
    assert files.vts_path("nope") is None and files.dist_path("shape_001") is None
    assert resolve_split(files, "auto", "train") == ["shape_000", "shape_001", "shape_002"]
    assert resolve_split(files, "auto", "test") == ["shape_003"]


def _authors_layout(folder):
    """Turn a community-layout folder into the authors' layout."""
    (folder / "off").rename(folder / "shapes")
    (folder / "files_train.txt").write_text("shape_000.off\nshape_002.off\n\n")
    (folder / "files_test.txt").write_text("# test shapes\nshape_001\nshape_003.off\n")


def test_authors_layout_end_to_end(make_dataset):
    folder = make_dataset("AUTH", n_shapes=4, subdivisions=1)
    _authors_layout(folder)
    files = locate_dataset(folder.parent, "AUTH")
    assert files.layout == "authors"
    assert set(files.split_files) == {"train", "test"}
    assert resolve_split(files, "auto", "train") == ["shape_000", "shape_002"]
    assert resolve_split(files, "file", "test") == ["shape_001", "shape_003"]
    ss = _shapeset(folder.parent, "AUTH", split="auto", which="test")
    assert ss.names == ["shape_001", "shape_003"] and ss.has_corres
    acc = evaluate_pairs(ss, ss, [(0, 1), (1, 0)], _gt_predictor(ss, ss), progress=False)
    assert acc.summary("AUTH", "gt")["geo_err_mean"] < 1e-6


def test_explicit_shapes_subdir(make_dataset):
    folder = make_dataset("SUB", n_shapes=2, subdivisions=0)
    (folder / "off").rename(folder / "null_off")
    files = locate_dataset(folder.parent, "SUB", shapes_subdir="null_off")
    assert list(files.shapes) == ["shape_000", "shape_001"]
    with pytest.raises(DatasetNotFoundError, match="SUB/other/"):
        locate_dataset(folder.parent, "SUB", shapes_subdir="other")  # names SUB/other


def test_other_suffixes_are_found(make_dataset):
    folder = make_dataset("MIX", n_shapes=2, subdivisions=0)
    m = trimesh.creation.icosphere(0)
    m.export(folder / "off" / "extra.ply")
    (folder / "off" / "notes.txt").write_text("not a shape")
    files = locate_dataset(folder.parent, "MIX")
    assert list(files.shapes) == ["extra", "shape_000", "shape_001"]


def test_two_files_of_one_shape_name_are_an_error_listing_both(make_dataset):
    folder = make_dataset("TWICE", n_shapes=2, subdivisions=0)
    m = trimesh.creation.icosphere(1)  # a different shape under the same name
    m.export(folder / "off" / "shape_001.ply")
    with pytest.raises(DatasetError) as err:
        locate_dataset(folder.parent, "TWICE")  # the .ply used to replace the .off silently
    msg = str(err.value)
    assert str(folder / "off" / "shape_001.off") in msg
    assert str(folder / "off" / "shape_001.ply") in msg
    assert "remove or rename" in msg and "\n" not in msg
    with pytest.raises(DatasetError):
        _shapeset(folder.parent, "TWICE")
    (folder / "off" / "shape_001.ply").rename(folder / "off" / "shape_002.ply")  # the fix
    assert list(locate_dataset(folder.parent, "TWICE").shapes) == [
        "shape_000",
        "shape_001",
        "shape_002",
    ]


# ---------------------------------------------------------------- missing data
def test_missing_dataset_names_the_folder_and_the_files(tmp_path):
    with pytest.raises(DatasetNotFoundError) as info:
        locate_dataset(tmp_path / "data", "NOPE")
    msg = str(info.value)
    folder = tmp_path / "data" / "NOPE"
    assert str(folder) in msg
    assert f"{folder / 'off'}/*" in msg and f"{folder / 'shapes'}/*" in msg
    assert ".off" in msg and ".ply" in msg and ".obj" in msg
    assert "data.root" in msg and "RFMNET_DATA" in msg
    assert isinstance(info.value, FileNotFoundError)
    with pytest.raises(DatasetNotFoundError, match="remeshed FAUST"):
        locate_dataset(tmp_path, "FAUST_r")
    with pytest.raises(DatasetNotFoundError, match="NOPE"):
        _shapeset(tmp_path / "data", "NOPE")


@pytest.mark.parametrize("damage", ["garbage", "truncated"])
def test_unreadable_shape_file_in_a_dataset(make_dataset, damage):
    folder = make_dataset("JUNK", n_shapes=3, subdivisions=0)
    path = folder / "off" / "shape_001.off"
    if damage == "garbage":
        path.write_bytes(np.random.default_rng(0).bytes(300))
    else:
        path.write_text("\n".join(path.read_text().splitlines()[:-3]))
    with pytest.raises(ShapeReadError, match=r"shape_001\.off"):
        _shapeset(folder.parent, "JUNK", cfg=PreprocessConfig(k=5, gradients=False))


def test_empty_shapes_folder_is_missing(tmp_path):
    (tmp_path / "EMPTY" / "off").mkdir(parents=True)
    (tmp_path / "EMPTY" / "off" / "readme.md").write_text("nothing here")
    with pytest.raises(DatasetNotFoundError, match="EMPTY"):
        locate_dataset(tmp_path, "EMPTY")


# ---------------------------------------------------------------- split specs
@pytest.fixture
def five(make_dataset):
    folder = make_dataset("FIVE", n_shapes=5, subdivisions=0)
    return locate_dataset(folder.parent, "FIVE")


def test_split_specs(five, tmp_path):
    names = [f"shape_{i:03d}" for i in range(5)]
    assert resolve_split(five, "auto", "train") == names  # no list file: every shape
    assert resolve_split(five, "all", "test") == names
    assert resolve_split(five, "first:3", "train") == names[:3]
    assert resolve_split(five, "last:2", "test") == names[3:]
    assert resolve_split(five, "first:5", "train") == names
    assert resolve_split(five, "last:0", "test") == []
    listing = tmp_path / "my_list.txt"
    listing.write_text("shape_004\n# a comment\n\nshape_001.off\n")
    assert resolve_split(five, f"list:{listing}", "test") == ["shape_004", "shape_001"]
    assert resolve_split(five, ["shape_002", "shape_000"], "test") == ["shape_002", "shape_000"]
    assert resolve_split(five, ("shape_001",), "test") == ["shape_001"]


def test_split_spec_errors(five, tmp_path):
    with pytest.raises(DatasetNotFoundError, match=r"train\.txt.*files_train\.txt.*split=all"):
        resolve_split(five, "file", "train")
    with pytest.raises(ConfigError, match="first:6.*has 5 shapes"):
        resolve_split(five, "first:6", "train")
    with pytest.raises(DatasetNotFoundError, match="missing.txt does not exist"):
        resolve_split(five, f"list:{tmp_path / 'missing.txt'}", "test")
    with pytest.raises(ConfigError, match=r"names 1 shapes that are not in .*shape_999"):
        resolve_split(five, ["shape_000", "shape_999"], "test")
    for bad in ("half", "first:x", "first:-1", "middle:2", "list"):
        with pytest.raises(ConfigError, match="unknown split"):
            resolve_split(five, bad, "test")
    (five.folder / "test.txt").write_text("shape_001\nshape_042\n")
    files = locate_dataset(five.folder.parent, "FIVE")
    with pytest.raises(ConfigError, match="shape_042"):
        resolve_split(files, "auto", "test")


def test_empty_split_is_an_error(five):
    with pytest.raises(DatasetNotFoundError, match="is empty"):
        _shapeset(five.folder.parent, "FIVE", split="last:0")


# ---------------------------------------------------------------- pairs
def test_make_pairs_counts_and_modes():
    names = ["cat0", "cat1", "dog_0", "dog_1", "dog_12", "horse"]
    n = len(names)
    pairs = make_pairs(names)
    assert len(pairs) == n * (n - 1) == len(set(pairs))
    assert all(i != j for i, j in pairs)
    assert len(make_pairs(names, include_self=True)) == n * n
    assert [category(x) for x in names] == ["cat", "cat", "dog", "dog", "dog", "horse"]
    assert category("12") == "12"
    cat = make_pairs(names, mode="category")
    assert len(cat) == 2 + 6
    assert all(category(names[i]) == category(names[j]) for i, j in cat)
    cross = make_pairs(names[:2], names[2:])
    assert len(cross) == 2 * 4 and (1, 3) in cross
    assert make_pairs(names[:2], names[:3], mode="category") == [(0, 0), (0, 1), (1, 0), (1, 1)]
    with pytest.raises(ConfigError, match="unknown pair mode 'some'"):
        make_pairs(names, mode="some")


def _datamodule(root, name, **kw):
    args = dict(
        root=str(root), k=10, preprocess={"k": 10, "gradients": False}, n_workers=1, progress=False
    )
    return ShapePairDataModule(name=name, **{**args, **kw})


def test_datamodule_test_pairs_and_items(make_dataset):
    folder = make_dataset("DM", n_shapes=5, subdivisions=1, split=(2, 3))
    dm = _datamodule(folder.parent, "DM")
    dm.setup("fit")
    assert dm.train_set.names == ["shape_000", "shape_001"]
    assert dm.test_set.names == ["shape_002", "shape_003", "shape_004"]
    test = dm.test_pairs()
    assert len(test) == 3 * 2 and len(dm.train_pairs()) == 2
    item = test[0]
    i, j = item["index"]
    assert item["x"]["name"] == dm.test_set.names[i] and item["y"]["name"] == dm.test_set.names[j]
    assert item["x"]["evecs"].shape == (dm.test_set[i].n_verts, 10)
    assert item["x"]["feat"].shape == (dm.test_set[i].n_verts, 16)
    assert item["x"]["corres"].shape == item["y"]["corres"].shape
    assert len(dm.test_pairs(cap=4)) == 4
    dm_self = _datamodule(folder.parent, "DM", include_self=True)
    dm_self.setup("fit")
    assert len(dm_self.train_pairs()) == 4 and len(dm_self.test_pairs()) == 6


def test_datamodule_category_pairs(make_dataset):
    folder = make_dataset("CAT", n_shapes=5, subdivisions=0)
    for old, new in zip(
        [f"shape_{i:03d}" for i in range(5)],
        ["cat0", "cat1", "dog0", "dog1", "dog2"],
        strict=True,
    ):
        (folder / "off" / f"{old}.off").rename(folder / "off" / f"{new}.off")
        (folder / "corres" / f"{old}.vts").rename(folder / "corres" / f"{new}.vts")
    dm = _datamodule(
        folder.parent, "CAT", pairs="category", k=5, preprocess={"k": 5, "gradients": False}
    )
    dm.setup("test")
    pairs = dm.test_pairs().pairs
    assert len(pairs) == 2 + 6
    names = dm.test_set.names
    assert all(names[i][:3] == names[j][:3] and i != j for i, j in pairs)


def test_cross_dataset_test_name(make_dataset):
    make_dataset("TRAIN_A", n_shapes=2, subdivisions=1, seed=1)
    folder_b = make_dataset("TEST_B", n_shapes=3, subdivisions=1, seed=2)
    dm = _datamodule(folder_b.parent, "TRAIN_A", test_name="TEST_B")
    dm.setup("fit")
    assert dm.train_set.name == "TRAIN_A" and len(dm.train_set) == 2
    assert dm.test_set.name == "TEST_B" and len(dm.test_set) == 3
    ds = dm.test_pairs()
    assert ds.set_x is dm.test_set and len(ds) == 6
    acc = evaluate_pairs(
        ds.set_x, ds.set_y, ds.pairs, _gt_predictor(ds.set_x, ds.set_y), progress=False
    )
    assert acc.summary("TEST_B", "gt")["geo_err_mean"] < 1e-6


def test_datamodule_config_errors(make_dataset):
    folder = make_dataset("CFG", n_shapes=2, subdivisions=0)
    with pytest.raises(ConfigError, match="model k=20 is larger.*preprocess.k=10"):
        _datamodule(folder.parent, "CFG", k=20)
    with pytest.raises(ConfigError, match="full_name"):
        _datamodule(folder.parent, "CFG", pairs="partial")


# ---------------------------------------------------------------- .vts files
def _vts(tmp_path, text, name="s.vts"):
    path = tmp_path / name
    path.write_text(text) if isinstance(text, str) else path.write_bytes(text)
    return path


def test_read_vts_converts_to_zero_based(tmp_path):
    idx = read_vts(_vts(tmp_path, "3\n1\n  2\n5\n\n"), 5)
    assert idx.dtype == np.int64
    np.testing.assert_array_equal(idx, [2, 0, 1, 4])
    np.testing.assert_array_equal(read_vts(_vts(tmp_path, "1.0 2.0\n"), 2), [0, 1])


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("1\n2\n6\n", r"range over \[1, 6\] but the shape has 5 vertices; expected 1-based"),
        ("0\n1\n4\n", "looks 0-based"),
        ("1\n-2\n", r"range over \[-2, 1\]"),
        ("1\n2.5\n", "must be integers"),
        ("1\nnan\n", "must be integers"),
        ("1\ntwo\n", "cannot read as a list of vertex indices"),
        ("", "empty correspondence file"),
        ("\n  \n", "empty correspondence file"),
        (b"\x89PNG\r\n\x1a\n\xff\xfe\x00", "cannot read"),
    ],
)
def test_bad_vts_files(tmp_path, content, match):
    with pytest.raises(CorrespondenceError, match=match) as info:
        read_vts(_vts(tmp_path, content, "bad.vts"), 5)
    assert "bad.vts" in str(info.value)


def test_huge_vts_entry_is_reported_cleanly(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(CorrespondenceError) as info:
            read_vts(_vts(tmp_path, "1\n1e40\n", "huge.vts"), 5)
    assert "-9223372036854775808" not in str(info.value)


def test_missing_vts_file(tmp_path):
    with pytest.raises(CorrespondenceError, match="nothing.vts"):
        read_vts(tmp_path / "nothing.vts", 5)


def test_row_count_mismatch_names_the_odd_files():
    corres = {"a": np.zeros(10), "b": np.zeros(10), "c": np.zeros(9), "d": np.zeros(10)}
    with pytest.raises(CorrespondenceError, match=r"most have 10.*mismatched: c \(9 rows\)"):
        check_row_counts(corres, "DS")
    check_row_counts({"a": np.zeros(3), "b": np.zeros(3)}, "DS")
    check_row_counts({}, "DS")


@pytest.mark.parametrize(
    ("damage", "error", "match"),
    [
        ("zero_based", CorrespondenceError, "shape_001.vts.*looks 0-based"),
        ("out_of_range", CorrespondenceError, r"shape_001.vts.*\[1, 43\].*42 vertices"),
        ("non_integer", CorrespondenceError, "shape_001.vts.*integers"),
        ("short", CorrespondenceError, r"different row counts.*shape_001 \(41 rows\)"),
    ],
)
def test_bad_vts_through_shapeset(make_dataset, damage, error, match):
    folder = make_dataset("BADVTS", n_shapes=3, subdivisions=1)
    path = folder / "corres" / "shape_001.vts"
    rows = np.loadtxt(path, dtype=np.int64)
    if damage == "zero_based":
        rows = rows - 1
    elif damage == "out_of_range":
        rows[5] = 43
    elif damage == "short":
        rows = rows[:-1]
    text = "\n".join(map(str, rows)) + "\n"
    if damage == "non_integer":
        text = text.replace("\n", ".5\n", 1)
    path.write_text(text)
    with pytest.raises(error, match=match):
        _shapeset(folder.parent, "BADVTS", cfg=PreprocessConfig(k=5, gradients=False))


def test_missing_vts_through_shapeset(make_dataset):
    folder = make_dataset("NOVTS", n_shapes=3, subdivisions=0)
    (folder / "corres" / "shape_002.vts").unlink()
    cfg = PreprocessConfig(k=5, gradients=False)
    ss = _shapeset(folder.parent, "NOVTS", cfg=cfg)
    assert not ss.has_corres and ss[2].corres is None and ss[0].corres is not None
    with pytest.raises(DatasetNotFoundError, match="shape_002"):
        ss.pair_corres(0, ss, 2)
    with pytest.raises(DatasetNotFoundError, match=r"corres/shape_002\.vts"):
        _shapeset(folder.parent, "NOVTS", cfg=cfg, require_corres=True)


def test_gt_baseline_with_no_surviving_ground_truth_names_the_pair(make_dataset):
    """``components=largest`` drops shape_000's body (a bigger sphere was added beside it), and
    with it every ground-truth row: the gt map used to crash with an IndexError."""
    from rfmnet.geometry.io import read_shape

    folder = make_dataset("LARGEST", n_shapes=3, subdivisions=1)
    path = folder / "off" / "shape_000.off"
    v, f = read_shape(path)
    big = trimesh.creation.icosphere(3)  # 642 vertices, 10x the body's size, far away
    write_off(path, np.vstack([v, 10 * big.vertices + 50]), np.vstack([f, big.faces + len(v)]))
    cfg = PreprocessConfig(k=5, gradients=False, components="largest")
    ss = _shapeset(folder.parent, "LARGEST", cfg=cfg)
    assert ss[0].n_verts == 642 and (ss[0].corres == -1).all()
    predict = _gt_predictor(ss, ss)
    with pytest.raises(CorrespondenceError) as err:
        predict(0, 1)
    msg = str(err.value)
    assert msg.startswith("pair shape_000->shape_001: no ground-truth row is present")
    assert "data.preprocess.components=keep" in msg and "\n" not in msg
    with pytest.raises(CorrespondenceError, match="pair shape_002->shape_000"):
        evaluate_pairs(ss, ss, [(1, 2), (2, 0)], predict, progress=False)
    # the pairs that keep their ground truth still evaluate exactly
    acc = evaluate_pairs(ss, ss, [(1, 2), (2, 1)], predict, progress=False)
    assert acc.summary("LARGEST", "gt")["geo_err_mean"] < 1e-6


# ---------------------------------------------------------------- evaluation on larger shapes
def _torus_template():
    """An asymmetric bumpy torus with 5000 vertices."""
    m = trimesh.creation.torus(1.0, 0.4, major_sections=100, minor_sections=50)
    v = np.asarray(m.vertices, dtype=np.float64)
    x, y, z = v.T
    bump = 1 + 0.12 * np.sin(2 * x + 0.4) * np.cos(3 * y) + 0.08 * np.exp(-((x - 1) ** 2 + y**2))
    return v * bump[:, None] * np.array([1.3, 1.0, 0.9]), np.asarray(m.faces, dtype=np.int64)


def _write_family(root, name, v0, f0, n_shapes, rows, cloud=False, seed=0, rigid=False):
    """Re-indexed, deformed copies of a template with ``.vts`` rows ``rows`` (template vertex
    ids); ``rigid``: only rotation, uniform scale and translation (isometric up to scale)."""
    rng = np.random.default_rng(seed)
    folder = root / name
    (folder / "off").mkdir(parents=True)
    (folder / "corres").mkdir()
    for s in range(n_shapes):
        perm = rng.permutation(len(v0))  # new vertex p is template vertex perm[p]
        inv = np.argsort(perm)
        v = v0.copy()
        if not rigid:
            a, b = rng.uniform(-0.1, 0.1, 2)
            v = np.stack([v[:, 0], v[:, 1] + a * v[:, 0] ** 2, v[:, 2] + b * v[:, 0] * v[:, 1]], 1)
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        v = v @ (q * np.sign(np.linalg.det(q))).T * rng.uniform(0.5, 2.0) + rng.normal(size=3)
        write_off(folder / "off" / f"shape_{s:03d}.off", v[perm], None if cloud else inv[f0])
        np.savetxt(folder / "corres" / f"shape_{s:03d}.vts", inv[rows] + 1, fmt="%d")
    return folder


@pytest.mark.parametrize("cloud", [False, True], ids=["mesh", "cloud"])
def test_5k_vertex_shapes_gt_is_exact_and_random_is_far(tmp_path, cloud):
    v0, f0 = _torus_template()
    rows = np.random.default_rng(1).choice(len(v0), 120, replace=False)
    _write_family(tmp_path, "TORI", v0, f0, n_shapes=2, rows=rows, cloud=cloud)
    ss = _shapeset(
        tmp_path, "TORI", cfg=PreprocessConfig(k=20, gradients=False), cache_dir=tmp_path / "cache"
    )
    assert [s.n_verts for s in ss.shapes] == [5000] * 2
    assert all(s.is_cloud == cloud for s in ss.shapes)
    pairs = make_pairs(ss.names)
    gt = evaluate_pairs(ss, ss, pairs, _gt_predictor(ss, ss), progress=False)
    rnd = evaluate_pairs(ss, ss, pairs, _random_predictor(ss, ss), progress=False)
    gt_sum, rnd_sum = gt.summary("TORI", "gt"), rnd.summary("TORI", "random")
    assert gt_sum["n_pairs"] == 2 and gt_sum["n_rows"] == 2 * 120
    assert gt_sum["geo_err_mean"] < 1e-6
    # random vertices on a unit-area torus: a mean error of tens of percent of sqrt(area)
    assert rnd_sum["geo_err_mean"] > 15.0
    assert rnd_sum["pck_auc"] < 0.5 < gt_sum["pck_auc"]


# ---------------------------------------------------------------- dist/*.mat
def _plate():
    """A jittered, convex 15 x 9 planar grid: geodesics are exactly Euclidean distances."""
    xs, ys = np.meshgrid(np.linspace(0, 1.4, 15), np.linspace(0, 0.8, 9))
    v = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], 1)
    inner = (xs.ravel() > 0) & (xs.ravel() < 1.4) & (ys.ravel() > 0) & (ys.ravel() < 0.8)
    v[inner, :2] += np.random.default_rng(0).uniform(-0.03, 0.03, (inner.sum(), 2))
    f = []
    for r in range(8):
        for c in range(14):
            a = r * 15 + c
            f += [[a, a + 1, a + 16], [a, a + 16, a + 15]]
    return v, np.array(f)


def _write_dist(folder, scale_to_file=False):
    """dist/NAME.mat: exact geodesic matrix of each normalized shape (or of the shape as written
    in the file, when ``scale_to_file``)."""
    from rfmnet.geometry.io import read_shape

    (folder / "dist").mkdir(exist_ok=True)
    exact = {}
    for path in sorted((folder / "off").glob("*.off")):
        v, f = read_shape(path)
        vn, _, _ = normalize(v, f)
        d = np.linalg.norm(vn[:, None] - vn[None], axis=-1)
        exact[path.stem] = d
        raw = np.linalg.norm(v[:, None] - v[None], axis=-1) if scale_to_file else d
        scipy.io.savemat(folder / "dist" / f"{path.stem}.mat", {"dist": raw})
    return exact


@pytest.mark.parametrize("scale_to_file", [False, True], ids=["unit_area", "file_scale"])
def test_dist_mat_is_used_by_the_oracle(tmp_path, caplog, scale_to_file):
    v0, f0 = _plate()
    folder = _write_family(tmp_path, "PLATE", v0, f0, 3, rows=np.arange(len(v0)), rigid=True)
    exact = _write_dist(folder, scale_to_file)
    with caplog.at_level(logging.WARNING, logger="rfmnet.data.shapeset"):
        ss = _shapeset(tmp_path, "PLATE", cfg=PreprocessConfig(k=10, gradients=False))
        oracles = [ss.oracle(i) for i in range(3)]
    assert ("rescaling" in caplog.text) == scale_to_file
    pairs = make_pairs(ss.names)
    rng = np.random.default_rng(4)
    maps = {p: rng.integers(0, len(v0), len(v0)) for p in pairs}
    acc = evaluate_pairs(ss, ss, pairs, lambda i, j: maps[(i, j)], progress=False)
    expected = []
    for i, j in pairs:
        cx, cy = ss.pair_corres(i, ss, j)
        expected.append(exact[ss.names[j]][maps[(i, j)][cx], cy].mean())
    # file scale: divided by exactly sqrt(area) (a factor matched, never estimated)
    rtol = 1e-6 if scale_to_file else 1e-9
    np.testing.assert_allclose(acc.pair_means(), expected, rtol=rtol)
    assert all(o.n_computed == 0 for o in oracles)  # no geodesic row was computed
    # and the ground truth is exact on these isometric copies
    gt = evaluate_pairs(ss, ss, pairs, _gt_predictor(ss, ss), progress=False)
    assert gt.summary("PLATE", "gt")["geo_err_mean"] == 0.0


def test_dist_mat_is_ignored_when_repairs_reindex_the_shape(tmp_path, caplog):
    v0, f0 = _plate()
    folder = _write_family(tmp_path, "PLATE2", v0, f0, 2, rows=np.arange(len(v0)), rigid=True)
    _write_dist(folder)
    # an extra unreferenced vertex in one file: it is dropped, so the .mat no longer fits
    from rfmnet.geometry.io import read_shape

    v, f = read_shape(folder / "off" / "shape_001.off")
    write_off(folder / "off" / "shape_001.off", np.concatenate([v, [[9.0, 9.0, 9.0]]]), f)
    shutil.copy(folder / "dist" / "shape_001.mat", folder / "dist" / "unused.mat")
    with caplog.at_level(logging.WARNING, logger="rfmnet.data.shapeset"):
        ss = _shapeset(tmp_path, "PLATE2", cfg=PreprocessConfig(k=10, gradients=False))
        oracle = ss.oracle(1)
    assert "ignored because preprocessing repaired the mesh" in caplog.text
    d = oracle.distances(np.array([0]), np.array([5]))
    assert np.isfinite(d).all() and d[0] > 0


def test_a_partial_shape_keeps_its_area_fraction_and_a_smaller_spectrum(tmp_path):
    """A partial shape is scaled by its full shape's area, not its own (SPEC "Partial shapes"):
    a part of 25-35 % of a shape keeps that fraction of the area, and with it the paper's
    ``k_M < k_N``. Scaled to unit area on its own (what the reader did before), its spectrum
    would span the full shape's and ``k_M`` would be ``k_N``."""
    from synthdata import write_partial_datasets

    from rfmnet.fmap.partial import partial_k
    from rfmnet.geometry.preprocess import load_shape

    write_partial_datasets(tmp_path, "FULL", {"PART": "cuts"})
    pre = PreprocessConfig(k=30, gradients=False, components="keep")
    full = ShapeSet(tmp_path, "FULL", split="all", preprocess=pre, cache_dir=None, n_workers=1)
    part = ShapeSet(
        tmp_path, "PART", split="all", preprocess=pre, cache_dir=None, n_workers=1, partial_of=full
    )
    checked = 0
    for i, shape in enumerate(part.shapes):
        whole = full[part.full_index(i)]
        assert whole.mass.sum() == pytest.approx(1.0, rel=1e-4)
        fraction = shape.area / whole.area  # areas as read
        if shape.n_verts == whole.n_verts:  # the stand-ins' second "half" is the whole shape
            assert shape.mass.sum() == pytest.approx(1.0, rel=1e-4)
            continue
        checked += 1
        assert 0.2 < fraction < 0.9
        assert shape.mass.sum() == pytest.approx(fraction, rel=1e-4)
        k_m = partial_k(shape.evals, whole.evals, 30)
        assert k_m < 30
        alone = load_shape(tmp_path / "PART" / "off" / f"{part.names[i]}.off", pre)  # on its own
        assert alone.mass.sum() == pytest.approx(1.0, rel=1e-4)
        np.testing.assert_allclose(alone.evals[1:] / fraction, shape.evals[1:], rtol=1e-3)
    assert checked == 2


def test_a_partial_point_cloud_keeps_its_own_unit_area(tmp_path):
    """A cloud's area is an estimate from its points (noise inflates it), so the full shape's
    scale is for meshes only: a faceless shape ignores ``reference_area``, in its geometry and
    in its cache key."""
    from dataclasses import replace

    from rfmnet.geometry.cache import OperatorCache
    from rfmnet.geometry.preprocess import preprocess_cached

    rng = np.random.default_rng(0)
    pts = rng.standard_normal((400, 3))
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)  # a sphere's points
    no_faces = np.zeros((0, 3), np.int64)
    pre = PreprocessConfig(k=10, gradients=False)
    cache = OperatorCache(tmp_path)
    own = preprocess_cached(pts, no_faces, pre, cache)
    scaled = preprocess_cached(pts, no_faces, replace(pre, reference_area=40.0), cache)
    np.testing.assert_array_equal(own.verts, scaled.verts)
    assert len(list(tmp_path.rglob("*.npz"))) == 1  # one cache entry for both
