"""The scan-like benchmark of the generated humans (``rfmnet.data.humans.scan`` and
``scanset``): point clouds with missing patches and noise, ground truth on the null shapes, and
the clean meshes on the same pairs.

Unit tests run on synthetic ellipsoids. The integration tests generate a tiny dataset with its
scan folders once per session (2 test subjects in 2 test poses of ~1,000 vertices, one scan per
pose: ~30 s on idle cores), then the scan folders alone for other settings (~10 s each); they
need anny's model (see ``tests/data/test_humans.py``).
"""

from __future__ import annotations

import dataclasses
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
    ScanConfig,
    VariantConfig,
    generate_humans,
    is_complete,
    read_manifest,
    small_config,
)
from rfmnet.data.humans import partial as PT
from rfmnet.data.humans import remesh as R
from rfmnet.data.humans import scan as SC
from rfmnet.errors import ConfigError
from rfmnet.geometry.closest import closest_points
from rfmnet.geometry.io import read_shape
from rfmnet.geometry.sampling import sample_surface

# ------------------------------------------------------------------------------------------
# The three steps on a synthetic surface.


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_patches_remove_their_share_of_the_area(seed):
    verts, faces = ellipsoid()
    cfg = ScanConfig()
    rng = np.random.default_rng(seed)
    while (out := SC.draw_patches(verts, faces, rng, cfg)) is None:
        pass
    piece, info = out
    n = len(info["centers"])
    assert cfg.min_holes <= n <= cfg.max_holes
    removed = 1.0 - piece.area / mesh_area(verts, faces)
    assert n * cfg.min_hole_area - 0.005 <= removed <= n * cfg.max_hole_area + 0.005
    assert 0.05 <= removed <= 0.15  # the documented range of the defaults
    assert info["area_fraction"] == pytest.approx(1.0 - removed, abs=1e-6)
    assert PT.boundary_loops(piece.faces) == n


def test_no_patches_keeps_the_whole_surface():
    verts, faces = ellipsoid(2)
    cfg = ScanConfig(min_holes=0, max_holes=0)
    piece, info = SC.draw_patches(verts, faces, np.random.default_rng(0), cfg)
    assert piece.area == pytest.approx(mesh_area(verts, faces), rel=1e-12)
    assert info == {"centers": [], "radii": [], "area_fraction": 1.0}


def test_samples_are_body_points_on_the_piece_not_its_vertices():
    verts, faces = ellipsoid(3)
    piece = PT.largest_piece(PT.cut_by_field(verts, faces, verts[:, 0] + 0.3))
    points, face, bary = SC.sample_scan(piece, verts, faces, 3000, np.random.default_rng(0))
    assert points.shape == (3000, 3) and bary.min() > -1e-9
    # the template face and barycentric coordinates name the point itself ...
    np.testing.assert_allclose(PT.transfer(face, bary, faces, verts), points, atol=1e-12)
    # ... which lies on the kept side, on the surface, and at no vertex
    assert points[:, 0].min() >= -0.3 - 1e-12
    _, _, dist = closest_points(piece.verts, piece.faces, points)
    assert dist.max() < 1e-9
    from scipy.spatial import cKDTree

    assert cKDTree(verts).query(points)[0].min() > 0
    # uniform with respect to area: each half of the piece gets its share of the points
    left = PT.cut_by_field(piece.verts, piece.faces, 0.2 - piece.verts[:, 0], piece.parent)
    share = left.area / piece.area
    assert np.mean(points[:, 0] < 0.2) == pytest.approx(share, abs=0.03)


def test_noise_has_the_requested_standard_deviation_and_none_at_zero():
    points = np.zeros((20000, 3))
    moved = SC.add_noise(points, 0.01, np.random.default_rng(0))
    assert moved.std(axis=0) == pytest.approx([0.01] * 3, rel=0.03)
    assert np.abs(moved.mean(axis=0)).max() < 3e-4
    np.testing.assert_array_equal(SC.add_noise(points + 1.0, 0.0, None), points + 1.0)
    assert SC.bbox_diagonal(np.array([[0.0, 0, 0], [1, 2, 2]])) == pytest.approx(3.0)


