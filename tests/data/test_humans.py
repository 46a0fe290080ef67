"""The generated human dataset (``rfmnet.data.humans``).

Unit tests (pose maths, remeshing, config) run on synthetic skeletons and icospheres. The
integration tests generate a tiny dataset (``small_config``: 5 shapes of ~1,000 vertices and
three variants) once per session, with 2 worker processes, and again serially for the
determinism check (10-20 s each on idle cores). They need anny's model: it is built on the
first run ever (~3 min, ~1.8 GB RAM) into ``$ANNY_CACHE_DIR`` (default ``~/.cache/rfmnet/anny``)
and loaded in seconds afterwards; the cache is deliberately shared with normal use and kept
between test runs.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh

from rfmnet.data.humans import (
    HumansConfig,
    VariantConfig,
    ensure_humans,
    generate_humans,
    is_complete,
    read_manifest,
    small_config,
    split_names,
    val_names,
)
from rfmnet.data.humans import poses as P
from rfmnet.data.humans import remesh as R
from rfmnet.errors import ConfigError, ShapeError
from rfmnet.geometry.io import read_shape

# ------------------------------------------------------------------------------------------
# Pose maths on a synthetic skeleton (anny's frame: +x left, -y front, +z up).


def _skeleton() -> dict[str, np.ndarray]:
    """An A-posed skeleton: arms 45 degrees down, elbows bent forward, legs in sagittal planes."""
    left = {
        "clavicle": [0.02, 0.0, 0.50],
        "upperarm01": [0.16, 0.0, 0.47],
        "lowerarm01": [0.16 + 0.2, 0.0, 0.47 - 0.2],
        "wrist": [0.36 + 0.12, -0.15, 0.27 - 0.10],
        "upperleg01": [0.10, 0.0, 0.04],
        "lowerleg01": [0.10, -0.03, -0.35],
        "foot": [0.10, 0.0, -0.75],
    }
    heads = {}
    for bone, p in left.items():
        heads[f"{bone}.L"] = np.array(p)
        heads[f"{bone}.R"] = np.array(p) * [-1, 1, 1]
    return heads


def _angle(u: np.ndarray, w: np.ndarray) -> float:
    cos = u @ w / np.linalg.norm(u) / np.linalg.norm(w)
    return float(np.degrees(np.arccos(np.clip(cos, -1, 1))))


@pytest.mark.parametrize("family", P.ALL_FAMILIES)
def test_bone_rotations_are_rotations(family):
    pose = P.sample_pose(family, np.random.default_rng(3))
    for label, rot in P.bone_rotations(pose.angles, _skeleton()).items():
        np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-12, err_msg=label)
        assert np.linalg.det(rot) == pytest.approx(1.0, abs=1e-12), label


@pytest.mark.parametrize("elev,azim", [(90, 0), (170, 10), (80, 85), (20, -30), (0, 0)])
def test_arm_reaches_its_target_direction_and_elbow_angle(elev, azim):
    heads = _skeleton()
    angles = dict(P.NEUTRAL)
    for s in P.SIDES:
        angles.update({f"arm_elev_{s}": elev, f"arm_azim_{s}": azim, f"elbow_{s}": 70.0})
    rots = P.bone_rotations(angles, heads)
    e, a = np.radians(elev), np.radians(azim)
    for label, sign in (("L", 1.0), ("R", -1.0)):
        upper = heads[f"lowerarm01.{label}"] - heads[f"upperarm01.{label}"]
        fore = heads[f"wrist.{label}"] - heads[f"lowerarm01.{label}"]
        chain = rots[f"clavicle.{label}"] @ rots[f"upperarm01.{label}"]  # rest-frame chain
        world_upper = chain @ upper
        world_fore = chain @ rots[f"lowerarm01.{label}"] @ fore
        target = np.array([sign * np.sin(e) * np.cos(a), -np.sin(e) * np.sin(a), -np.cos(e)])
        np.testing.assert_allclose(world_upper / np.linalg.norm(world_upper), target, atol=1e-9)
        assert _angle(world_upper, world_fore) == pytest.approx(70.0, abs=1e-6)


def test_knee_and_hip_angles():
    heads = _skeleton()
    angles = dict(P.NEUTRAL, hip_flex_l=90.0, knee_l=90.0, hip_abd_l=0.0, hip_twist_l=0.0)
    rots = P.bone_rotations(angles, heads)
    thigh = heads["lowerleg01.L"] - heads["upperleg01.L"]
    shin = heads["foot.L"] - heads["lowerleg01.L"]
    world_thigh = rots["upperleg01.L"] @ thigh
    world_shin = rots["upperleg01.L"] @ rots["lowerleg01.L"] @ shin
    # hip flexion 90: the thigh points forward (-y); knee 90: the shin is at right angles, down
    assert world_thigh[1] < -0.99 * np.linalg.norm(world_thigh)
    assert _angle(world_thigh, world_shin) == pytest.approx(90.0, abs=1e-6)
    assert world_shin[2] < -0.99 * np.linalg.norm(world_shin)


def test_symmetric_pose_gives_mirrored_rotations():
    heads = _skeleton()
    pose = P.sample_pose("tpose", np.random.default_rng(0))
    angles = {k: v for k, v in pose.angles.items()}
    for key in list(angles):  # make it exactly symmetric
        if key.endswith("_r"):
            angles[key] = angles[key[:-2] + "_l"]
        elif key in ("root_roll", "root_yaw", "spine_side", "spine_twist", "neck_side"):
            angles[key] = 0.0
    angles["neck_twist"] = 0.0
    rots = P.bone_rotations(angles, heads)
    m = np.diag([-1.0, 1.0, 1.0])
    for bone in P.SIDE_BONES:
        np.testing.assert_allclose(rots[f"{bone}.R"], m @ rots[f"{bone}.L"] @ m, atol=1e-12)


def test_sample_pose_is_seeded_limited_and_relaxes():
    a = P.sample_pose("squat", np.random.default_rng(7))
    b = P.sample_pose("squat", np.random.default_rng(7))
    c = P.sample_pose("squat", np.random.default_rng(8))
    assert a.as_dict() == b.as_dict() and a.as_dict() != c.as_dict()
    for key, value in a.angles.items():
        lo, hi = P.LIMITS[key[:-2] if key[-2:] in ("_l", "_r") else key]
        assert lo <= value <= hi
    soft = P.sample_pose("squat", np.random.default_rng(7), relax=0.5)
    for key in ("knee_l", "hip_flex_r", "root_pitch"):
        assert abs(soft.angles[key] - P.NEUTRAL[key]) < abs(a.angles[key] - P.NEUTRAL[key])
    spread = P.sample_pose("apose", np.random.default_rng(1), spread=10.0)
    base = P.sample_pose("apose", np.random.default_rng(1))
    assert spread.angles["arm_elev_l"] == pytest.approx(base.angles["arm_elev_l"] + 10.0)
    with pytest.raises(KeyError, match="unknown pose family"):
        P.sample_pose("moonwalk", np.random.default_rng(0))


def test_mirror_is_an_involution():
    pose = P.sample_pose("kick", np.random.default_rng(2)).angles
    mirrored = P.mirror_angles(pose)
    assert mirrored["hip_flex_l"] == pose["hip_flex_r"]
    assert mirrored["spine_twist"] == -pose["spine_twist"]
    assert P.mirror_angles(mirrored) == dict(pose)


def test_the_scanned_pose_set_adds_families_and_leaves_the_standard_draws_alone():
    """``poses=scanned`` draws from 22 families (the 15 standard ones first); the standard set
    is the 15 of every earlier dataset, its draws unchanged, and the config key is left out of
    the manifest at ``standard`` so that the folders written before it stay complete."""
    from rfmnet.data.humans import poser as gen

    assert P.POSE_SETS["standard"] == P.FAMILY_NAMES and len(P.FAMILY_NAMES) == 15
    scanned = P.POSE_SETS["scanned"]
    assert scanned[:15] == P.FAMILY_NAMES and len(set(scanned)) == 22
    assert "poses" not in HumansConfig().to_dict()
    assert HumansConfig(poses="scanned").to_dict()["poses"] == "scanned"
    with pytest.raises(ConfigError, match="poses='wide': use one of standard, scanned"):
        HumansConfig(poses="wide").validate()

    class Model:  # the subjects are not needed to draw the poses
        def sample_subject(self, index, seed, min_age, max_age):
            return None

    cfg = dict(n_train_poses=22, n_test_poses=5, n_val_poses=3)
    standard = gen.Poser(HumansConfig(**cfg), Model()).poses
    wide = gen.Poser(HumansConfig(poses="scanned", **cfg), Model()).poses
    assert {p.family for p in standard} <= set(P.FAMILY_NAMES)
    assert {p.family for p in wide[:22]} == set(scanned)  # every family in training
    # a family drawn with the same seed stream gives the same angles in either set
    same = [j for j, (a, b) in enumerate(zip(standard, wide, strict=True)) if a.family == b.family]
    assert same and all(standard[j].as_dict() == wide[j].as_dict() for j in same)
    # the default dataset's 18 poses are those of the code before the scanned set: families and
    # angles (the hash was taken from that code)
    default = gen.Poser(HumansConfig(), Model()).poses
    assert [p.family for p in default][:4] == ["tpose", "star", "arms_up", "apose"]
    angles = json.dumps([p.as_dict() for p in default], sort_keys=True).encode()
    digest = "143a8bbe4d2dfb77fa2b4b49ddfb689a005c7c717759088825f31955633754b3"
    assert hashlib.sha256(angles).hexdigest() == digest


@pytest.mark.parametrize("family", list(P.SCANNED_FAMILIES))
def test_scanned_families_stay_within_the_joint_limits(family):
    pose = P.sample_pose(family, np.random.default_rng(11))
    for key, value in pose.angles.items():
        lo, hi = P.LIMITS[key[:-2] if key[-2:] in ("_l", "_r") else key]
        assert lo <= value <= hi, key


@pytest.mark.parametrize(
    "family,side",  # the sign that tells the pose from its mirror image
    [
        ("knee_up", lambda a: a["hip_flex_l"] - a["hip_flex_r"]),
        ("twist_hands_in", lambda a: a["spine_twist"]),
    ],
)
def test_asymmetric_scanned_families_come_in_both_mirror_images(family, side):
    assert family in P.ASYMMETRIC
    signs = {side(P.sample_pose(family, np.random.default_rng(s)).angles) > 0 for s in range(12)}
    assert signs == {True, False}


def test_test_poses_use_unseen_families_first():
    fams = P.pose_families(10, 5, np.random.default_rng(0))
    assert len(fams) == 15 and not set(fams[10:]) & set(fams[:10])
    fams = P.pose_families(15, 3, np.random.default_rng(0))  # all seen: reuse training kinds
    assert set(fams[15:]) <= set(fams[:15])


# ------------------------------------------------------------------------------------------
# Remeshing and checks on synthetic meshes.


def _ellipsoid(subdivisions: int = 4) -> tuple[np.ndarray, np.ndarray]:
    m = trimesh.creation.icosphere(subdivisions)
    return np.asarray(m.vertices) * [1.0, 0.6, 0.4], np.asarray(m.faces, dtype=np.int64)


def _n_components(verts, faces) -> int:
    mesh = trimesh.Trimesh(verts, faces, process=False)
    return len(trimesh.graph.connected_components(mesh.face_adjacency, nodes=np.arange(len(faces))))


def test_isotropic_remesh_hits_target_and_leaks_no_vertex():
    v, f = _ellipsoid()
    rv, rf = R.isotropic_remesh(v, f, 800, iterations=5)
    assert 0.85 * 800 < len(rv) < 1.15 * 800
    mesh = trimesh.Trimesh(rv, rf, process=False)
    assert mesh.is_watertight and _n_components(rv, rf) == 1
    # featuredeg=180: (almost) no input vertex survives in place
    d = np.min(np.linalg.norm(rv[:, None] - v[None], axis=2), axis=1)
    assert np.mean(d < 1e-9) < 0.01
    # and the surface is still the ellipsoid (points close to it)
    q = rv / [1.0, 0.6, 0.4]
    assert np.abs(np.linalg.norm(q, axis=1) - 1).max() < 0.05


def test_variant_discretizations_stay_watertight():
    v, f = _ellipsoid()
    base = R.isotropic_remesh(v, f, 600, iterations=3)
    dense = R.refine_regions(*base, np.random.default_rng(0), n_regions=2, levels=2)
    assert len(dense[0]) > len(base[0]) + 50
    assert R.mesh_problems(*dense) == []
    qes = R.quadric_simplify(v, f, 500)
    assert abs(len(qes[0]) - 500) < 30 and R.mesh_problems(*qes) == []
    mc = R.marching_cubes(v, f, 1500)
    assert 0.7 * 1500 < len(mc[0]) < 1.3 * 1500 and R.mesh_problems(*mc) == []


def test_cloud_is_area_uniform():
    v, f = _ellipsoid(5)
    pts = R.sample_cloud(v, f, 20000, np.random.default_rng(0))
    assert pts.shape == (20000, 3)
    # the x > 0.5 cap holds a known fraction of the area (measured on the fine mesh)
    centers = v[f].mean(axis=1)
    areas = trimesh.Trimesh(v, f, process=False).area_faces
    expected = areas[centers[:, 0] > 0.5].sum() / areas.sum()
    assert np.mean(pts[:, 0] > 0.5) == pytest.approx(expected, abs=0.01)
    again = R.sample_cloud(v, f, 20000, np.random.default_rng(0))
    np.testing.assert_array_equal(pts, again)


def test_mesh_problems_catches_holes_and_components():
    v, f = _ellipsoid(2)
    assert R.mesh_problems(v, f) == []
    assert "not watertight" in R.mesh_problems(v, f[1:])
    two = np.concatenate([v, v + 5.0]), np.concatenate([f, f + len(v)])
    assert "2 connected components" in R.mesh_problems(*two)
    extra_v = np.concatenate([v, v[:3] + 9.0])  # plus a lone triangle far away
    extra_f = np.concatenate([f, [[len(v), len(v) + 1, len(v) + 2]]])
    lv, lf = R.largest_component(extra_v, extra_f)
    np.testing.assert_array_equal(lv, v)
    np.testing.assert_array_equal(lf, f)
    with pytest.raises(ShapeError, match="demo: not watertight"):
        R.check_mesh(v, f[1:], "demo")


def test_nearest_vertices_is_exact_on_a_permutation():
    v, _ = _ellipsoid(2)
    perm = np.random.default_rng(0).permutation(len(v))
    np.testing.assert_array_equal(R.nearest_vertices(v, v[perm]), np.argsort(perm))


# ------------------------------------------------------------------------------------------
# Config.


def test_config_round_trips_through_json():
    cfg = small_config(seed=5)
    again = HumansConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg and again.to_dict() == cfg.to_dict()
    assert cfg.variant_name(cfg.variants[0]) == "HUMANS_small_iso2k"


@pytest.mark.parametrize(
    "overrides,match",
    [
        ({"n_test_poses": 0}, "n_test_poses"),
        ({"target_vertices": 50}, "target_vertices"),
        ({"topology": "legacy_default"}, "legacy_default fails"),
        ({"variants": (VariantConfig("_x", "voxel"),)}, "unknown kind"),
        ({"variants": (VariantConfig("_x", "iso"), VariantConfig("_x", "mc"))}, "unique"),
        ({"min_age": 50, "max_age": 20}, "ages"),
        ({"children": 5}, "children=5"),
        ({"children": 1, "child_min_age": 12, "child_max_age": 8}, "child ages"),
    ],
)
def test_config_validation(overrides, match):
    with pytest.raises(ConfigError, match=match):
        HumansConfig(**overrides).validate()
    with pytest.raises(ConfigError):
        generate_humans(Path("/nonexistent-never-written"), HumansConfig(**overrides))


def test_children_are_the_last_test_and_validation_subjects_and_old_folders_stay_valid():
    from rfmnet.data.humans import poser as gen

    cfg = HumansConfig(children=2)  # 8 train, 4 test (8-11), 3 validation subjects (12-14)
    assert [i for i in range(cfg.n_subjects) if cfg.is_child(i)] == [10, 11, 13, 14]
    assert cfg.age_range(10) == (4.0, 11.0) and cfg.age_range(9) == (18.0, 70.0)
    assert "children" not in HumansConfig().to_dict()  # the manifests written before it match
    assert HumansConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg

    class Recorder:  # records the age range every subject is drawn from
        def __init__(self):
            self.calls = []

        def sample_subject(self, index, seed, min_age, max_age):
            self.calls.append((index, min_age, max_age))

    model = Recorder()
    gen.Poser(cfg, model)
    ranges = {i: (lo, hi) for i, lo, hi in model.calls}
    assert {i for i, r in ranges.items() if r == (4.0, 11.0)} == {10, 11, 13, 14}
    assert all(ranges[i] == (18.0, 70.0) for i in range(10))


def _documented_config(data: str, app: str, tmp_path: Path) -> HumansConfig:
    """Build ``data=DATA``'s data module (the generator stand-in stops it at the generator)
    and return the ``HumansConfig`` of the command in the config file's comment."""
    from hydra import compose, initialize_config_dir

    from rfmnet.cli.builders import build_datamodule
    from rfmnet.data.humans.__main__ import build_parser, config_from_args

    conf = Path(__file__).resolve().parents[2] / "conf"
    with initialize_config_dir(config_dir=str(conf), version_base="1.3"):
        cfg = compose(app, overrides=[f"data={data}", f"paths.data_dir={tmp_path}"])
    with pytest.raises(RuntimeError, match="stop here"):
        build_datamodule(cfg.data)
    text = (conf / "data" / f"{data}.yaml").read_text()
    command = text.split("`python -m rfmnet.data.humans", 1)[1].split("`", 1)[0]
    return config_from_args(build_parser().parse_args(command.replace("#", " ").split()))


