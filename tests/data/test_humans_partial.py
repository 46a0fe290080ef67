"""The partial benchmark of the generated humans (``rfmnet.data.humans.partial`` and
``partialset``): cuts and holes in the SHREC'16 layout, ground truth on the null shapes.

Unit tests run on synthetic ellipsoids. The integration tests generate a tiny dataset with its
partial folders once per session (1 training subject in 2 poses, 2 test subjects in 2 test
poses, 1 validation subject in 2 poses, ~1,000 vertices, one partial shape per kind and other
pose of each split: ~30 s on idle cores); they need anny's model (see
``tests/data/test_humans.py``).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh
from benchdata import assert_second_run_writes_nothing, ellipsoid, gt_summary, mesh_area, vts_rows

from rfmnet.data.humans import (
    HumansConfig,
    PartialConfig,
    VariantConfig,
    generate_humans,
    is_complete,
    read_manifest,
    small_config,
)
from rfmnet.data.humans import partial as PT
from rfmnet.data.humans import remesh as R
from rfmnet.data.humans.partialset import null_name, partial_layout, partial_name
from rfmnet.errors import ConfigError
from rfmnet.geometry.closest import closest_points
from rfmnet.geometry.io import read_shape

# ------------------------------------------------------------------------------------------
# Cutting a mesh along a field.


def test_cut_by_field_splits_the_crossed_faces_on_the_zero_level():
    verts, faces = ellipsoid(3)
    field = verts[:, 0] - 0.1
    piece = PT.cut_by_field(verts, faces, field)
    rest = PT.cut_by_field(verts, faces, -field)
    assert piece.area + rest.area == pytest.approx(mesh_area(verts, faces), rel=1e-12)
    x = piece.verts[:, 0]
    assert x.min() >= 0.1 - 1e-12  # nothing of the other side is kept
    border = np.unique(_border_edges(piece.faces))
    np.testing.assert_allclose(x[border], 0.1, atol=1e-12)  # the cut follows the plane
    assert trimesh.Trimesh(piece.verts, piece.faces, process=False).is_winding_consistent
    # each triangle lies in the template face it remembers
    centers = piece.verts[piece.faces].mean(axis=1)
    bary = PT.barycentric(verts[faces[piece.parent]], centers)
    assert bary.min() > -1e-9
    np.testing.assert_allclose(PT.transfer(piece.parent, bary, faces, verts), centers, atol=1e-12)
    assert PT.partial_problems(piece.verts, piece.faces) == []
    assert PT.boundary_loops(piece.faces) == 1
    slab = PT.cut_by_field(verts, faces, 0.3 - np.abs(verts[:, 0]))
    assert PT.boundary_loops(slab.faces) == 2


def _border_edges(faces):
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    uniq, counts = np.unique(edges, axis=0, return_counts=True)
    return uniq[counts == 1]


def test_largest_piece_is_the_largest_by_area_not_by_faces():
    big_v, big_f = ellipsoid(1)
    small_v, small_f = ellipsoid(3)
    verts = np.concatenate([3.0 * big_v, small_v + 10.0])
    faces = np.concatenate([big_f, small_f + len(big_v)])
    both = PT.Piece(verts, faces, np.arange(len(faces)))
    kept = PT.largest_piece(both)
    assert len(kept.faces) == len(big_f) < len(small_f)
    np.testing.assert_array_equal(kept.parent, np.arange(len(big_f)))


def test_partial_problems():
    verts, faces = ellipsoid(2)
    assert PT.partial_problems(verts, faces) == ["no boundary"]
    half = PT.cut_by_field(verts, faces, verts[:, 2])
    two = PT.Piece(
        np.concatenate([half.verts, half.verts + 5.0]),
        np.concatenate([half.faces, half.faces + len(half.verts)]),
        np.zeros(2 * len(half.faces), np.int64),
    )
    assert PT.partial_problems(two.verts, two.faces) == ["2 connected components"]


# ------------------------------------------------------------------------------------------
# Random cuts and holes.


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cuts_keep_their_area_fraction_in_one_piece(seed):
    verts, faces = ellipsoid()
    cfg = PartialConfig()
    rng = np.random.default_rng(seed)
    while (out := PT.draw_cut(verts, faces, rng, cfg)) is None:
        pass
    piece, info = out
    fraction = piece.area / mesh_area(verts, faces)
    assert cfg.min_fraction <= fraction <= cfg.max_fraction
    assert info["area_fraction"] == pytest.approx(fraction, abs=1e-6)
    assert 1 <= len(info["planes"]) <= cfg.max_planes
    assert PT.partial_problems(piece.verts, piece.faces) == []
    first, second = (PT.draw_cut(verts, faces, np.random.default_rng(seed), cfg) for _ in "ab")
    assert (first is None) == (second is None)  # the same draw from the same seed
    if first is not None:
        np.testing.assert_array_equal(first[0].verts, second[0].verts)
        assert first[1] == second[1]


@pytest.mark.parametrize("seed", [0, 1])
def test_holes_are_separate_discs_of_their_area(seed):
    verts, faces = ellipsoid()
    cfg = PartialConfig()
    rng = np.random.default_rng(seed)
    while (out := PT.draw_holes(verts, faces, rng, cfg)) is None:
        pass
    piece, info = out
    n = len(info["centers"])
    assert cfg.min_holes <= n <= cfg.max_holes
    assert PT.boundary_loops(piece.faces) == n  # one loop per disc: none touch
    removed = 1.0 - piece.area / mesh_area(verts, faces)
    assert n * cfg.min_hole_area - 0.005 <= removed <= n * cfg.max_hole_area + 0.005
    assert PT.partial_problems(piece.verts, piece.faces) == []
    # every vertex kept is outside every disc (edge-graph distances)
    from scipy.sparse.csgraph import dijkstra

    kept = _template_vertices(piece, verts)

    graph = PT._edge_graph(verts, faces)
    for center, radius in zip(info["centers"], info["radii"], strict=True):
        assert dijkstra(graph, indices=center)[kept].min() >= radius - 1e-9


def _template_vertices(piece, verts) -> np.ndarray:
    """Indices of the template vertices that the piece keeps (not the new cut points)."""
    from scipy.spatial import cKDTree

    d, idx = cKDTree(verts).query(piece.verts)
    return idx[d < 1e-12]


# ------------------------------------------------------------------------------------------
# Ground truth.


def test_ground_truth_on_the_null_pose_itself_is_the_identity():
    """A partial shape whose vertices are null-shape vertices maps each to itself."""
    template, faces = ellipsoid()
    null_v, null_f = R.isotropic_remesh(template, faces, 800, iterations=3)
    keep = null_v[null_f].mean(axis=1)[:, 0] > 0.2
    sub = np.unique(null_f[keep])
    whole = PT.Piece(template, faces, np.arange(len(faces)))
    gt = PT.ground_truth(null_v[sub], whole, template, faces, template, null_v)
    np.testing.assert_array_equal(gt, sub)


def test_ground_truth_follows_the_body_point_into_another_pose():
    """Poses that are affine images of the template keep barycentric coordinates: the ground
    truth of a partial vertex is the null vertex nearest to its image under the map between the
    two poses."""
    template, faces = ellipsoid()
    rot = trimesh.transformations.rotation_matrix(0.7, [1.0, 2.0, 0.5])[:3, :3]
    m_pose, t_pose = np.diag([1.3, 0.8, 1.1]) @ rot, np.array([0.2, -0.1, 0.3])
    m_null, t_null = np.diag([0.9, 1.2, 1.0]), np.array([-0.3, 0.0, -0.1])
    pose = template @ m_pose.T + t_pose
    null = template @ m_null.T + t_null
    null_v, null_f = R.isotropic_remesh(null, faces, 1500, iterations=3)
    cfg = PartialConfig()
    rng = np.random.default_rng(0)
    while (out := PT.draw_cut(pose, faces, rng, cfg)) is None:
        pass
    piece = out[0]
    pv, pf = R.isotropic_remesh(piece.verts, piece.faces, 900, 5, 0.5, preserve_boundary=True)
    assert PT.partial_problems(pv, pf) == []
    gt = PT.ground_truth(pv, piece, pose, faces, null, null_v)
    # the affine map pose -> template -> null, applied to the partial vertices
    expected = ((pv - t_pose) @ np.linalg.inv(m_pose).T) @ m_null.T + t_null  # [P, 3]
    _, _, off_surface = closest_points(pose, faces, pv)
    assert off_surface.max() < 1e-6  # the remeshing put its vertices on the surface
    assert np.mean(gt == R.nearest_vertices(expected, null_v)) > 0.99
    edge = np.sqrt(mesh_area(null_v, null_f) / (0.866 * len(null_v)))
    assert np.linalg.norm(null_v[gt] - expected, axis=1).max() < edge


# ------------------------------------------------------------------------------------------
# Config and names.


def test_partial_config_round_trips_and_stays_out_of_old_manifests():
    assert "partial" not in HumansConfig().to_dict()  # the folders written before it match
    cfg = HumansConfig(partial=PartialConfig(copies=3))
    again = HumansConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg and again.partial == PartialConfig(copies=3)
    assert cfg.to_dict()["partial"]["train_copies"] == 1
    # a test-only benchmark (what generator version 2 wrote) records no train_copies, and a
    # manifest without it reads back as test-only
    old = HumansConfig(partial=PartialConfig(train_copies=0)).to_dict()
    assert "train_copies" not in old["partial"]
    assert HumansConfig.from_dict(old).partial.train_copies == 0
    assert cfg.without_partial() == HumansConfig()
    assert cfg.partial_names() == {
        "null": "HUMANS_null",
        "cuts": "HUMANS_cuts",
        "holes": "HUMANS_holes",
    }
    assert HumansConfig().partial_names() == {}


@pytest.mark.parametrize(
    "overrides,match",
    [
        ({"n_test_poses": 1}, "n_test_poses >= 2"),
        ({"partial": PartialConfig(null_pose=5)}, "null_pose=5"),
        ({"partial": PartialConfig(min_fraction=0.9, max_fraction=0.5)}, "min_fraction"),
        ({"partial": PartialConfig(min_holes=4, max_holes=2)}, "min_holes"),
        ({"partial": PartialConfig(max_hole_area=0.2)}, "half of the area"),
        ({"partial": PartialConfig(copies=0)}, "copies"),
        ({"partial": PartialConfig(train_copies=-1)}, "train_copies=-1"),
        ({"n_train_poses": 1}, "at least 2 poses in the training split"),
        ({"n_val_poses": 1}, "at least 2 in the validation split"),
        ({"variants": (VariantConfig("_cuts", "iso"),)}, "partial benchmark's folders"),
    ],
)
def test_partial_config_validation(overrides, match):
    cfg = HumansConfig(**({"partial": PartialConfig()} | overrides))
    with pytest.raises(ConfigError, match=match):
        cfg.validate()


def test_every_partial_name_holds_exactly_one_null_name_as_a_token():
    """The rule by which ``ShapeSet.full_index`` finds a partial shape's full shape."""
    cfg = HumansConfig(partial=PartialConfig())
    subjects, null_pose, poses = partial_layout(cfg)
    assert subjects == [8, 9, 10, 11] and null_pose == 10 and poses == [11, 12, 13, 14]
    layouts = {split: partial_layout(cfg, split=split) for split in ("train", "test", "val")}
    assert layouts["train"] == (list(range(8)), 0, list(range(1, 10)))
    assert layouts["val"] == ([12, 13, 14], 15, [16, 17])
    nulls = [null_name(s) for subjects, _, _ in layouts.values() for s in subjects]
    assert len(set(nulls)) == 15
    for subjects, _, poses in layouts.values():
        for s in subjects:
            for p in poses:
                for c in range(cfg.partial.copies):
                    tokens = set(partial_name(s, p, c).split("_"))
                    assert [n for n in nulls if n in tokens] == [null_name(s)]


