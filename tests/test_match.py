"""``match.py`` / :func:`rfmnet.matching.match_shapes`: two shape files, a tiny checkpoint (a few
training steps on synthetic shapes), the result files, and the errors.

Quality is checked against what a 2-step model gives on a shape matched to itself (about 85%
of the vertices are fixed points): the same shape moved, scaled, re-indexed or sampled as a
point cloud must not do much worse, and a wrong vertex order or index base would drop the
fixed points to ~0.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from synthdata import write_dataset

from rfmnet.errors import ConfigError, ShapeError, ShapeReadError
from rfmnet.geometry.io import read_shape, write_off, write_ply
from rfmnet.matching import OUTPUT_FILES, match_shapes

REPO = Path(__file__).resolve().parents[1]
CONF = str(REPO / "conf")
K = 16  # debug=tiny's k


@pytest.fixture
def shape(tmp_path) -> tuple[Path, np.ndarray, np.ndarray]:
    """``(path, verts, faces)`` of a 642-vertex test shape written to ``tmp_path/in/a.off``."""
    write_dataset(tmp_path / "gen", "ONE", n_shapes=1, subdivisions=3, seed=11)
    path = tmp_path / "in" / "a.off"
    path.parent.mkdir()
    shutil.copy(tmp_path / "gen" / "ONE" / "off" / "shape_000.off", path)
    verts, faces = read_shape(path)
    return path, verts, faces


def _p2p(out: Path, n_src: int, n_tgt: int) -> np.ndarray:
    """``p2p.txt`` as 0-based indices, after checking one valid 1-based index per line."""
    lines = (out / "p2p.txt").read_text().splitlines()
    assert len(lines) == n_src
    assert all(line.strip().isdigit() for line in lines)
    p2p = np.array(lines, dtype=np.int64)
    assert p2p.min() >= 1 and p2p.max() <= n_tgt
    return p2p - 1


def _quality(verts: np.ndarray, p2p_as_src_vertex: np.ndarray) -> tuple[float, float]:
    """(fixed-point fraction, mean Euclidean error / bounding-box diagonal) of a map whose
    image, written as source vertices, should be the identity."""
    diag = np.linalg.norm(verts.max(0) - verts.min(0))
    fixed = float(np.mean(p2p_as_src_vertex == np.arange(len(verts))))
    err = float(np.linalg.norm(verts[p2p_as_src_vertex] - verts, axis=1).mean() / diag)
    return fixed, err


def _moved(verts: np.ndarray, seed: int = 1) -> np.ndarray:
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    return verts @ q.T * 37.0 + np.array([5.0, -3.0, 100.0])


def _match_cfg(src, tgt, ckpt, out, *overrides: str):
    """``match.yaml`` for two files, one thread, no operator cache."""
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(
            "match",
            overrides=[
                f"src={src}",
                f"tgt={tgt}",
                f"ckpt_path={ckpt}",
                f"out={out}",
                "cache_dir=null",
                "torch_threads=1",
                *overrides,
            ],
        )


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_a_shape_to_itself_is_close_to_identity_with_every_output(tiny_ckpt, shape, tmp_path):
    path, verts, faces = shape
    before = _digest(path.parent)
    out = tmp_path / "out"
    result = match_shapes(path, path, tiny_ckpt, out, cache_dir="default")

    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUT_FILES)
    p2p = _p2p(out, len(verts), len(verts))
    assert np.array_equal(p2p, result["p2p"])
    fixed, err = _quality(verts, p2p)
    assert fixed > 0.5 and err < 0.05, (fixed, err)  # a 2-step model: ~0.85 and ~0.01

    C = np.loadtxt(out / "C.txt")
    assert C.shape == (K, K) and np.allclose(C, result["C"], atol=1e-6)
    assert (out / "transfer.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = result  # also summary.json, with the arrays left out
    assert json.loads((out / "summary.json").read_text()) == {
        k: v for k, v in summary.items() if k not in ("p2p", "C")
    }
    assert summary["same_file"] and summary["src"]["vertices"] == len(verts)
    assert summary["model"]["k"] == K and summary["checkpoint"] == str(tiny_ckpt.resolve())
    stages = {"read", "load_checkpoint", "preprocess_src", "features", "map", "write"}
    assert stages <= set(summary["times_s"]) and summary["total_s"] > 0

    import trimesh

    tgt_ply = trimesh.load(out / "tgt_colored.ply", process=False)
    src_ply = trimesh.load(out / "src_colored.ply", process=False)
    for ply in (tgt_ply, src_ply):  # the input geometry, as read
        assert np.allclose(ply.vertices, verts, atol=1e-5 * np.abs(verts).max())
        assert np.array_equal(ply.faces, faces)
    tgt_rgb = np.asarray(tgt_ply.visual.vertex_colors)[:, :3]
    src_rgb = np.asarray(src_ply.visual.vertex_colors)[:, :3]
    assert np.array_equal(src_rgb, tgt_rgb[p2p])  # source colors = matched target colors
    assert len(np.unique(tgt_rgb, axis=0)) > len(verts) // 2  # a smooth, varying coloring
    assert _digest(path.parent) == before  # inputs untouched, nothing written beside them


def test_a_moved_scaled_reindexed_copy_gives_the_same_map_as_the_shape_itself(
    tiny_ckpt, shape, tmp_path
):
    """Normalization invariance, through the target file's vertex order and another format,
    and the convention of ``C.txt``: it gives ``p2p.txt`` back through the predictor's
    spectral nearest neighbours (coefficients on the target to coefficients on the source)."""
    from rfmnet.fmap.p2p import p2p_from_fmap
    from rfmnet.geometry.cache import OperatorCache, default_cache_dir
    from rfmnet.geometry.preprocess import load_shape
    from rfmnet.matching import checkpoint_preprocessing, load_checkpoint

    path, verts, faces = shape
    perm = np.random.default_rng(2).permutation(len(verts))  # copy vertex j = vertex perm[j]
    inv = np.argsort(perm)
    moved = tmp_path / "in" / "b moved.ply"  # a space in the name, a PLY
    write_ply(moved, _moved(verts)[perm], inv[faces])

    self_out, moved_out = tmp_path / "self", tmp_path / "moved"
    match_shapes(path, path, tiny_ckpt, self_out, cache_dir="default")
    match_shapes(path, moved, tiny_ckpt, moved_out, cache_dir="default")
    p2p_self = _p2p(self_out, len(verts), len(verts))
    p2p_moved = _p2p(moved_out, len(verts), len(verts))
    fixed_self, err_self = _quality(verts, p2p_self)
    fixed_moved, err_moved = _quality(verts, perm[p2p_moved])
    assert fixed_moved >= fixed_self - 0.05, (fixed_self, fixed_moved)
    assert err_moved <= 1.2 * err_self + 1e-3, (err_self, err_moved)

    model = load_checkpoint(tiny_ckpt)
    cfg = checkpoint_preprocessing(model)
    cache = OperatorCache(default_cache_dir())
    x, y = load_shape(path, cfg, cache), load_shape(moved, cfg, cache)
    C = np.loadtxt(moved_out / "C.txt", dtype=np.float32)
    import torch

    ex, ey = (torch.from_numpy(np.ascontiguousarray(s.evecs[:, :K])) for s in (x, y))
    from_C = p2p_from_fmap(torch.from_numpy(C), ex, ey).numpy()
    assert np.mean(from_C == p2p_moved) > 0.99  # no repairs: file order = preprocessed order


def test_a_point_cloud_copy_runs_and_writes_every_output(tiny_ckpt, shape, tmp_path):
    path, verts, faces = shape
    cloud = tmp_path / "in" / "cloud.off"
    write_off(cloud, verts, None)
    out = tmp_path / "out"
    result = match_shapes(path, cloud, tiny_ckpt, out, cache_dir=None)
    assert sorted(p.name for p in out.iterdir()) == sorted(OUTPUT_FILES)
    assert result["tgt"]["point_cloud"] and not result["src"]["point_cloud"]
    p2p = _p2p(out, len(verts), len(verts))
    fixed, err = _quality(verts, p2p)
    assert err < 0.1, (fixed, err)  # a 2-step model: ~0.02
    assert len(read_shape(out / "tgt_colored.ply")[1]) == 0  # a cloud stays a cloud
    assert np.array_equal(read_shape(out / "src_colored.ply")[1], faces)


def test_vertices_that_validation_merges_or_drops_still_get_one_match_each(
    tiny_ckpt, shape, tmp_path
):
    """Two extra vertices used by no face: first a point next to vertex 0 (dropped), last a
    duplicate of vertex 5 (merged into it). Each gets a line, its neighbour's match, no match
    points at them, and the others keep their match in the files' order (shifted by one)."""
    path, verts, faces = shape
    n = len(verts)
    messy_verts = np.vstack([verts[0] + 1e-3, verts, verts[5]])  # file vertex i + 1 = vertex i
    messy = tmp_path / "in" / "messy.off"
    write_off(messy, messy_verts, faces + 1)
    out = tmp_path / "out"
    result = match_shapes(messy, messy, tiny_ckpt, out, cache_dir=None)
    assert result["src"]["vertices"] == n + 2 and result["src"]["vertices_used"] == n
    p2p = _p2p(out, n + 2, n + 2)
    assert p2p[0] == p2p[1] and p2p[n + 1] == p2p[1 + 5]
    assert 0 not in p2p and n + 1 not in p2p
    fixed, _ = _quality(verts, p2p[1 : n + 1] - 1)
    assert fixed > 0.5