def test_the_kids_data_config_is_the_documented_command(tmp_path, ensure_humans_calls):
    """``data=humans_kids`` asks the generator for the folder that its comment's
    ``python -m rfmnet.data.humans ...`` command writes (so either makes it complete)."""
    documented = _documented_config("humans_kids", "eval", tmp_path)
    seen = ensure_humans_calls  # the configs the generator was asked for
    assert seen == [documented]
    assert seen[0].children == 2 and seen[0].is_child(seen[0].n_subjects - 1)
    # bodies and poses are drawn per (seed, index): with data=humans' seed the test adults would
    # be HUMANS training shapes, byte for byte (it was so before this check)
    assert seen[0].seed != HumansConfig().seed


def test_the_people_data_config_is_the_documented_command(tmp_path, ensure_humans_calls):
    """``data=humans_people`` asks for the folder its comment's command writes: children in
    training too (the last 4 of 16 training subjects, one test and one validation child), the
    scanned pose set, adults up to 80."""
    documented = _documented_config("humans_people", "train", tmp_path)
    seen = ensure_humans_calls
    assert seen == [documented]
    people = seen[0]
    assert people.poses == "scanned" and people.max_age == 80
    children = [i for i in range(people.n_subjects) if people.is_child(i)]
    assert children == [12, 13, 14, 15, 19, 22]  # 4 training, the last test and val subject
    assert people.age_range(12) == (4.0, 11.0) and people.age_range(0) == (18.0, 80.0)
    assert people.seed not in (HumansConfig().seed, 1)  # data=humans, data=humans_kids
    with pytest.raises(ConfigError, match="train_children=16"):
        HumansConfig(n_train_subjects=16, train_children=16).validate()
    assert "train_children" not in HumansConfig().to_dict()  # old manifests still match