# ------------------------------------------------------------------------------------------
# Integration: a tiny generated dataset with its partial folders (needs anny).


def _partial_config() -> HumansConfig:
    return small_config(
        n_train_subjects=1,
        n_train_poses=2,
        n_test_subjects=2,
        n_test_poses=2,
        n_val_subjects=1,
        n_val_poses=2,
        variants=(),
        name="HUMANS_part",
        partial=PartialConfig(copies=1),
    )


@pytest.fixture(scope="session")
def humans_partial(tmp_path_factory):
    pytest.importorskip("anny")
    pytest.importorskip("pymeshlab")
    root = tmp_path_factory.mktemp("humans_partial")
    cfg = _partial_config()
    generate_humans(root, cfg, n_workers=2, progress=False)
    return root, cfg


SPLITS = ("train", "test", "val")


def _shapes(root: Path, cfg: HumansConfig, kind: str) -> list[dict]:
    return read_manifest(root / cfg.partial_names()[kind])["shapes"]


def test_folders_and_names_follow_the_shrec16_layout(humans_partial):
    root, cfg = humans_partial
    names = cfg.partial_names()
    null = sorted(p.stem for p in (root / names["null"] / "off").glob("*.off"))
    assert null == ["s00", "s01", "s02", "s03"] and not (root / names["null"] / "corres").exists()
    lists = {split: (root / names["null"] / f"{split}.txt").read_text().split() for split in SPLITS}
    assert lists == {"train": ["s00"], "test": ["s01", "s02"], "val": ["s03"]}
    null_pose = {"s00": "p00", "s01": "p02", "s02": "p02", "s03": "p04"}  # each split's first
    for entry in _shapes(root, cfg, "null"):  # the full shape of the dataset, byte for byte
        assert entry["same_as_full_shape"]
        assert entry["full_shape"] == f"{entry['name']}_{null_pose[entry['name']]}"
        same = root / cfg.name / "off" / f"{entry['full_shape']}.off"
        assert (
            same.read_bytes()
            == (root / names["null"] / "off" / f"{entry['name']}.off").read_bytes()
        )
    for kind in ("cuts", "holes"):
        folder = root / names[kind]
        lists = {split: (folder / f"{split}.txt").read_text().split() for split in SPLITS}
        assert lists == {
            "train": ["s00_p01_c0"],  # the training subject in its other training pose
            "test": ["s01_p03_c0", "s02_p03_c0"],
            "val": ["s03_p05_c0"],
        }
        listed = sorted(n for names_in in lists.values() for n in names_in)
        assert sorted(p.stem for p in (folder / "corres").glob("*.vts")) == listed
        dataset = {
            split: (root / cfg.name / f"{split}.txt").read_text().split() for split in SPLITS
        }
        for split, names_in in lists.items():  # each in its split's subjects and poses
            assert {n.rsplit("_", 1)[0] for n in names_in} <= set(dataset[split])
    assert is_complete(root / cfg.name, cfg, verify_hashes=True)
    assert is_complete(root / cfg.name, cfg.without_partial(), verify_hashes=True)


