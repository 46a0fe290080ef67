"""``eval.py``: configs composed with Hydra's compose API and run through
``rfmnet.cli.evaluate.run_evaluation``, plus one real subprocess run of the entry point."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from rfmnet.cli.evaluate import run_evaluation
from rfmnet.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"
N_SHAPES = 3
SMALL_K = ["data.k=30", "data.preprocess.k=30", "data.n_workers=1", "data.progress=false"]


def _cfg(overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("eval", overrides=["progress=false", *overrides])


def _data(folder):
    return ["data=generic", f"data.root={folder.parent}", f"data.name={folder.name}", *SMALL_K]


@pytest.fixture
def dataset(make_dataset):
    return make_dataset("EVAL", n_shapes=N_SHAPES, subdivisions=2)


def _check_outputs(out, summary, method):
    written = json.loads((out / "summary.json").read_text())
    for key in ("geo_err_mean", "geo_err_median", "n_pairs", "dataset", "method"):
        assert key in written, key
    assert written == summary
    assert written["dataset"] == "EVAL" and written["method"] == method
    assert written["n_pairs"] == N_SHAPES * (N_SHAPES - 1)
    with open(out / "pairs.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == written["n_pairs"]
    assert {"pair", "geo_err"} <= set(rows[0])
    assert rows[0]["pair"] == "shape_000->shape_001"
    mean_of_rows = np.mean([float(r["geo_err"]) for r in rows])
    assert mean_of_rows == pytest.approx(written["geo_err_mean"], rel=1e-9, abs=1e-12)
    assert (out / "pck.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return written


def test_ground_truth_baseline(dataset, tmp_path):
    cfg = _cfg(["baseline=gt", "save_maps=true", *_data(dataset)])
    out = tmp_path / "out_gt"
    summary = run_evaluation(cfg, out)
    written = _check_outputs(out, summary, "gt")
    assert written["geo_err_mean"] < 1e-6 and written["geo_err_median"] < 1e-6
    maps = sorted(p.name for p in (out / "maps").iterdir())
    assert len(maps) == N_SHAPES * (N_SHAPES - 1) and maps[0] == "shape_000-shape_001.txt"
    p2p = np.loadtxt(out / "maps" / maps[0], dtype=np.int64)
    assert p2p.min() >= 1 and p2p.max() <= 162 and len(p2p) == 162  # 1-based, one per vertex


def test_zoomout_baseline(dataset, tmp_path):
    cfg = _cfg(["baseline=zoomout", "zoomout.k_init=10", "zoomout.k_end=30", *_data(dataset)])
    out = tmp_path / "out_zo"
    written = _check_outputs(out, run_evaluation(cfg, out), "zoomout")
    assert np.isfinite(written["geo_err_mean"]) and written["geo_err_mean"] >= 0.0
    assert 0.0 <= written["pck_auc"] <= 1.0


def test_method_name_and_diameter_norm(dataset, tmp_path):
    cfg = _cfg(["baseline=gt", "method=oracle", "norm=diameter", *_data(dataset)])
    out = tmp_path / "out_m"
    written = _check_outputs(out, run_evaluation(cfg, out), "oracle")
    assert written["norm"] == "diameter"


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ([], "exactly one of baseline"),
        (["baseline=gt", "ckpt_path=some.ckpt"], "exactly one of baseline"),
        (["baseline=magic"], "unknown baseline 'magic'"),
    ],
)
def test_config_errors(dataset, tmp_path, overrides, match):
    with pytest.raises(ConfigError, match=match):
        run_evaluation(_cfg([*overrides, *_data(dataset)]), tmp_path / "never")
    assert not (tmp_path / "never").exists()


def test_missing_name_missing_gt_and_single_shape(dataset, tmp_path):
    cfg = _cfg(["baseline=gt", "data=generic", f"data.root={dataset.parent}", *SMALL_K])
    with pytest.raises(ConfigError, match="data.name is not set"):
        run_evaluation(cfg, tmp_path / "a")
    (dataset / "corres" / "shape_002.vts").unlink()
    with pytest.raises(ConfigError, match="needs ground truth"):
        run_evaluation(_cfg(["baseline=gt", *_data(dataset)]), tmp_path / "b")
    one = _cfg(["baseline=gt", "data.test_split=[shape_000]", *_data(dataset)])
    with pytest.raises(ConfigError, match="no test pairs"):
        run_evaluation(one, tmp_path / "c")


def test_eval_entry_point_subprocess(dataset, tmp_path):
    run_dir = tmp_path / "hydra_run"
    cmd = [sys.executable, "eval.py", "baseline=gt", "progress=false", *_data(dataset)]
    cmd.append(f"hydra.run.dir={run_dir}")
    env = {**os.environ, "RFMNET_CACHE": str(tmp_path / "cache")}
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["method"] == "gt" and summary["n_pairs"] == N_SHAPES * (N_SHAPES - 1)
    assert summary["geo_err_mean"] < 1e-6
    assert (run_dir / "pairs.csv").is_file() and (run_dir / "pck.png").is_file()


def test_eval_rows_scores_a_seeded_subset_and_says_so(dataset, tmp_path):
    full = run_evaluation(_cfg(["baseline=zoomout", *_data(dataset)]), tmp_path / "all")
    assert full["eval_rows"] == "all" and full["n_rows"] == N_SHAPES * (N_SHAPES - 1) * 162
    for key in ("eval_s", "eval_s_per_pair", "predict_s", "geodesics_s"):
        assert full[key] >= 0, key
    sub = [
        run_evaluation(
            _cfg(["baseline=zoomout", "eval.rows=40", *_data(dataset)]), tmp_path / f"sub{k}"
        )
        for k in range(2)
    ]
    assert sub[0]["eval_rows"] == 40 and sub[0]["eval_rows_seed"] == 0
    assert sub[0]["n_rows"] == N_SHAPES * (N_SHAPES - 1) * 40
    assert sub[0]["geo_err_mean"] == sub[1]["geo_err_mean"]  # the same rows every run
    assert sub[0]["geo_err_mean"] != full["geo_err_mean"]
    assert sub[0]["geo_err_mean"] == pytest.approx(full["geo_err_mean"], rel=0.5)
    other = run_evaluation(
        _cfg(["baseline=zoomout", "eval.rows=40", "eval.rows_seed=1", *_data(dataset)]),
        tmp_path / "seed1",
    )
    assert other["geo_err_mean"] != sub[0]["geo_err_mean"]
    with pytest.raises(ValueError, match="eval.rows=0"):
        run_evaluation(_cfg(["baseline=gt", "eval.rows=0", *_data(dataset)]), tmp_path / "bad")


def test_evaluation_uses_the_mesh_normals_the_model_was_trained_with() -> None:
    from types import SimpleNamespace

    from omegaconf import OmegaConf

    from rfmnet.evaluation import data_for_model, model_mesh_normals

    data = OmegaConf.create({"k": 128, "feature": "hks", "preprocess": {"k": 128}})
    data.preprocess.mesh_normals = "unit"

    def model(preprocess):
        config = {"data": {"preprocess": preprocess}} if preprocess is not None else {}
        return SimpleNamespace(hparams={"config": config}, k=64, feature="hks")

    old = model({"k": 128})  # a checkpoint from before the option: area-weighted normals
    assert model_mesh_normals(old) == "area"
    assert data_for_model(data, old).preprocess.mesh_normals == "area"
    new = model({"k": 128, "mesh_normals": "unit"})
    assert data_for_model(data, new).preprocess.mesh_normals == "unit"
    bare = model(None)  # no stored data config: the data config decides
    assert model_mesh_normals(bare) is None
    assert data_for_model(data, bare).preprocess.mesh_normals == "unit"
    assert data.preprocess.mesh_normals == "unit"  # the caller's config is not modified


def test_marginals_override_the_checkpoints_sinkhorn_and_are_recorded(tiny_ckpt, dataset, tmp_path):
    data = [*_data(dataset), "data.k=16", "data.preprocess.k=16", "n_color_pairs=0"]
    own = run_evaluation(_cfg([f"ckpt_path={tiny_ckpt}", *data]), tmp_path / "own")
    area = run_evaluation(
        _cfg([f"ckpt_path={tiny_ckpt}", "marginals=area", *data]), tmp_path / "area"
    )
    assert own["marginals"] == "uniform" and area["marginals"] == "area"
    assert own["n_pairs"] == area["n_pairs"] == N_SHAPES * (N_SHAPES - 1)
    with pytest.raises(ConfigError, match="unknown Sinkhorn marginals 'vertex'"):
        run_evaluation(_cfg([f"ckpt_path={tiny_ckpt}", "marginals=vertex", *data]), tmp_path / "x")


def test_turned_test_shapes_leave_a_rotation_invariant_model_unchanged(
    tiny_ckpt, dataset, tmp_path
):
    """``data.test_rotate`` turns the shapes every method sees (``rfmnet.data.rotate``); the
    HKS model reads nothing a rotation changes, so its maps stay the same pair by pair."""
    data = [*_data(dataset), "data.k=16", "data.preprocess.k=16", "n_color_pairs=0"]
    runs = {}
    for name, extra in {
        "upright": [],
        "quarter": ["data.test_rotate=90"],
        "any": ["data.test_rotate=random", "data.test_rotate_axis=so3"],
    }.items():
        run_evaluation(
            _cfg([f"ckpt_path={tiny_ckpt}", "save_maps=true", *data, *extra]), tmp_path / name
        )
        runs[name] = {
            p.name: np.loadtxt(p) for p in sorted((tmp_path / name / "maps").glob("*.txt"))
        }
    assert len(runs["upright"]) == N_SHAPES * (N_SHAPES - 1)
    for name in ("quarter", "any"):
        assert runs[name].keys() == runs["upright"].keys()
        for pair, p2p in runs["upright"].items():
            assert np.array_equal(runs[name][pair], p2p), (name, pair)
    with pytest.raises(ConfigError, match="test_rotate"):
        run_evaluation(
            _cfg([f"ckpt_path={tiny_ckpt}", *data, "data.test_rotate=half"]), tmp_path / "x"
        )


def test_the_orientation_search_keeps_a_rotation_invariant_models_maps(
    tiny_ckpt, dataset, tmp_path
):
    """``orient=search`` (``rfmnet.lit.orient``): the HKS model scores every turn alike, so the
    first, no turn, is kept for every pair by the joint search (the default), by the two stages
    (``orient_points=null``) and with ``orient_frame=false``, and the maps are those of the
    plain evaluation."""
    data = [
        *_data(dataset),
        "data.k=16",
        "data.preprocess.k=16",
        "n_color_pairs=0",
        "save_maps=true",
    ]
    run_evaluation(_cfg([f"ckpt_path={tiny_ckpt}", *data]), tmp_path / "plain")
    search = [f"ckpt_path={tiny_ckpt}", *data, "orient=search", "orient_angles=4"]
    summary = run_evaluation(_cfg(search), tmp_path / "search")
    stages = run_evaluation(_cfg([*search, "orient_points=null"]), tmp_path / "stages")
    turn_only = run_evaluation(_cfg([*search, "orient_frame=false"]), tmp_path / "turn")
    n = N_SHAPES * (N_SHAPES - 1)
    both = {"axis": "z", "angles": 4, "frame": True, "chosen": {"0": n}, "chosen_frame": {"0": n}}
    assert summary["orient"] == {**both, "points": 1000}
    assert stages["orient"] == {**both, "points": None}
    assert turn_only["orient"] == {
        "axis": "z",
        "angles": 4,
        "frame": False,
        "points": 1000,
        "chosen": {"0": n},
    }
    assert summary["method"] == "rfmnet+orient"
    for p in sorted((tmp_path / "plain" / "maps").glob("*.txt")):
        for run in ("search", "stages", "turn"):
            assert np.array_equal(np.loadtxt(p), np.loadtxt(tmp_path / run / "maps" / p.name))
    for bad, match in [
        (["orient=best"], "orient=best"),
        (["orient=search", "refine=tta"], "refine=tta"),
        (["orient=search", "orient_points=0"], "orient_points=0"),
    ]:
        with pytest.raises(ConfigError, match=match):
            run_evaluation(_cfg([f"ckpt_path={tiny_ckpt}", *data, *bad]), tmp_path / "x")
    with pytest.raises(ConfigError, match="ckpt_path"):
        run_evaluation(_cfg(["baseline=zoomout", *data, "orient=search"]), tmp_path / "y")