def test_splits_are_disjoint_by_construction():
    train, test = split_names(HumansConfig())
    val = val_names(HumansConfig())
    assert len(train) == 80 and len(test) == 20 and len(val) == 9
    subjects = lambda names: {n[:3] for n in names}  # noqa: E731
    poses = lambda names: {n[4:] for n in names}  # noqa: E731
    for a, b in ((train, test), (train, val), (test, val)):
        assert not subjects(a) & subjects(b) and not poses(a) & poses(b)
    assert val_names(HumansConfig(n_val_subjects=0, n_val_poses=0)) == []
    with pytest.raises(ConfigError, match="both"):
        HumansConfig(n_val_subjects=2, n_val_poses=0).validate()


def test_a_users_folder_is_never_written_into(tmp_path):
    """data=humans with the name of a user's own dataset: an error naming data=generic, before
    any file changes (the generator deleted the user's split files before)."""
    cfg = small_config(name="MINE")
    user = tmp_path / "MINE"
    (user / "off").mkdir(parents=True)
    (user / "off" / "a.off").write_text("OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n")
    (user / "train.txt").write_text("a\n")
    (user / "test.txt").write_text("a\n")
    before = {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    for call in (generate_humans, ensure_humans):
        with pytest.raises(ConfigError, match="data=generic"):
            call(tmp_path, cfg, progress=False)
    assert {p: p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()} == before
    # a variant folder of the user's is protected the same way
    (user.parent / "MINE").rename(tmp_path / "MINE_cloud")
    with pytest.raises(ConfigError, match="MINE_cloud exists"):
        generate_humans(tmp_path, cfg, progress=False)
    assert not (tmp_path / "MINE").exists()


def test_is_complete_is_false_without_a_matching_manifest(tmp_path):
    cfg = small_config()
    folder = tmp_path / cfg.name
    assert not is_complete(folder, cfg)
    folder.mkdir()
    (folder / "manifest.json").write_text("{not json")
    assert not is_complete(folder, cfg)


# ------------------------------------------------------------------------------------------
# Integration: a tiny generated dataset (needs anny; see the module docstring).


@pytest.fixture(scope="session")
def humans_small(tmp_path_factory):
    pytest.importorskip("anny")
    pytest.importorskip("pymeshlab")
    root = tmp_path_factory.mktemp("humans")
    cfg = small_config()
    folder = generate_humans(root, cfg, n_workers=2, progress=False)
    return root, cfg, folder


def _datasets(cfg):
    return [cfg.name] + [cfg.variant_name(v) for v in cfg.variants]


def test_generated_shapes_are_watertight_single_components(humans_small):
    root, cfg, _ = humans_small
    n_files = 0
    for name in _datasets(cfg):
        for path in sorted((root / name / "off").glob("*.off")):
            verts, faces = read_shape(path)
            n_files += 1
            if name.endswith("_cloud"):
                assert len(faces) == 0 and len(verts) == cfg.target_vertices
                continue
            mesh = trimesh.Trimesh(verts, faces, process=False)
            assert mesh.is_watertight, path
            assert _n_components(verts, faces) == 1, path
            # normalized: unit area, area-weighted centroid at the origin
            assert mesh.area == pytest.approx(1.0, rel=1e-6)
            centroid = (mesh.area_faces[:, None] * mesh.triangles_center).sum(0)
            np.testing.assert_allclose(centroid, 0.0, atol=1e-6)
    train, test = split_names(cfg)
    val = val_names(cfg)
    assert val and n_files == len(train) + (len(test) + len(val)) * (1 + len(cfg.variants))


def test_vts_rows_are_consistent(humans_small):
    from rfmnet.data.humans.model import load_body_model

    root, cfg, folder = humans_small
    template = load_body_model(cfg.topology)
    edges = np.unique(np.sort(template.faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), 1), axis=0)
    base_edge = np.sqrt(1 / (0.866 * cfg.target_vertices))  # unit-area edge length
    for path in sorted((folder / "off").glob("*.off")):
        verts, faces = read_shape(path)
        rows = np.loadtxt(folder / "corres" / f"{path.stem}.vts", dtype=np.int64)
        assert rows.shape == (template.n_vertices,)
        assert rows.min() >= 1 and rows.max() <= len(verts)
        assert len(np.unique(rows)) > 0.9 * len(verts)  # nearly every vertex is hit
        # neighbouring template vertices land on nearby shape vertices
        gaps = np.linalg.norm(verts[rows[edges[:, 0]] - 1] - verts[rows[edges[:, 1]] - 1], axis=1)
        assert np.quantile(gaps, 0.999) < 2.5 * base_edge, path
    # the same template row is the same body point in the base shape and its re-meshing
    _, test = split_names(cfg)
    for variant in cfg.variants:
        vfolder = root / cfg.variant_name(variant)
        for name in test:
            a, _ = read_shape(folder / "off" / f"{name}.off")
            b, _ = read_shape(vfolder / "off" / f"{name}.off")
            ra = np.loadtxt(folder / "corres" / f"{name}.vts", dtype=np.int64) - 1
            rb = np.loadtxt(vfolder / "corres" / f"{name}.vts", dtype=np.int64) - 1
            d = np.linalg.norm(a[ra] - b[rb], axis=1) / base_edge
            # meshes: two nearest-vertex errors of ~L/3; clouds of 1,000 points are sparser
            median, q99 = (1.2, 2.5) if variant.kind == "cloud" else (0.5, 1.5)
            assert np.median(d) < median and np.quantile(d, 0.99) < q99, vfolder.name