def test_partial_ground_truth_agrees_with_the_datasets_template_rows(humans_partial):
    """Independent of the barycentric transfer: a partial vertex -> the nearest vertex of the
    full shape of its pose (it is written in that shape's frame) -> a template row of that
    shape's .vts -> the null pose's vertex in that row. The two agree up to the nearest-vertex
    errors of the rows: two nearest-vertex steps of up to about an edge each, through whichever
    of the ~12 template rows of a vertex comes first (a median of 0 to 0.65 edge lengths on the
    shapes of this fixture). The exact check is the next test."""
    from scipy.spatial import cKDTree

    root, cfg = humans_partial
    edge = np.sqrt(1 / (0.866 * cfg.target_vertices))  # unit-area edge length
    null_folder = root / cfg.partial_names()["null"]
    null_pose = {e["name"]: e["full_shape"] for e in _shapes(root, cfg, "null")}
    for kind in ("cuts", "holes"):
        folder = root / cfg.partial_names()[kind]
        for entry in _shapes(root, cfg, kind):
            pv, _ = read_shape(folder / "off" / f"{entry['name']}.off")
            gt = np.loadtxt(folder / "corres" / f"{entry['name']}.vts", dtype=np.int64) - 1
            nv, _ = read_shape(null_folder / "off" / f"{entry['null_shape']}.off")
            assert len(gt) == len(pv) and gt.min() >= 0 and gt.max() < len(nv)
            fv, _ = read_shape(root / cfg.name / "off" / f"{entry['full_shape']}.off")
            rows_pose = vts_rows(root / cfg.name, entry["full_shape"])
            rows_null = vts_rows(root / cfg.name, null_pose[entry["null_shape"]])
            hit = np.unique(rows_pose)  # full-shape vertices some template row lands on
            row_of = np.full(len(fv), -1)
            row_of[rows_pose[::-1]] = np.arange(len(rows_pose))[::-1]  # first row of each
            nearest = hit[cKDTree(fv[hit]).query(pv)[1]]
            via_rows = rows_null[row_of[nearest]]
            err = np.linalg.norm(nv[gt] - nv[via_rows], axis=1) / edge
            assert np.median(err) < 0.8 and np.quantile(err, 0.99) < 2.5, (kind, entry["name"])