def test_point_count_keeps_the_bodys_density():
    assert SC.scan_point_count(ScanConfig(), 5000, 0.9) == 4500
    assert SC.scan_point_count(ScanConfig(points=2000), 5000, 0.9) == 1800


def test_scan_ground_truth_follows_the_body_point_into_another_pose():
    """Poses that are affine images of the template keep barycentric coordinates: the ground
    truth of a sample point is the null vertex nearest to its image under the affine map,
    within one edge length (however much noise the point gets)."""
    template, faces = ellipsoid()
    rot = trimesh.transformations.rotation_matrix(0.7, [1.0, 2.0, 0.5])[:3, :3]
    m_pose, t_pose = np.diag([1.3, 0.8, 1.1]) @ rot, np.array([0.2, -0.1, 0.3])
    m_null, t_null = np.diag([0.9, 1.2, 1.0]), np.array([-0.3, 0.0, -0.1])
    pose = template @ m_pose.T + t_pose
    null = template @ m_null.T + t_null
    null_v, null_f = R.isotropic_remesh(null, faces, 1500, iterations=3)
    cfg = ScanConfig()
    rng = np.random.default_rng(0)
    while (out := SC.draw_patches(pose, faces, rng, cfg)) is None:
        pass
    points, face, bary = SC.sample_scan(out[0], pose, faces, 1500, np.random.default_rng(1))
    gt = SC.scan_ground_truth(face, bary, faces, null, null_v)
    expected = ((points - t_pose) @ np.linalg.inv(m_pose).T) @ m_null.T + t_null  # [P, 3]
    assert np.mean(gt == R.nearest_vertices(expected, null_v)) > 0.99
    edge = np.sqrt(mesh_area(null_v, null_f) / (0.866 * len(null_v)))
    assert np.linalg.norm(null_v[gt] - expected, axis=1).max() < edge


# ------------------------------------------------------------------------------------------
# Config.


def test_scan_config_round_trips_and_keeps_the_other_benchmarks_keys():
    assert "scan" not in HumansConfig().to_dict()  # the folders written before it match
    # val_copies came later: 0 stays out of the key, so the test-only folders still match
    old = HumansConfig(scan=ScanConfig(val_copies=0)).to_dict()
    assert "val_copies" not in old["scan"]
    assert HumansConfig.from_dict(old).scan == ScanConfig(val_copies=0)
    assert HumansConfig(scan=ScanConfig()).to_dict()["scan"]["val_copies"] == 2
    cfg = HumansConfig(partial=PartialConfig(), scan=ScanConfig(noise=0.01))
    again = HumansConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg and again.scan == ScanConfig(noise=0.01)
    assert cfg.without_partial() == HumansConfig()  # the dataset depends on neither
    # the partial folders' manifests do not record the scan settings, and vice versa
    assert cfg.partial_key().to_dict() == HumansConfig(partial=PartialConfig()).to_dict()
    assert cfg.scan_key() == HumansConfig(scan=ScanConfig(noise=0.01))
    assert cfg.scan_names() == {
        "scan": "HUMANS_scan",
        "ref": "HUMANS_scan_ref",
        "null": "HUMANS_scan_null",
    }
    assert HumansConfig().scan_names() == {}