def test_train_test_and_val_subjects_and_poses_are_disjoint(humans_small):
    root, cfg, folder = humans_small
    train = (folder / "train.txt").read_text().split()
    test = (folder / "test.txt").read_text().split()
    val = (folder / "val.txt").read_text().split()
    assert (train, test) == split_names(cfg) and val == val_names(cfg)
    for a, b in ((train, test), (train, val), (test, val)):
        assert not {n[:3] for n in a} & {n[:3] for n in b}
        assert not {n[4:] for n in a} & {n[4:] for n in b}
    manifest = read_manifest(folder)
    splits = {p["id"]: p for p in manifest["poses"]}
    train_angles = [splits[n[4:]]["angles"] for n in train]
    for name, split in [(n, "test") for n in test] + [(n, "val") for n in val]:
        assert splits[name[4:]]["split"] == split
        assert splits[name[4:]]["angles"] not in train_angles
    assert {s["name"]: s["split"] for s in manifest["shapes"]}[val[0]] == "val"
    for variant in cfg.variants:  # the variants hold the validation shapes too
        assert (root / cfg.variant_name(variant) / "val.txt").read_text().split() == val
    genders = [s["phenotype"]["gender"] for s in manifest["subjects"]]
    assert min(genders) < 0.1 and max(genders) > 0.9  # both sexes