def test_partial_ground_truth_is_exact_on_the_posed_templates(humans_partial):
    """Every split's .vts recomputed from the written files alone: each partial vertex, put back
    in its pose's frame, -> the closest point of the posed template (KD-tree closest points, not
    the generator's remembered faces) -> that body point in the null pose -> the nearest vertex
    of the null shape. It must agree with the .vts on every vertex."""
    from rfmnet.data.humans import partialset as PS
    from rfmnet.data.humans.model import load_body_model
    from rfmnet.geometry.normalize import normalize

    root, cfg = humans_partial
    jobs = PS.posed_jobs(cfg, load_body_model(cfg.topology), root, PS.subject_jobs)
    assert sorted({job.split for job in jobs}) == ["test", "train", "val"]
    checked = 0
    for job in jobs:
        null = f"s{job.subject:02d}_p{job.null_pose:02d}"
        null_verts, _ = PS._full_remesh(job, null)
        for kind in ("cuts", "holes"):
            for pose in job.poses:
                full = f"s{job.subject:02d}_p{pose:02d}"
                _, area, center = normalize(*PS._full_remesh(job, full))
                folder = root / cfg.partial_names()[kind]
                name = PS.partial_name(job.subject, pose, 0)
                pv, _ = read_shape(folder / "off" / f"{name}.off")
                posed_pv = pv * np.sqrt(area) + center  # back in the pose's frame
                face, bary, _ = closest_points(job.posed[full], job.faces, posed_pv)
                body = PT.transfer(face, bary, job.faces, job.posed[null])
                expected = PT.nearest_vertices(body, null_verts)
                gt = np.loadtxt(folder / "corres" / f"{name}.vts", dtype=np.int64) - 1
                np.testing.assert_array_equal(gt, expected, err_msg=f"{kind} {name}")
                checked += 1
    assert checked == 8  # 4 partial shapes per kind: 1 training, 2 test, 1 validation