@pytest.mark.parametrize(
    "overrides,match",
    [
        ({"n_test_poses": 1}, "n_test_poses >= 2"),
        ({"scan": ScanConfig(null_pose=-1)}, "null_pose=-1"),
        ({"scan": ScanConfig(copies=0)}, "copies=0"),
        ({"scan": ScanConfig(points=50)}, "points=50 is too low"),
        ({"scan": ScanConfig(noise=-0.001)}, r"noise=-0.001 must be in \[0, 0.05\]"),
        ({"scan": ScanConfig(noise=0.2)}, "noise=0.2"),
        ({"scan": ScanConfig(noise=float("nan"))}, "noise=nan"),
        ({"scan": ScanConfig(min_holes=3, max_holes=2)}, "min_holes <= max_holes"),
        ({"scan": ScanConfig(min_holes=-1)}, "0 <= min_holes"),
        ({"scan": ScanConfig(max_hole_area=0.2)}, "half of the area"),
        ({"scan": ScanConfig(min_hole_area=0.0)}, "0 < min_hole_area"),
        ({"scan": ScanConfig(val_copies=-1)}, "val_copies=-1"),
        ({"n_val_poses": 1}, "none or at least 2 poses in the validation split"),
        ({"variants": (VariantConfig("_scan_ref", "iso"),)}, "scan benchmark's folders"),
    ],
)
def test_scan_config_validation(overrides, match):
    cfg = HumansConfig(**({"scan": ScanConfig()} | overrides))
    with pytest.raises(ConfigError, match=match):
        cfg.validate()


def test_command_line_options():
    from rfmnet.data.humans.__main__ import build_parser, config_from_args

    def parse(*argv):
        return config_from_args(build_parser().parse_args(list(argv)))

    assert parse("--scan") == HumansConfig(scan=ScanConfig())
    got = parse("--scan", "--scan-noise", "0", "--scan-holes", "0", "0", "--scan-points", "3000")
    assert got.scan == ScanConfig(noise=0.0, min_holes=0, max_holes=0, points=3000)
    assert parse("--scan", "--scan-val-copies", "0").scan == ScanConfig(val_copies=0)
    with pytest.raises(ConfigError, match="need --scan"):
        parse("--scan-noise", "0.01")
    with pytest.raises(ConfigError, match="noise=0.5"):
        parse("--scan", "--scan-noise", "0.5").validate()


def test_the_scan_data_configs_ask_for_the_documented_folders(tmp_path, monkeypatch):
    """``data=humans_scan`` / ``humans_scan_ref`` ask the generator for data=humans's dataset
    plus the scan benchmark (what ``python -m rfmnet.data.humans --scan`` writes), and read the
    folders it writes; ``data.humans.scan`` takes the settings too."""
    from hydra import compose, initialize_config_dir

    import rfmnet.data.humans as humans_pkg
    from rfmnet.cli.builders import build_datamodule
    from rfmnet.data.humans.__main__ import build_parser, config_from_args

    seen = []

    def fake_ensure(root, config):
        seen.append(config)
        raise RuntimeError("stop here")

    monkeypatch.setattr(humans_pkg, "ensure_humans", fake_ensure)
    conf = Path(__file__).resolve().parents[2] / "conf"
    expected = config_from_args(build_parser().parse_args(["--scan"]))
    for name, folder in (("humans_scan", "HUMANS_scan"), ("humans_scan_ref", "HUMANS_scan_ref")):
        with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
            cfg = compose("eval", overrides=[f"data={name}", f"paths.data_dir={tmp_path}"])
        assert (cfg.data.name, cfg.data.full_name) == (folder, "HUMANS_scan_null")
        assert cfg.data.pairs == "partial" and cfg.data.train_split == "file"
        with pytest.raises(RuntimeError, match="stop here"):
            build_datamodule(cfg.data)
        assert seen[-1] == expected
        assert set(expected.scan_names().values()) >= {cfg.data.name, cfg.data.full_name}
    overrides = ["data=humans_scan", "data.humans.scan={noise: 0.01, max_holes: 3}"]
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        cfg = compose("eval", overrides=overrides)
    with pytest.raises(RuntimeError, match="stop here"):
        build_datamodule(cfg.data)
    assert seen[-1].scan == ScanConfig(noise=0.01, max_holes=3)
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        cfg = compose("eval", overrides=["data=humans_scan", "data.humans.scan={nois: 0.01}"])
    with pytest.raises(ConfigError, match=r"unknown settings \['nois'\]"):
        build_datamodule(cfg.data)


# ------------------------------------------------------------------------------------------
# Integration: a tiny generated dataset with its scan folders (needs anny).


#: points of the noise-free scans (dense enough to see their missing patches)
CLEAN_POINTS = 20000