def test_several_components_are_an_error_unless_the_command_keeps_the_largest(
    tiny_ckpt, shape, tmp_path
):
    """The checkpoint's ``components=error`` holds (its message names the key of match.yaml);
    ``data.preprocess.components=largest`` keeps the shape, and the small copy's vertices
    (dropped) get the match of their nearest kept vertex."""
    from rfmnet.cli.match import run_matching

    path, verts, faces = shape
    n = len(verts)
    small = 0.3 * verts + np.array([10.0, 0.0, 0.0])  # a second, smaller component
    two = tmp_path / "in" / "two.off"
    write_off(two, np.vstack([verts, small]), np.vstack([faces, faces + n]))
    with pytest.raises(ShapeError, match="data.preprocess.components=largest") as err:
        match_shapes(two, path, tiny_ckpt, tmp_path / "never", cache_dir=None)
    assert str(two) in str(err.value)
    out = tmp_path / "out"
    cfg = _match_cfg(two, path, tiny_ckpt, out, "data.preprocess.components=largest")
    result = run_matching(cfg, tmp_path / "run")
    assert result["src"]["vertices_used"] == n and result["preprocess"]["components"] == "largest"
    p2p = _p2p(out, 2 * n, n)
    from scipy.spatial import cKDTree

    nearest = cKDTree(verts).query(small)[1]  # [n] kept vertex next to each dropped one
    assert np.array_equal(p2p[n:], p2p[nearest])
    fixed, _ = _quality(verts, p2p[:n])
    assert fixed > 0.5