def test_partial_shapes_are_connected_parts_of_their_full_shapes(humans_partial):
    root, cfg = humans_partial
    edge = np.sqrt(1 / (0.866 * cfg.target_vertices))
    for kind in ("cuts", "holes"):
        folder = root / cfg.partial_names()[kind]
        for entry in _shapes(root, cfg, kind):
            pv, pf = read_shape(folder / "off" / f"{entry['name']}.off")
            assert PT.partial_problems(pv, pf) == []
            fv, ff = read_shape(root / cfg.name / "off" / f"{entry['full_shape']}.off")
            # on the full shape's surface (two remeshings of one posed body) ...
            _, _, dist = closest_points(fv, ff, pv)
            assert np.median(dist) < 0.1 * edge and dist.max() < 1.5 * edge
            # ... covering the fraction of its area that the manifest says
            fraction = mesh_area(pv, pf) / mesh_area(fv, ff)
            assert fraction == pytest.approx(entry["remeshed_area_fraction"], abs=1e-6)
            assert fraction == pytest.approx(entry["area_fraction"], abs=0.03)
            assert fraction < 0.97 and len(pv) < len(fv) + 0.15 * len(fv)
            assert PT.boundary_loops(pf) == entry["boundary_loops"] >= 1
            if kind == "cuts":
                lo, hi = cfg.partial.min_fraction, cfg.partial.max_fraction
                assert lo <= entry["area_fraction"] <= hi
            else:
                assert entry["boundary_loops"] == len(entry["centers"])