def _scan_config(**scan) -> HumansConfig:
    return small_config(
        n_train_subjects=1,
        n_train_poses=1,
        n_test_subjects=2,
        n_test_poses=2,
        n_val_subjects=0,
        n_val_poses=0,
        variants=(),
        name="HUMANS_scn",
        scan=ScanConfig(copies=1, **scan),
    )


@pytest.fixture(scope="session")
def humans_scan(tmp_path_factory):
    """The tiny dataset with the default scans."""
    pytest.importorskip("anny")
    pytest.importorskip("pymeshlab")
    root = tmp_path_factory.mktemp("humans_scan")
    cfg = _scan_config()
    generate_humans(root, cfg, n_workers=2, progress=False)
    return root, cfg


@pytest.fixture(scope="session")
def humans_clean_scan(humans_scan, tmp_path_factory):
    """A copy of it with dense noise-free scans (the scan folders regenerated alone)."""
    root = tmp_path_factory.mktemp("humans_clean_scan")
    shutil.copytree(humans_scan[0], root, dirs_exist_ok=True)
    cfg = _scan_config(noise=0.0, points=CLEAN_POINTS)
    generate_humans(root, cfg, n_workers=2, progress=False)
    return root, cfg


def _entries(root: Path, cfg: HumansConfig, kind: str) -> list[dict]:
    return read_manifest(root / cfg.scan_names()[kind])["shapes"]


