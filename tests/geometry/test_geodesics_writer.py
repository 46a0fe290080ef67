"""``python -m rfmnet.data.geodesics ROOT/NAME``: dist/*.mat files that evaluate exactly like
distances computed on the fly, resumable, checked, never clobbering a user's file."""

import os
import stat
import subprocess
import sys

import numpy as np
import pytest
import scipy.io
from synthdata import write_dataset

from rfmnet.data.geodesics.__main__ import main
from rfmnet.data.shapeset import ShapeSet
from rfmnet.errors import ShapeReadError
from rfmnet.geometry.geodesics import load_dist_mat
from rfmnet.geometry.io import write_off
from rfmnet.geometry.preprocess import PreprocessConfig
from rfmnet.metrics.evaluate import evaluate_pairs

CFG = PreprocessConfig(k=20, gradients=False)


def _errors(root, name, cache):
    ss = ShapeSet(
        root,
        name,
        split="all",
        preprocess=CFG,
        cache_dir=cache,
        n_workers=1,
        require_corres=True,
        progress=False,
    )
    rng = np.random.default_rng(0)
    maps = {
        (i, j): rng.integers(0, ss[j].n_verts, ss[i].n_verts)
        for i in range(len(ss))
        for j in range(len(ss))
        if i != j
    }
    acc = evaluate_pairs(ss, ss, list(maps), lambda i, j: maps[(i, j)], progress=False)
    return acc.pair_means(), ss


@pytest.mark.parametrize("cloud", [False, True])
def test_written_matrices_evaluate_like_on_the_fly_rows(tmp_path, cloud):
    folder = write_dataset(tmp_path, "D", n_shapes=3, subdivisions=2, cloud=cloud)
    before, ss = _errors(tmp_path, "D", None)
    assert all(ss.oracle(i).n_computed > 0 for i in range(3))
    assert main([str(folder), "--in-place", "--quiet"]) == 0
    after, ss = _errors(tmp_path, "D", None)
    assert all(ss.oracle(i).n_computed == 0 for i in range(3))  # read from dist/*.mat
    np.testing.assert_allclose(after, before, rtol=1e-5)
    for name in ss.names:
        d = load_dist_mat(folder / "dist" / f"{name}.mat")
        assert d.dtype == np.float32 and d.shape == (162, 162)
        np.testing.assert_allclose(np.diag(d), 0.0, atol=1e-6)
    assert not [p for p in (folder / "dist").iterdir() if p.suffix != ".mat"]  # no temp files


def test_resume_check_and_user_files_left_alone(tmp_path, capsys):
    folder = write_dataset(tmp_path, "D", n_shapes=3, subdivisions=2)
    dist = folder / "dist"
    dist.mkdir()
    # a user's broken file and a matrix at twice the scale: reported, never overwritten
    (dist / "shape_000.mat").write_bytes(b"truncated")
    assert main([str(folder), "--in-place", "--quiet"]) == 1
    assert (dist / "shape_000.mat").read_bytes() == b"truncated"
    out = capsys.readouterr().out
    assert "1 invalid" in out and "2 written" in out
    mtimes = {p.name: p.stat().st_mtime_ns for p in dist.iterdir()}
    assert (
        main([str(folder), "--in-place", "--quiet"]) == 1
    )  # resumes: the complete files are skipped
    assert {p.name: p.stat().st_mtime_ns for p in dist.iterdir()} == mtimes
    assert "2 skipped" in capsys.readouterr().out
    assert main([str(folder), "--in-place", "--quiet", "--overwrite", "--shapes", "shape_000"]) == 0
    good = load_dist_mat(dist / "shape_001.mat")
    scipy.io.savemat(dist / "shape_001.mat", {"dist": 2 * good})
    assert main([str(folder), "--check", "--quiet"]) == 1
    out = capsys.readouterr().out
    assert "2 ok" in out and "1 differs" in out
    np.testing.assert_array_equal(load_dist_mat(dist / "shape_001.mat"), 2 * good)  # untouched