def test_reader_pairs_each_partial_shape_with_its_null_shape(humans_partial):
    from rfmnet.data.shapeset import ShapeSet
    from rfmnet.geometry.preprocess import PreprocessConfig

    root, cfg = humans_partial
    names = cfg.partial_names()
    pre = PreprocessConfig(k=20, gradients=False)
    full = ShapeSet(
        root,
        names["null"],
        split="all",
        preprocess=pre,
        cache_dir=None,
        n_workers=1,
        progress=False,
    )
    for kind in ("cuts", "holes"):
        part = ShapeSet(
            root,
            names[kind],
            split="auto",
            which="test",
            preprocess=pre,
            cache_dir=None,
            n_workers=1,
            progress=False,
            partial_of=full,
        )
        assert part.names == ["s01_p03_c0", "s02_p03_c0"]
        for i, name in enumerate(part.names):
            j = part.full_index(i)
            assert full.names[j] == name[:3]
            cx, cy = part.pair_corres(i, full, j)
            assert len(cx) == len(cy) == part[i].n_verts
            assert cx.min() >= 0 and cy.min() >= 0 and cy.max() < full[j].n_verts
            with pytest.raises(ValueError, match="pair it with its full shape"):
                part.pair_corres(i, full, (j + 1) % len(full))


def test_a_partial_model_trains_and_is_selected_on_its_own_splits(humans_partial, tmp_path):
    """The training and validation pairs are the training and validation subjects' partial
    shapes against their own null shapes: no test subject and no test pose in either."""
    from rfmnet.data.datamodule import ShapePairDataModule

    root, cfg = humans_partial
    names = cfg.partial_names()
    dm = ShapePairDataModule(
        root=str(root),
        name=names["cuts"],
        full_name=names["null"],
        pairs="partial",
        train_split="file",
        feature="shot",
        k=20,
        preprocess={"k": 20, "gradients": False},
        cache_dir=str(tmp_path / "cache"),
        n_workers=1,
        progress=False,
    )
    assert dm.split_names() == {
        "train": ["s00_p01_c0"],
        "val": ["s03_p05_c0"],
        "test": ["s01_p03_c0", "s02_p03_c0"],
    }
    dm.setup("fit")
    for shape_set, expected in ((dm.train_set, ["s00"]), (dm.val_set, ["s03"])):
        target, pairs = dm.pairs_of(shape_set, train=True)
        assert [target.names[j] for _, j in pairs] == expected
        assert shape_set[0].features["shot"].shape[1] == 352  # the partial path's input


def test_the_ground_truth_map_scores_zero(humans_partial, tmp_path):
    root, cfg = humans_partial
    for kind in ("cuts", "holes"):
        summary = gt_summary(f"humans_{kind}", root, cfg.name, tmp_path / kind, tmp_path / "cache")
        assert summary["dataset"] == f"{cfg.name}_{kind}" and summary["n_pairs"] == 2
        assert summary["geo_err_mean"] < 1e-9


def test_a_second_run_writes_nothing(humans_partial, monkeypatch):
    import rfmnet.data.humans.generate as gen

    root, cfg = humans_partial
    assert_second_run_writes_nothing(root, cfg, gen.PS, monkeypatch)


