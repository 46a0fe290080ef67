"""The shipped pretrained checkpoints (src/rfmnet/pretrained): present, small, complete, usable."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from synthdata import template_mesh

import rfmnet.pretrained as pretrained
from rfmnet.data.rotate import axis_rotation
from rfmnet.errors import ConfigError
from rfmnet.geometry.io import write_off
from rfmnet.lit.predict import load_model
from rfmnet.matching import match_shapes
from rfmnet.pretrained import (
    PRETRAINED_CKPT,
    PRETRAINED_DIR,
    PRETRAINED_SCAN_CKPT,
    pretrained_checkpoints,
    resolve_checkpoint,
)

GROUPS = ("data", "backbone", "fmap", "loss", "optim", "trainer", "callbacks", "paths")


def _shipped(name: str, path) -> tuple[dict, dict]:
    """Check what every shipped checkpoint must be; return ``(checkpoint, its run's config)``."""
    assert resolve_checkpoint(name) == str(path)
    assert path.stat().st_size < 5_000_000
    ckpt = torch.load(path, map_location="cpu", weights_only=False)
    assert "optimizer_states" not in ckpt  # evaluation-only (rfmnet.pretrained.export)
    cfg = ckpt["hyper_parameters"]["config"]
    assert set(GROUPS) <= set(cfg) and cfg["seed"] == 0 and cfg["k"] == 128
    assert cfg["data"]["name"] == "HUMANS" and cfg["trainer"]["max_steps"] == 1000
    assert cfg["fmap"]["name"] == "wavelet" and cfg["loss"]["name"] == "unsup"
    model = load_model(path)
    assert model.k == 128 and not model.training
    return ckpt, cfg


def test_the_checkpoint_is_shipped_small_and_stores_its_whole_config():
    ckpt, cfg = _shipped("pretrained", PRETRAINED_CKPT)
    assert cfg["backbone"]["input_features"] == "hks"
    # the model card states what the file is: its step and its validation error
    card = (PRETRAINED_DIR / "README.md").read_text()
    assert f"step {ckpt['global_step']}" in card and "validation" in card


def test_the_pretrained_model_matches_a_shape_to_a_moved_copy_of_itself(tmp_path):
    verts, faces = template_mesh(3)  # 642 vertices, not a human: any shape runs
    q, _ = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    write_off(tmp_path / "a.off", verts, faces)
    write_off(tmp_path / "b.off", 3.0 * verts @ q.T + 1.0, faces)
    result = match_shapes(tmp_path / "a.off", tmp_path / "b.off", "pretrained", tmp_path / "out")
    fixed = float((result["p2p"] == np.arange(len(verts))).mean())
    err = np.linalg.norm(verts[result["p2p"]] - verts, axis=1).mean()
    diag = np.linalg.norm(verts.max(0) - verts.min(0))
    assert fixed > 0.5 and err < 0.05 * diag, (fixed, err / diag)


def test_the_scan_checkpoint_is_shipped_small_and_is_the_xyz_run_with_clean_twins():
    ckpt, cfg = _shipped("pretrained_scan", PRETRAINED_SCAN_CKPT)
    assert cfg["backbone"]["input_features"] == "xyz" and cfg["data"]["feature"] == "xyz"
    assert cfg["data"]["cloud_scan"] is None and cfg["data"]["cloud_augment"] == 0.5
    card = (PRETRAINED_DIR / "README.md").read_text()
    section = card.split("# Pretrained checkpoint for scans: `humans_scan_xyz.ckpt`")[1]
    assert f"step {ckpt['global_step']}, uniform" in section and "validation scans" in section


def test_the_scan_model_matches_a_shape_to_a_scaled_and_shifted_copy_of_itself(tmp_path):
    # xyz input: scale and placement are normalized away, a rotation is not (model card)
    verts, faces = template_mesh(3)
    write_off(tmp_path / "a.off", verts, faces)
    write_off(tmp_path / "b.off", 3.0 * verts + 1.0, faces)
    result = match_shapes(
        tmp_path / "a.off", tmp_path / "b.off", "pretrained_scan", tmp_path / "out"
    )
    err = np.linalg.norm(verts[result["p2p"]] - verts, axis=1).mean()
    diag = np.linalg.norm(verts.max(0) - verts.min(0))
    assert err < 0.05 * diag, err / diag


def test_up_y_shows_the_model_shapes_standing_along_y_as_if_along_z(tmp_path, monkeypatch):
    # the same two shapes, once in the training bodies' frame (z up), once with y up: up=y
    # turns the second pair back, so the xyz model reads the same coordinates and maps alike
    import rfmnet.matching as matching

    seen, predict = [], matching._predict
    monkeypatch.setattr(
        matching,
        "_predict",
        lambda model, x, y, *a: seen.append((x, y)) or predict(model, x, y, *a),
    )
    verts, faces = template_mesh(3)
    other = 2.0 * verts + np.array([0.0, 0.1, 0.0])
    other[:, 2] += 0.05 * np.sin(3 * verts[:, 0])
    to_y = axis_rotation("x", -90)  # z -> y
    for name, v in {"a": verts, "b": other, "ay": verts @ to_y.T, "by": other @ to_y.T}.items():
        write_off(tmp_path / f"{name}.off", v, faces)
    upright = match_shapes(
        tmp_path / "a.off", tmp_path / "b.off", "pretrained_scan", tmp_path / "z"
    )
    lying = match_shapes(
        tmp_path / "ay.off", tmp_path / "by.off", "pretrained_scan", tmp_path / "y", up="y"
    )
    match_shapes(tmp_path / "ay.off", tmp_path / "by.off", "pretrained_scan", tmp_path / "n")
    (xz, yz), (xy, yy), (xn, _) = seen
    np.testing.assert_allclose(xy.verts, xz.verts, atol=1e-5)
    np.testing.assert_allclose(yy.verts, yz.verts, atol=1e-5)
    assert not np.allclose(xn.verts, xz.verts, atol=1e-2)  # without up=y: another input
    assert (lying["p2p"] == upright["p2p"]).mean() > 0.99 and lying["up"] == "y"
    with pytest.raises(ConfigError, match="up='w'"):
        match_shapes(
            tmp_path / "a.off", tmp_path / "b.off", "pretrained_scan", tmp_path / "w", up="w"
        )


@pytest.fixture(scope="module")
def turned_pair(tmp_path_factory):
    """``(args, right)``: ``match_shapes``' first arguments for a shape and itself turned by 90
    degrees about z, and the share of vertices a result maps to themselves (the truth), which
    the xyz model's map of the pair as it is keeps low."""
    tmp = tmp_path_factory.mktemp("turned")
    verts, faces = template_mesh(3)
    write_off(tmp / "a.off", verts, faces)
    write_off(tmp / "b.off", verts @ axis_rotation("z", 90).T, faces)
    args = (tmp / "a.off", tmp / "b.off", "pretrained_scan")

    def right(result) -> float:
        return float((result["p2p"] == np.arange(len(verts))).mean())

    plain = match_shapes(*args, tmp / "plain")
    assert plain["orient"] is None and right(plain) < 0.25
    return args, right


def test_the_orientation_search_turns_the_source_to_face_the_target(turned_pair, tmp_path):
    # the search in two stages (16 turns of the source, judged by Eq. 7, then 16 of both)
    # finds the turn that undoes it
    args, right = turned_pair
    two_stages = {"axis": "z", "angles": 16, "points": None}
    found = match_shapes(*args, tmp_path / "search", orient=two_stages)
    assert found["orient"]["angle"] == 90.0 and len(found["orient"]["losses"]) == 16
    assert found["orient"]["losses"][4] == min(found["orient"]["losses"])
    assert len(found["orient"]["frame_losses"]) == 16  # then the frame stage, on by default
    assert right(found) > 0.5


def test_the_joint_search_turns_the_source_to_face_the_target_on_a_sample(turned_pair, tmp_path):
    # every (source turn, target turn) judged on 300 farthest points per shape
    args, right = turned_pair
    found = match_shapes(*args, tmp_path / "joint", orient={"angles": 16, "points": 300})
    record = found["orient"]
    assert record["angle"] == 90.0 and record["points"] == 300
    losses = np.array(record["joint_losses"])
    a, b = np.unravel_index(losses.argmin(), losses.shape)
    assert losses.shape == (16, 16) and (a - b) % 16 == 4 and record["frame"] == 22.5 * b
    assert right(found) > 0.5


def test_the_joint_search_is_equivariant_and_its_sample_does_not_turn():
    # a pair turned together by 90 degrees gets the same losses, shifted by 90 degrees on both
    # axes, the same final frame and the same map; the farthest-point sample is that of the
    # unturned shape, and a sample as large as the shape is all of it
    from rfmnet.data.rotate import rotate_tensors
    from rfmnet.geometry.preprocess import PreprocessConfig, preprocess_arrays
    from rfmnet.lit.orient import farthest_points, sampled_turns, search_joint
    from rfmnet.lit.predict import model_tensors

    model = load_model(resolve_checkpoint("pretrained_scan")).eval()
    verts, faces = template_mesh(3)
    cfg = PreprocessConfig(k=model.k)
    x, y = (
        model_tensors(model, preprocess_arrays(v, faces, cfg))
        for v in (verts, verts * np.array([1.1, 0.95, 1.0]))
    )
    R90 = axis_rotation("z", 90)
    xt, yt = (rotate_tensors(t, R90, model.feature) for t in (x, y))
    sample, sample_t = farthest_points(x["verts"], 200), farthest_points(xt["verts"], 200)
    assert len(set(sample.tolist())) == 200 and (sample == sample_t).float().mean() > 0.95
    assert torch.equal(farthest_points(x["verts"], 10_000), torch.arange(len(verts)))
    R_x, R_y, rec, sx, sy = search_joint(model, x, y, n=8, points=200)
    R_xt, R_yt, rec_t, sxt, syt = search_joint(model, xt, yt, n=8, points=200)
    grid, grid_t = np.array(rec["joint_losses"]), np.array(rec_t["joint_losses"])
    np.testing.assert_allclose(grid_t, np.roll(grid, (-2, -2), axis=(0, 1)), rtol=2e-2)
    assert rec_t["angle"] == rec["angle"] and rec_t["frame"] == (rec["frame"] - 90.0) % 360.0
    np.testing.assert_allclose(sxt["verts"].numpy(), sx["verts"].numpy(), atol=1e-5)
    np.testing.assert_allclose(sx["verts"].numpy(), x["verts"].numpy() @ R_x.T, atol=1e-5)
    np.testing.assert_allclose(sy["verts"].numpy(), y["verts"].numpy() @ R_y.T, atol=1e-5)
    p2p = model.predict_p2p({"x": sx, "y": sy, "index": (0, 0)})
    p2p_t = model.predict_p2p({"x": sxt, "y": syt, "index": (0, 0)})
    assert (p2p == p2p_t).mean() > 0.99
    # views computed once for a shape in several pairs (eval.py) give the same search
    views = [sampled_turns(model, t, n=8, points=200) for t in (x, y)]
    _, _, kept, kx, _ = search_joint(
        model, x, y, n=8, points=200, views_x=views[0], views_y=views[1]
    )
    assert kept == rec and torch.equal(kx["learned"], sx["learned"])
    # without the frame, the target stays as given (its learned features included)
    _, R_none, only, _, same_y = search_joint(model, x, y, n=8, points=200, frame=False)
    assert "frame" not in only and same_y["verts"] is y["verts"]
    assert np.array_equal(R_none, np.eye(3)) and np.array(only["joint_losses"]).shape == (8, 1)


def test_the_frame_search_is_equivariant_and_turns_both_shapes(tmp_path):
    # the frame stage turns both shapes by one angle: for a pair already turned together by
    # 90 degrees (a multiple of the step), it must choose the same final frame, 90 degrees less,
    # with the same map; and match.py turns the target by the frame, the source by frame @ turn
    from rfmnet.data.rotate import rotate_tensors
    from rfmnet.geometry.preprocess import PreprocessConfig, preprocess_arrays
    from rfmnet.lit.orient import search_frame, search_orientation
    from rfmnet.lit.predict import model_tensors

    model = load_model(resolve_checkpoint("pretrained_scan")).eval()
    verts, faces = template_mesh(3)
    other = verts * np.array([1.1, 0.95, 1.0])
    cfg = PreprocessConfig(k=model.k)

    def tensors(v):
        return model_tensors(model, preprocess_arrays(v, faces, cfg))

    x, y = tensors(verts), tensors(other)
    R90 = axis_rotation("z", 90)
    xt, yt = (rotate_tensors(t, R90, model.feature) for t in (x, y))
    _, rec, fx, fy = search_frame(model, x, y, n=8)
    _, rec_t, fxt, fyt = search_frame(model, xt, yt, n=8)
    assert rec_t["frame"] == (rec["frame"] - 90.0) % 360.0
    np.testing.assert_allclose(rec_t["frame_losses"], np.roll(rec["frame_losses"], -2), rtol=1e-4)
    np.testing.assert_allclose(fxt["verts"].numpy(), fx["verts"].numpy(), atol=1e-5)
    p2p = model.predict_p2p({"x": fx, "y": fy, "index": (0, 0)})
    p2p_t = model.predict_p2p({"x": fxt, "y": fyt, "index": (0, 0)})
    assert (p2p == p2p_t).mean() > 0.99

    # both stages: R_x = R_frame @ R_turn turns the source, R_frame the target
    R_x, R_y, record, sx, sy = search_orientation(model, x, yt, n=8)
    want_x = x["verts"].numpy() @ R_x.T
    np.testing.assert_allclose(sx["verts"].numpy(), want_x, atol=1e-5)
    np.testing.assert_allclose(sy["verts"].numpy(), yt["verts"].numpy() @ R_y.T, atol=1e-5)
    assert {"angle", "losses", "frame", "frame_losses"} <= set(record)
    R_only, R_none, only, _, same_y = search_orientation(model, x, yt, n=8, frame=False)
    assert "frame" not in only and same_y is yt and np.array_equal(R_none, np.eye(3))
    np.testing.assert_allclose(R_only, axis_rotation("z", only["angle"]), atol=1e-12)


@pytest.mark.parametrize("name", sorted(pretrained_checkpoints()))
def test_a_missing_shipped_checkpoint_is_an_error_naming_its_file(name, tmp_path, monkeypatch):
    attr = {"pretrained": "PRETRAINED_CKPT", "pretrained_scan": "PRETRAINED_SCAN_CKPT"}[name]
    missing = tmp_path / "nowhere" / f"{name}.ckpt"
    monkeypatch.setattr(pretrained, attr, missing)
    with pytest.raises(ConfigError, match="not installed") as err:
        resolve_checkpoint(name)
    assert f"ckpt_path={name}" in str(err.value) and str(missing) in str(err.value)
    others = set(pretrained_checkpoints()) - {name}
    assert all(resolve_checkpoint(o) != str(missing) for o in others)  # the others unaffected