def test_reader_loads_the_generated_dataset(humans_small):
    from rfmnet.data.layout import locate_dataset
    from rfmnet.data.splits import resolve_split
    from rfmnet.data.vts import check_row_counts, read_vts

    root, cfg, _ = humans_small
    for name in _datasets(cfg):
        files = locate_dataset(root, name)
        test = resolve_split(files, "auto", "test")
        assert test == split_names(cfg)[1]
        corres = {}
        for shape in files.shapes:
            verts, _ = read_shape(files.shapes[shape])
            corres[shape] = read_vts(files.vts_path(shape), len(verts))
        check_row_counts(corres, name)
    assert resolve_split(locate_dataset(root, cfg.name), "auto", "train") == split_names(cfg)[0]


def test_second_run_regenerates_nothing(humans_small, monkeypatch):
    import rfmnet.data.humans.generate as gen
    import rfmnet.data.humans.model as model

    root, cfg, folder = humans_small
    stamps = {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}

    def forbidden(*args, **kwargs):
        raise AssertionError("a complete dataset must not be regenerated")

    monkeypatch.setattr(model, "load_body_model", forbidden)
    monkeypatch.setattr(gen, "process_shape", forbidden)
    assert generate_humans(root, cfg) == folder
    assert ensure_humans(root, cfg) == folder
    assert stamps == {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}
    # the manifest is the last file written
    assert max(stamps.values()) == stamps[folder / "manifest.json"]