def test_a_missing_partial_file_regenerates_the_partial_folders_alone(humans_partial, tmp_path):
    root, cfg = humans_partial
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    cuts = copy / cfg.partial_names()["cuts"]
    (cuts / "corres" / "s01_p03_c0.vts").unlink()
    assert not is_complete(copy / cfg.name, cfg)
    assert is_complete(copy / cfg.name, cfg.without_partial())
    full = {p: p.stat().st_mtime_ns for p in (copy / cfg.name).rglob("*") if p.is_file()}
    generate_humans(copy, cfg, n_workers=0, progress=False)
    assert is_complete(copy / cfg.name, cfg, verify_hashes=True)
    assert full == {p: p.stat().st_mtime_ns for p in (copy / cfg.name).rglob("*") if p.is_file()}
    for name in cfg.partial_names().values():  # the same files again, byte for byte
        for path in (root / name).rglob("*"):
            if path.is_file():
                assert (copy / path.relative_to(root)).read_bytes() == path.read_bytes(), path


def test_a_partial_folder_the_generator_did_not_write_is_refused(humans_partial, tmp_path):
    root, cfg = humans_partial
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    holes = copy / cfg.partial_names()["holes"]
    (holes / "manifest.json").unlink()  # e.g. a user's own folder of that name
    (holes / "notes.txt").write_text("mine\n")
    before = {p: p.read_bytes() for p in copy.rglob("*") if p.is_file()}
    with pytest.raises(ConfigError, match="HUMANS_part_holes exists and was not written"):
        generate_humans(copy, cfg, progress=False)
    assert {p: p.read_bytes() for p in copy.rglob("*") if p.is_file()} == before
    # a half-written partial folder (its placeholder manifest) is not complete
    (holes / "notes.txt").unlink()
    (holes / "manifest.json").write_text('{"generator": "rfmnet.data.humans", "complete": false}')
    assert not is_complete(copy / cfg.name, cfg)


def test_the_partial_data_configs_ask_for_the_documented_folders(tmp_path, ensure_humans_calls):
    """``data=humans_cuts`` / ``humans_holes`` ask the generator for data=humans's dataset plus
    the partial benchmark (what ``python -m rfmnet.data.humans --partial`` writes), and read
    the folders it writes."""
    from hydra import compose, initialize_config_dir

    from rfmnet.cli.builders import build_datamodule
    from rfmnet.data.humans.__main__ import build_parser, config_from_args

    seen = ensure_humans_calls  # the configs the generator is asked for
    conf = Path(__file__).resolve().parents[2] / "conf"
    expected = config_from_args(build_parser().parse_args(["--partial"]))
    assert expected == HumansConfig(partial=PartialConfig())
    for kind in ("cuts", "holes"):
        with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
            cfg = compose("eval", overrides=[f"data=humans_{kind}", f"paths.data_dir={tmp_path}"])
        assert (cfg.data.name, cfg.data.full_name) == (f"HUMANS_{kind}", "HUMANS_null")
        assert cfg.data.pairs == "partial" and cfg.data.feature == "hks"  # the backbone's
        with pytest.raises(RuntimeError, match="stop here"):
            build_datamodule(cfg.data)
        assert seen[-1] == expected
        assert set(expected.partial_names().values()) >= {cfg.data.name, cfg.data.full_name}


def test_the_partial_training_split_has_its_command_line_flag():
    from rfmnet.data.humans.__main__ import build_parser, config_from_args

    def parse(*argv):
        return config_from_args(build_parser().parse_args(list(argv)))

    assert parse("--partial").partial == PartialConfig()
    assert parse("--partial", "--partial-train-copies", "0").partial.train_copies == 0
    assert parse("--partial", "--partial-train-copies", "2").partial == PartialConfig(
        train_copies=2
    )
    with pytest.raises(ConfigError, match="needs --partial"):
        parse("--partial-train-copies", "2")