@pytest.mark.parametrize("factor", [2.0, 0.5, 1.15])
def test_a_matrix_at_the_wrong_scale_is_an_error_not_rescaled(tmp_path, factor):
    folder = write_dataset(tmp_path, "D", n_shapes=3, subdivisions=2)
    before, _ = _errors(tmp_path, "D", None)
    assert main([str(folder), "--in-place", "--quiet"]) == 0
    after, ss = _errors(tmp_path, "D", None)  # the written files load and score as before
    np.testing.assert_allclose(after, before, rtol=1e-5)
    assert all(getattr(ss.oracle(i), "scale", None) == 1.0 for i in range(3))
    path = folder / "dist" / "shape_001.mat"
    good = load_dist_mat(path)
    scipy.io.savemat(path, {"dist": factor * good})
    load_dist_mat(path)  # a valid matrix as such: only its scale is wrong
    with pytest.raises(ShapeReadError, match=rf"{path}: its distances are {factor:g} times"):
        _errors(tmp_path, "D", None)
    with pytest.raises(ShapeReadError) as err:
        _errors(tmp_path, "D", None)
    assert (
        f"python -m rfmnet.data.geodesics {folder} --in-place --overwrite --shapes shape_001"
        in str(err.value)
    )
    assert (
        main([str(folder), "--in-place", "--quiet", "--overwrite", "--shapes", "shape_001"]) == 0
    )  # the fix
    np.testing.assert_allclose(_errors(tmp_path, "D", None)[0], before, rtol=1e-5)


def test_invalid_files_are_reported_by_check_and_replaced_by_overwrite(tmp_path, capsys):
    folder = write_dataset(tmp_path, "D", n_shapes=2, subdivisions=2)
    assert main([str(folder), "--in-place", "--quiet"]) == 0
    path = folder / "dist" / "shape_000.mat"
    bad = load_dist_mat(path).copy()
    bad[4, 9] = np.nan
    scipy.io.savemat(path, {"dist": bad})
    capsys.readouterr()
    assert main([str(folder), "--check", "--quiet"]) == 1
    assert "1 invalid" in capsys.readouterr().out
    with pytest.raises(ShapeReadError, match=r"shape_000.mat: 1 NaN distances \(first: D\[4, 9\]"):
        _errors(tmp_path, "D", None)
    assert main([str(folder), "--in-place", "--quiet", "--overwrite", "--shapes", "shape_000"]) == 0
    assert np.isfinite(load_dist_mat(path)).all()


def test_files_follow_the_umask(tmp_path):
    folder = write_dataset(tmp_path, "D", n_shapes=1, subdivisions=1)
    old = os.umask(0o022)
    try:
        assert main([str(folder), "--in-place", "--quiet"]) == 0
    finally:
        os.umask(old)
    mode = stat.S_IMODE((folder / "dist" / "shape_000.mat").stat().st_mode)
    assert mode == 0o644


def test_shapes_the_loader_repairs_are_refused(tmp_path, capsys):
    folder = write_dataset(tmp_path, "D", n_shapes=2, subdivisions=1)
    v = np.vstack([np.eye(3), np.zeros((1, 3)), [[1.0, 0, 0]]])  # vertex 4 duplicates vertex 0
    f = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])
    write_off(folder / "off" / "dup.off", v, f)
    assert main([str(folder), "--in-place", "--quiet"]) == 1
    assert not (folder / "dist" / "dup.mat").exists()
    assert "1 repaired" in capsys.readouterr().out


def test_command_line_as_documented(tmp_path):
    folder = write_dataset(tmp_path, "MY_DATASET", n_shapes=2, subdivisions=1)
    cmd = [sys.executable, "-m", "rfmnet.data.geodesics", str(folder), "--in-place"]
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    assert "2 written" in res.stdout
    res = subprocess.run(cmd + ["--check"], capture_output=True, text=True, check=False)
    assert res.returncode == 0 and "2 ok" in res.stdout
    res = subprocess.run(
        [*cmd[:3], str(tmp_path / "nope"), "--in-place"], capture_output=True, text=True
    )
    assert res.returncode == 2 and "not found" in res.stderr
    res = subprocess.run(cmd[:4], capture_output=True, text=True)  # where to? the user says
    assert res.returncode == 2 and "--in-place" in res.stderr and "--out DIR" in res.stderr
    assert sorted(p.name for p in folder.iterdir()) == ["corres", "dist", "off"]