def test_completeness_tracks_config_and_files(humans_small, tmp_path):
    root, cfg, folder = humans_small
    assert is_complete(folder, cfg, verify_hashes=True)
    assert not is_complete(folder, small_config(seed=1))
    assert not is_complete(folder, small_config(target_vertices=1200))
    copy = tmp_path / "copy"
    for name in _datasets(cfg):
        shutil.copytree(root / name, copy / name)
    assert is_complete(copy / cfg.name, cfg, verify_hashes=True)
    test_shape = split_names(cfg)[1][0]
    off = copy / cfg.name / "off" / f"{test_shape}.off"
    off.write_text(off.read_text().replace("OFF", "OFF ", 1))
    assert is_complete(copy / cfg.name, cfg) and not is_complete(
        copy / cfg.name, cfg, verify_hashes=True
    )
    (copy / f"{cfg.name}_cloud" / "corres" / f"{test_shape}.vts").unlink()
    assert not is_complete(copy / cfg.name, cfg)


def test_same_seed_gives_identical_files(humans_small, tmp_path, caplog):
    root, cfg, folder = humans_small
    with caplog.at_level(logging.INFO, logger="rfmnet"):
        again = ensure_humans(tmp_path, cfg, n_workers=0, progress=False)  # serial this time
    notices = [r for r in caplog.records if r.levelno >= logging.WARNING]
    assert len(notices) == 1 and "generating" in notices[0].getMessage()
    assert "takes about" in notices[0].getMessage()
    first, second = read_manifest(folder), read_manifest(again)
    assert first["files"] == second["files"]
    for rel in first["files"]:
        assert (root / rel).read_bytes() == (tmp_path / rel).read_bytes(), rel
    assert (folder / "manifest.json").read_bytes() == (again / "manifest.json").read_bytes()