def test_out_must_be_new_or_empty_and_inputs_stay_byte_identical(tiny_ckpt, shape, tmp_path):
    path, _, _ = shape
    before = _digest(path.parent)
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "keep.txt").write_text("not ours\n")
    with pytest.raises(ConfigError, match="files in it") as err:
        match_shapes(path, path, tiny_ckpt, foreign)
    assert "\n" not in str(err.value)
    assert _digest(foreign) == {"keep.txt": hashlib.sha256(b"not ours\n").hexdigest()}
    with pytest.raises(ConfigError, match="is a file"):
        match_shapes(path, path, tiny_ckpt, foreign / "keep.txt")

    empty = tmp_path / "empty"
    empty.mkdir()
    match_shapes(path, path, tiny_ckpt, empty, cache_dir=None)
    assert sorted(p.name for p in empty.iterdir()) == sorted(OUTPUT_FILES)
    assert _digest(path.parent) == before


def test_pretrained_without_the_file_is_one_config_error_saying_how_to_get_one(
    shape, tmp_path, monkeypatch
):
    import rfmnet.pretrained as pretrained
    from rfmnet.cli.evaluate import run_evaluation
    from rfmnet.pretrained import resolve_checkpoint

    missing = tmp_path / "nowhere" / "humans_default.ckpt"
    monkeypatch.setattr(pretrained, "PRETRAINED_CKPT", missing)
    with pytest.raises(ConfigError, match="python train.py") as err:
        resolve_checkpoint("pretrained")
    message = str(err.value)
    assert str(missing) in message and "ckpt_path=" in message and "\n" not in message
    assert resolve_checkpoint("runs/last.ckpt") == "runs/last.ckpt"  # other paths as given

    path, _, _ = shape
    with pytest.raises(ConfigError, match="not installed"):
        match_shapes(path, path, "pretrained", tmp_path / "out")
    assert not (tmp_path / "out").exists()
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("match", overrides=[f"src={path}", f"tgt={path}"])
        assert cfg.ckpt_path == "pretrained"  # match.py's default
        eval_cfg = compose("eval", overrides=["ckpt_path=pretrained", "progress=false"])
    with pytest.raises(ConfigError, match="not installed"):  # eval.py resolves the name too
        run_evaluation(eval_cfg, tmp_path / "eval")

    present = tmp_path / "humans_default.ckpt"
    present.write_bytes(b"")
    monkeypatch.setattr(pretrained, "PRETRAINED_CKPT", present)
    assert resolve_checkpoint("pretrained") == str(present)