def _files(root: Path) -> dict[Path, bytes]:
    return {p.relative_to(root): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_folders_hold_clouds_beside_the_clean_meshes_of_the_same_pairs(humans_scan):
    root, cfg = humans_scan
    names = cfg.scan_names()
    null = sorted(p.stem for p in (root / names["null"] / "off").glob("*.off"))
    assert null == ["s01", "s02"]
    for entry in _entries(root, cfg, "null"):  # the dataset's full shape, byte for byte
        assert entry["same_as_full_shape"] and entry["full_shape"] == f"{entry['name']}_p01"
    for kind in ("scan", "ref"):
        folder = root / names[kind]
        listed = (folder / "test.txt").read_text().split()
        assert listed == ["s01_p02_c0", "s02_p02_c0"]
        assert sorted(p.stem for p in (folder / "corres").glob("*.vts")) == listed
    for entry in _entries(root, cfg, "ref"):
        ref = root / names["ref"] / "off" / f"{entry['name']}.off"
        assert (
            ref.read_bytes()
            == (root / cfg.name / "off" / f"{entry['full_shape']}.off").read_bytes()
        )
        assert entry["same_as_full_shape"]
    for entry in _entries(root, cfg, "scan"):
        pv, pf = read_shape(root / names["scan"] / "off" / f"{entry['name']}.off")
        assert len(pf) == 0 and len(pv) == entry["n_points"]  # a point cloud
    assert is_complete(root / cfg.name, cfg, verify_hashes=True)
    assert is_complete(root / cfg.name, cfg.without_partial(), verify_hashes=True)


def test_scans_keep_the_configured_area_and_miss_it_where_the_manifest_says(
    humans_scan, humans_clean_scan
):
    """The kept fraction is in the configured range and the point count follows it; measured
    independently on the dense noise-free scans, the part of the clean mesh that no scan point
    comes near is the removed fraction (less a band along the patches' borders)."""
    from scipy.spatial import cKDTree

    for root, cfg in (humans_scan, humans_clean_scan):
        s = cfg.scan
        for entry in _entries(root, cfg, "scan"):
            n = len(entry["centers"])
            assert s.min_holes <= n <= s.max_holes
            removed = 1.0 - entry["area_fraction"]
            assert n * s.min_hole_area - 0.005 <= removed <= n * s.max_hole_area + 0.005
            density = s.points or cfg.target_vertices
            assert entry["n_points"] == round(density * entry["area_fraction"])
            if s.noise > 0:
                continue
            pv, _ = read_shape(root / cfg.scan_names()["scan"] / "off" / f"{entry['name']}.off")
            fv, ff = read_shape(root / cfg.name / "off" / f"{entry['full_shape']}.off")
            # uniform points: a spot of the kept surface this far from all of them has
            # probability exp(-pi * 1.5**2) < 1e-3
            far = 1.5 / np.sqrt(density)  # unit area
            probes = sample_surface(fv, ff, 50000, np.random.default_rng(0))[0]  # by area
            missing = np.mean(cKDTree(pv).query(probes)[0] > far)
            assert 0.5 * removed < missing <= removed + 0.005, entry["name"]


def test_noise_free_scans_lie_on_the_clean_mesh_and_noisy_ones_off_it(
    humans_scan, humans_clean_scan
):
    edge = np.sqrt(1 / (0.866 * humans_scan[1].target_vertices))
    spread = {}
    for root, cfg in (humans_scan, humans_clean_scan):
        dists = []
        for entry in _entries(root, cfg, "scan"):
            pv, _ = read_shape(root / cfg.scan_names()["scan"] / "off" / f"{entry['name']}.off")
            fv, ff = read_shape(root / cfg.name / "off" / f"{entry['full_shape']}.off")
            dists.append(closest_points(fv, ff, pv)[2])
        spread[cfg.scan.noise] = np.concatenate(dists)
    clean = spread[0.0]
    assert np.median(clean) < 0.1 * edge and clean.max() < 1.5 * edge  # two discretizations
    assert np.median(spread[0.005]) > 3 * np.median(clean)


def test_ground_truth_agrees_with_the_datasets_template_rows(humans_clean_scan):
    """Independent of the barycentric transfer: a (noise-free) scan point -> the nearest vertex
    of the full shape of its pose (the scan is written in that shape's frame) -> a template row
    of that shape's .vts -> the null pose's vertex in that row. The two agree up to the
    nearest-vertex errors of the rows (the exact transfer is tested on an ellipsoid above)."""
    from scipy.spatial import cKDTree

    root, cfg = humans_clean_scan
    edge = np.sqrt(1 / (0.866 * cfg.target_vertices))  # unit-area edge length
    null_pose = {e["name"]: e["full_shape"] for e in _entries(root, cfg, "null")}
    for kind in ("scan", "ref"):
        folder = root / cfg.scan_names()[kind]
        for entry in _entries(root, cfg, kind):
            pv, _ = read_shape(folder / "off" / f"{entry['name']}.off")
            gt = np.loadtxt(folder / "corres" / f"{entry['name']}.vts", dtype=np.int64) - 1
            nv, _ = read_shape(
                root / cfg.scan_names()["null"] / "off" / f"{entry['null_shape']}.off"
            )
            assert len(gt) == len(pv) and gt.min() >= 0 and gt.max() < len(nv)
            fv, _ = read_shape(root / cfg.name / "off" / f"{entry['full_shape']}.off")
            rows_pose = vts_rows(root / cfg.name, entry["full_shape"])
            rows_null = vts_rows(root / cfg.name, null_pose[entry["null_shape"]])
            hit = np.unique(rows_pose)  # full-shape vertices some template row lands on
            row_of = np.full(len(fv), -1)
            row_of[rows_pose[::-1]] = np.arange(len(rows_pose))[::-1]  # first row of each
            nearest = hit[cKDTree(fv[hit]).query(pv)[1]]
            err = np.linalg.norm(nv[gt] - nv[rows_null[row_of[nearest]]], axis=1) / edge
            # a scan point lies inside a face: the rows' route rounds it to a pose vertex first
            assert np.median(err) < 0.8 and np.quantile(err, 0.99) < 2.5, (kind, entry["name"])
            assert np.mean(err < 1.5) > 0.9, (kind, entry["name"])


def test_noise_moves_the_points_not_their_ground_truth(humans_clean_scan, tmp_path):
    """Each factor has its own seed stream: adding noise to the noise-free scans keeps their
    patches, their points' ground truth, and moves each point by the configured Gaussian."""
    root, clean = humans_clean_scan
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    noisy = _scan_config(noise=0.01, points=CLEAN_POINTS)
    generate_humans(copy, noisy, n_workers=0, progress=False)
    folder, name = clean.scan_names()["scan"], "s01_p02_c0"
    a, _ = read_shape(root / folder / "off" / f"{name}.off")
    b, _ = read_shape(copy / folder / "off" / f"{name}.off")
    for sub, same in (("corres", True), ("off", False)):
        for path in (root / folder / sub).iterdir():
            assert ((copy / folder / sub / path.name).read_bytes() == path.read_bytes()) == same
    fv, _ = read_shape(root / clean.name / "off" / "s01_p02.off")
    diagonal = SC.bbox_diagonal(fv)  # the written frame's (the body's, normalized)
    assert (b - a).std() == pytest.approx(0.01 * diagonal, rel=0.1)


def test_the_ground_truth_map_scores_zero(humans_scan, tmp_path):
    root, cfg = humans_scan
    for data in ("humans_scan", "humans_scan_ref"):
        summary = gt_summary(data, root, cfg.name, tmp_path / data, tmp_path / "cache")
        kind = "scan" if data == "humans_scan" else "ref"
        assert summary["dataset"] == cfg.scan_names()[kind] and summary["n_pairs"] == 2
        assert summary["geo_err_mean"] < 1e-9


def test_a_second_run_writes_nothing(humans_scan, monkeypatch):
    import rfmnet.data.humans.generate as gen

    root, cfg = humans_scan
    assert_second_run_writes_nothing(root, cfg, gen.SS, monkeypatch)


def test_regenerating_gives_the_same_bytes_without_touching_the_dataset(humans_scan, tmp_path):
    """Seeded: a scan folder with a file missing is written again alone, byte for byte (in
    this process, where the fixture used two workers)."""
    root, cfg = humans_scan
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    (copy / cfg.scan_names()["scan"] / "off" / "s02_p02_c0.off").unlink()
    assert not is_complete(copy / cfg.name, cfg)
    assert is_complete(copy / cfg.name, cfg.without_partial())
    full = {p: p.stat().st_mtime_ns for p in (copy / cfg.name).rglob("*") if p.is_file()}
    generate_humans(copy, cfg, n_workers=0, progress=False)
    assert is_complete(copy / cfg.name, cfg, verify_hashes=True)
    assert full == {p: p.stat().st_mtime_ns for p in (copy / cfg.name).rglob("*") if p.is_file()}
    assert _files(copy) == _files(root)


def test_a_folder_the_generator_did_not_write_is_refused(humans_scan, tmp_path):
    root, cfg = humans_scan
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    ref = copy / cfg.scan_names()["ref"]
    (ref / "manifest.json").unlink()  # e.g. a user's own folder of that name
    (ref / "notes.txt").write_text("mine\n")
    before = _files(copy)
    with pytest.raises(ConfigError, match="HUMANS_scn_scan_ref exists and was not written"):
        generate_humans(copy, cfg, progress=False)
    assert _files(copy) == before
    # a manifest that another program wrote does not make the folder the generator's
    manifest = json.loads((root / cfg.scan_names()["ref"] / "manifest.json").read_text())
    (ref / "manifest.json").write_text(json.dumps(manifest | {"generator": "someone else"}))
    before = _files(copy)
    with pytest.raises(ConfigError, match="exists and was not written"):
        generate_humans(copy, cfg, progress=False)
    assert _files(copy) == before


def test_a_tampered_file_is_caught_by_the_hashes(humans_scan, tmp_path):
    root, cfg = humans_scan
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    vts = copy / cfg.scan_names()["scan"] / "corres" / "s01_p02_c0.vts"
    rows = vts.read_text().split()
    vts.write_text("\n".join([rows[1], rows[0], *rows[2:]]) + "\n")
    assert is_complete(copy / cfg.name, cfg)  # the files exist ...
    assert not is_complete(copy / cfg.name, cfg, verify_hashes=True)  # ... one is not ours
    # another scan setting: the owned folders are written again, the dataset is left alone
    other = dataclasses.replace(cfg, scan=dataclasses.replace(cfg.scan, noise=0.002))
    full = _files(copy / cfg.name)
    generate_humans(copy, other, n_workers=0, progress=False)
    assert is_complete(copy / cfg.name, other, verify_hashes=True)
    assert _files(copy / cfg.name) == full
    assert vts.read_text() == (root / vts.relative_to(copy)).read_text()


@pytest.fixture(scope="session")
def humans_scan_val(tmp_path_factory):
    """The tiny dataset with a validation subject in 2 poses, and one validation scan."""
    pytest.importorskip("anny")
    pytest.importorskip("pymeshlab")
    root = tmp_path_factory.mktemp("humans_scan_val")
    cfg = dataclasses.replace(
        _scan_config(), n_val_subjects=1, n_val_poses=2, scan=ScanConfig(copies=1, val_copies=1)
    )
    generate_humans(root, cfg, n_workers=2, progress=False)
    return root, cfg


def test_validation_scans_are_the_validation_subjects_and_leave_the_test_split_as_it_was(
    humans_scan, humans_scan_val, tmp_path
):
    root, cfg = humans_scan_val
    names = cfg.scan_names()
    lists = {
        kind: {s: (root / names[kind] / f"{s}.txt").read_text().split() for s in ("test", "val")}
        for kind in names
    }
    assert lists["null"] == {"test": ["s01", "s02"], "val": ["s03"]}
    for kind in ("scan", "ref"):  # the validation subject in its other validation pose
        assert lists[kind] == {"test": ["s01_p02_c0", "s02_p02_c0"], "val": ["s03_p04_c0"]}
    null = {e["name"]: e for e in _entries(root, cfg, "null")}
    assert null["s03"]["full_shape"] == "s03_p03" and null["s03"]["split"] == "val"
    assert null["s03"]["same_as_full_shape"]
    dataset_val = (root / cfg.name / "val.txt").read_text().split()
    assert {"s03_p03", "s03_p04"} == set(dataset_val)
    # the test split's scans, references and null shapes: the same bytes as without validation
    old_root, old_cfg = humans_scan
    for kind, folder in names.items():
        for name in lists[kind]["test"]:
            for sub, ext in (("off", "off"), ("corres", "vts"))[: 1 if kind == "null" else 2]:
                path = Path(folder) / sub / f"{name}.{ext}"
                assert (root / path).read_bytes() == (old_root / path).read_bytes(), path
        assert (root / folder / "test.txt").read_bytes() == (
            old_root / old_cfg.scan_names()[kind] / "test.txt"
        ).read_bytes()
    assert is_complete(root / cfg.name, cfg, verify_hashes=True)
    # the validation pairs score zero with their ground truth, and a data module finds them
    summary = gt_summary(
        "humans_scan", root, cfg.name, tmp_path / "val", tmp_path / "cache",
        "data.test_split=[s03_p04_c0]",
    )  # fmt: skip
    assert summary["n_pairs"] == 1 and summary["geo_err_mean"] < 1e-9
    without = dataclasses.replace(cfg, scan=ScanConfig(copies=1, val_copies=0))
    assert not is_complete(root / cfg.name, without)  # another key: written again on request


def test_reader_loads_the_scans_as_clouds_paired_with_their_null_shapes(humans_scan):
    from rfmnet.data.shapeset import ShapeSet
    from rfmnet.geometry.preprocess import PreprocessConfig

    root, cfg = humans_scan
    names = cfg.scan_names()
    pre = PreprocessConfig(k=20, gradients=False)
    common = dict(preprocess=pre, cache_dir=None, n_workers=1, progress=False)
    full = ShapeSet(root, names["null"], split="all", **common)
    for kind in ("scan", "ref"):
        part = ShapeSet(root, names[kind], split="auto", which="test", partial_of=full, **common)
        assert part.names == ["s01_p02_c0", "s02_p02_c0"]
        for i, name in enumerate(part.names):
            assert part[i].is_cloud == (kind == "scan")
            j = part.full_index(i)
            assert full.names[j] == name[:3]
            cx, cy = part.pair_corres(i, full, j)
            assert len(cx) == len(cy) == part[i].n_verts
            assert cx.min() >= 0 and cy.min() >= 0 and cy.max() < full[j].n_verts