def test_data_config_forwards_the_generator_settings(tmp_path, ensure_humans_calls):
    """``data=humans data.humans.vertices=... data.humans.variants=false`` reaches the generator
    (so a smaller dataset gets its own complete folder instead of overwriting the default)."""
    from hydra import compose, initialize_config_dir

    from rfmnet.cli.builders import build_datamodule

    seen = ensure_humans_calls  # the configs the generator is asked for
    conf = str(Path(__file__).resolve().parents[2] / "conf")
    overrides = [
        "data=humans",
        f"paths.data_dir={tmp_path}",
        "data.name=HUMANS_2k",
        "data.humans.vertices=2000",
        "data.humans.variants=false",
    ]
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        cfg = compose("train", overrides=overrides)
    with pytest.raises(RuntimeError, match="stop here"):
        build_datamodule(cfg.data)
    (config,) = seen
    assert (config.name, config.target_vertices, config.variants) == ("HUMANS_2k", 2000, ())
    default = HumansConfig()
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        cfg = compose("train", overrides=["data=humans", f"paths.data_dir={tmp_path}"])
    with pytest.raises(RuntimeError):
        build_datamodule(cfg.data)
    assert seen[-1] == default  # the default run asks for exactly the default dataset


def test_train_and_test_files_do_not_depend_on_the_validation_split(humans_small, tmp_path):
    """The validation split (generator version 2) adds shapes; the training and test shapes are
    those of a config without one (version 1's), byte for byte."""
    root, cfg, folder = humans_small
    bare = small_config(n_val_subjects=0, n_val_poses=0)
    generate_humans(tmp_path, bare, n_workers=2, progress=False)
    assert not (tmp_path / bare.name / "val.txt").exists()
    files = read_manifest(tmp_path / bare.name)["files"]
    val = set(val_names(cfg))
    kept = {rel: h for rel, h in read_manifest(folder)["files"].items()}
    kept = {r: h for r, h in kept.items() if Path(r).stem not in val and "val.txt" not in r}
    assert files == kept