def test_bad_inputs_are_one_line_errors_naming_the_file(tiny_ckpt, shape, tmp_path):
    path, verts, _ = shape
    garbage = tmp_path / "in" / "garbage.off"
    garbage.write_text("OFF\n3 1 0\n0 0 zero\n")
    point = tmp_path / "in" / "point.off"
    write_off(point, np.zeros((40, 3)), None)  # every vertex at one place
    sparse = tmp_path / "in" / "sparse.off"
    write_off(sparse, verts[:12], None)  # a point cloud too small for k=16
    cases = [
        (tmp_path / "in" / "missing.off", ShapeReadError),
        (tmp_path / "in" / "a.stl", ShapeReadError),
        (garbage, ShapeReadError),
        (point, ShapeError),
        (sparse, ShapeError),
    ]
    (tmp_path / "in" / "a.stl").write_text("solid a\n")
    for bad, error in cases:
        for src, tgt in ((bad, path), (path, bad)):
            with pytest.raises(error) as err:
                match_shapes(src, tgt, tiny_ckpt, tmp_path / "out", cache_dir=None)
            assert str(bad) in str(err.value) and "\n" not in str(err.value)
    with pytest.raises(ConfigError, match="does not exist"):
        match_shapes(path, path, tmp_path / "none.ckpt", tmp_path / "out")
    with pytest.raises(ConfigError, match=f"checkpoint {garbage} is unreadable"):
        match_shapes(path, path, garbage, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_match_yaml_runs_refinement_and_refuses_a_missing_shape(tiny_ckpt, shape, tmp_path):
    from rfmnet.cli.match import run_matching

    path, verts, _ = shape
    out = tmp_path / "zo"
    cfg = _match_cfg(path, path, tiny_ckpt, out, "refine=zoomout", "zoomout.k_start=8")
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        no_tgt = compose("match", overrides=[f"src={path}", f"ckpt_path={tiny_ckpt}"])
    result = run_matching(cfg, tmp_path / "run_dir_unused")
    assert result["refine"] == "zoomout" and not (tmp_path / "run_dir_unused").exists()
    fixed, _ = _quality(verts, _p2p(out, len(verts), len(verts)))
    assert fixed > 0.5
    with pytest.raises(ConfigError, match="no tgt shape file given; usage: python match.py"):
        run_matching(no_tgt, tmp_path / "run")


def test_marginals_area_is_used_and_recorded_and_bad_values_fail_first(tiny_ckpt, shape, tmp_path):
    from rfmnet.cli.match import run_matching
    from rfmnet.fmap.modules import LstsqFmap
    from rfmnet.lit.predict import set_marginals

    path, verts, _ = shape
    uniform = run_matching(_match_cfg(path, path, tiny_ckpt, tmp_path / "u"), tmp_path / "x")
    area = run_matching(
        _match_cfg(path, path, tiny_ckpt, tmp_path / "a", "marginals=area"), tmp_path / "x"
    )
    assert uniform["model"]["marginals"] == "uniform" and area["model"]["marginals"] == "area"
    assert not np.array_equal(uniform["C"], area["C"])  # the option reaches the Sinkhorn
    fixed, _ = _quality(verts, _p2p(tmp_path / "a", len(verts), len(verts)))
    assert fixed > 0.5
    with pytest.raises(ConfigError, match="unknown Sinkhorn marginals 'mass'"):
        match_shapes(path, tmp_path / "missing.off", tiny_ckpt, tmp_path / "b", marginals="mass")

    class Lstsq:  # a model whose fmap has no Sinkhorn
        fmap, fmap_name = LstsqFmap(), "lstsq"

    assert set_marginals(Lstsq(), "checkpoint") is None
    with pytest.raises(ConfigError, match="fmap=lstsq has no Sinkhorn"):
        set_marginals(Lstsq(), "area")


def test_match_refine_tta_adapts_a_copy_and_logs_its_losses(tiny_ckpt, shape, tmp_path, caplog):
    from rfmnet.cli.match import run_matching

    path, verts, faces = shape
    tgt = tmp_path / "in" / "b.off"
    write_off(tgt, _moved(verts), faces)
    before = hashlib.sha256(Path(tiny_ckpt).read_bytes()).hexdigest()
    out = tmp_path / "tta"
    cfg = _match_cfg(path, tgt, tiny_ckpt, out, "refine=tta", "tta.steps=3", "tta.then=zoomout")
    with caplog.at_level("INFO", logger="rfmnet"):
        result = run_matching(cfg, tmp_path / "unused")
    summary = json.loads((out / "summary.json").read_text())
    assert summary["refine"] == "tta" and summary["tta"]["then"] == "zoomout"
    assert len(summary["tta"]["losses"]) == 3 and "tta" in summary["times_s"]
    assert "tta pair step 2: loss" in caplog.text  # every step's loss in the log
    fixed, _ = _quality(verts, _p2p(out, len(verts), len(verts)))
    assert fixed > 0.5 and len(result["p2p"]) == len(verts)
    assert hashlib.sha256(Path(tiny_ckpt).read_bytes()).hexdigest() == before
    with pytest.raises(ConfigError, match="tta.scope"):
        run_matching(
            _match_cfg(path, tgt, tiny_ckpt, tmp_path / "b", "refine=tta", "tta.scope=x"),
            tmp_path / "u2",
        )


def test_positional_arguments_become_src_and_tgt():
    from rfmnet.cli.match import positional_argv

    assert positional_argv(["match.py", "a.off", "b c.ply", "out=x"]) == [
        "match.py",
        "src='a.off'",
        "tgt='b c.ply'",
        "out=x",
    ]
    unchanged = [["match.py", "src=a.off", "tgt=b.off"], ["match.py", "--cfg", "job"]]
    for argv in unchanged:
        assert positional_argv(argv) == argv
    assert positional_argv(["m", "it's.off", "b.off"])[1] == "src='it\\'s.off'"
    for argv in (["m", "a.off"], ["m", "a.off", "b.off", "c.off"], ["m", "a", "b", "src=c"]):
        with pytest.raises(ConfigError, match="usage: python match.py SRC TGT"):
            positional_argv(argv)


def test_match_py_takes_two_positional_files(tiny_ckpt, shape, tmp_path):
    path, verts, faces = shape
    moved = tmp_path / "in" / "b moved.off"
    write_off(moved, _moved(verts), faces)
    run = tmp_path / "run"
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(REPO / "src"), os.environ.get("PYTHONPATH", "")]),
    }
    cmd = [sys.executable, "match.py", str(path), str(moved), f"ckpt_path={tiny_ckpt}"]
    cmd += [f"hydra.run.dir={run}", "torch_threads=1"]
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert set(OUTPUT_FILES) <= {p.name for p in run.iterdir()}
    _p2p(run, len(verts), len(verts))
    log = (run / "match.log").read_text()
    for stage in ("read", "load checkpoint", "preprocess source", "preprocess target"):
        assert stage in log
    for stage in ("features", "map", "write", "total"):
        assert f"\n{stage}" in log.replace("] - ", "\n"), stage

    bad = subprocess.run(
        [sys.executable, "match.py", str(path)], cwd=REPO, env=env, capture_output=True, text=True
    )
    assert bad.returncode != 0 and "usage: python match.py SRC TGT" in bad.stderr


def test_an_exported_checkpoint_is_smaller_and_matches_like_the_original(
    tiny_ckpt, shape, tmp_path
):
    from rfmnet.pretrained.export import export_checkpoint, main

    path, verts, _ = shape
    slim = tmp_path / "slim.ckpt"
    info = export_checkpoint(tiny_ckpt, slim)
    assert info["bytes"] == slim.stat().st_size < 0.6 * tiny_ckpt.stat().st_size  # no Adam moments
    import torch

    loaded = torch.load(slim, map_location="cpu", weights_only=False)
    assert "optimizer_states" not in loaded and "config" in loaded["hyper_parameters"]
    a = match_shapes(path, path, tiny_ckpt, tmp_path / "a", cache_dir="default")
    b = match_shapes(path, path, slim, tmp_path / "b", cache_dir="default")  # same operators
    assert np.array_equal(a["p2p"], b["p2p"]) and np.allclose(a["C"], b["C"], atol=1e-6)
    with pytest.raises(ConfigError, match="is unreadable"):
        export_checkpoint(path, tmp_path / "x.ckpt")  # an OFF file is no checkpoint
    assert not (tmp_path / "x.ckpt").exists()
    assert main([str(tiny_ckpt), str(tmp_path / "cli.ckpt")]) == 0
    # --marginals: stored in the network's arguments and in the run config, weights untouched
    assert main([str(tiny_ckpt), str(tmp_path / "area.ckpt"), "--marginals", "area"]) == 0
    area = torch.load(tmp_path / "area.ckpt", map_location="cpu", weights_only=False)
    hp = area["hyper_parameters"]
    assert hp["fmap"]["marginals"] == hp["config"]["fmap"]["marginals"] == "area"
    assert all(torch.equal(v, loaded["state_dict"][k]) for k, v in area["state_dict"].items())
    c = match_shapes(path, path, tmp_path / "area.ckpt", tmp_path / "c", cache_dir="default")
    d = match_shapes(path, path, slim, tmp_path / "d", cache_dir="default", marginals="area")
    assert c["model"]["marginals"] == "area" and np.allclose(c["C"], d["C"], atol=1e-6)
