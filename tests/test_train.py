"""End-to-end: the train / eval entry points on tiny data (composed with Hydra's compose API)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from configs import tiny_train_config
from hydra import compose, initialize_config_dir
from synthdata import write_dataset, write_partial_datasets

from rfmnet.errors import ConfigError

CONF = str(Path(__file__).resolve().parents[1] / "conf")
REPO = Path(__file__).resolve().parents[1]


def train_cfg(root: Path, name: str = "TINY", *overrides: str):
    return tiny_train_config(root, name, *overrides)


def eval_cfg(*overrides: str):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose("eval", overrides=["progress=false", "data.progress=false", *overrides])


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    write_dataset(root, "TINY", n_shapes=6, split=(2, 2, 2))  # train, test, val
    write_dataset(root, "TINY_cloud", n_shapes=3, cloud=True, seed=5)
    return root


@pytest.fixture(scope="module")
def trained(tiny_root, tmp_path_factory):
    """One default (diffusionnet + wavelet + unsup) training run."""
    from rfmnet.cli.train import run_training

    run = tmp_path_factory.mktemp("run")
    cfg = train_cfg(tiny_root, "TINY", "test_after_fit=true")
    result = run_training(cfg, run)
    return run, result


def test_default_training_run_writes_checkpoint_logs_and_test_summary(trained):
    run, result = trained
    assert Path(result["best_ckpt"]).exists()
    metrics = (run / "csv" / "metrics.csv").read_text().splitlines()
    header = metrics[0].split(",")
    assert "train/loss" in header and "val/geo_err" in header
    losses = [r.split(",")[header.index("train/loss")] for r in metrics[1:]]
    assert any(v not in ("", "nan") for v in losses)
    summary = json.loads((run / "test" / "summary.json").read_text())
    assert summary["n_pairs"] == 2 and summary["method"] == "diffusionnet-wavelet-unsup"
    assert 0 <= summary["geo_err_mean"] < 100


def test_checkpoint_evaluates_on_unseen_mesh_and_cloud_data_with_only_data_overrides(
    trained, tiny_root, tmp_path
):
    from rfmnet.cli.evaluate import run_evaluation

    ckpt = trained[1]["best_ckpt"]
    for name in ("TINY", "TINY_cloud"):
        cfg = eval_cfg(
            f"ckpt_path={ckpt}", "data=generic", f"data.root={tiny_root}", f"data.name={name}"
        )
        out = tmp_path / name
        summary = run_evaluation(cfg, out)
        assert summary["dataset"] == name and summary["n_pairs"] >= 2
        assert np.isfinite(summary["geo_err_mean"])
        assert list((out / "color_transfer").glob("*.png"))


def test_predictor_reuses_per_shape_features_with_the_same_maps(trained, tiny_root):
    from rfmnet.cli.builders import build_datamodule
    from rfmnet.data.pairs import shape_tensors
    from rfmnet.lit.predict import checkpoint_predictor, load_model

    _, result = trained
    model = load_model(result["best_ckpt"])
    dm = build_datamodule(train_cfg(tiny_root, "TINY").data)
    dm.setup("test")
    ts = dm.test_set
    predict = checkpoint_predictor(None, dm, ts, ts, model=model)
    for i, j in [(0, 1), (1, 0)]:
        x, y = (shape_tensors(ts[n], dm.k, model.feature) for n in (i, j))
        fresh = model.predict_p2p({"x": x, "y": y, "index": (i, j)})  # features from scratch
        assert np.array_equal(predict(i, j), fresh)


def test_untrained_baseline_is_the_training_runs_initialization(trained, tiny_root, tmp_path):
    import lightning as L

    from rfmnet.cli.evaluate import run_evaluation
    from rfmnet.cli.train import build_model
    from rfmnet.lit.predict import load_model, untrained_like

    ckpt = trained[1]["best_ckpt"]
    cfg = train_cfg(tiny_root, "TINY")
    L.seed_everything(cfg.seed)
    start = build_model(cfg).state_dict()  # what run_training built before its first step
    trained_model = load_model(ckpt)
    fresh = untrained_like(trained_model, seed=cfg.seed).state_dict()
    assert start.keys() == fresh.keys()
    assert all(torch.equal(start[k], fresh[k]) for k in start)
    # the checkpoint's weights moved away from that start (so the baseline is not the model)
    assert any(not torch.equal(trained_model.state_dict()[k], fresh[k]) for k in fresh)

    data = ["data=generic", f"data.root={tiny_root}", "data.name=TINY"]
    summary = run_evaluation(eval_cfg("baseline=untrained", f"ckpt_path={ckpt}", *data), tmp_path)
    assert summary["method"] == "untrained" and np.isfinite(summary["geo_err_mean"])
    with pytest.raises(ConfigError, match="pass ckpt_path=PATH too"):
        run_evaluation(eval_cfg("baseline=untrained", *data), tmp_path / "never")
    assert not (tmp_path / "never").exists()


def test_an_eager_checkpoint_resumes_with_the_deferred_check(trained, tiny_root, tmp_path):
    """A CPU (eager) run resumed where the check is deferred (as on a GPU): the restored Adam
    state carries non-fused flags, and the deferred step still gets the fused kernel."""
    from rfmnet.cli.train import run_training

    ckpt = trained[1]["best_ckpt"]
    cfg = train_cfg(
        tiny_root,
        "TINY",
        "trainer.max_steps=4",
        "test_after_fit=false",
        "nonfinite_check=deferred",
        f"ckpt_path={ckpt}",
    )
    result = run_training(cfg, tmp_path / "run")
    state = torch.load(result["best_ckpt"], map_location="cpu", weights_only=False)
    assert state["global_step"] == 4
    groups = state["optimizer_states"][0]["param_groups"]
    assert all(g["fused"] and not g["foreach"] for g in groups)


def test_checkpoint_stores_the_resolved_config(trained):
    ckpt = torch.load(trained[1]["best_ckpt"], map_location="cpu", weights_only=False)
    hp = ckpt["hyper_parameters"]
    assert hp["k"] == 16 and hp["fmap"]["name"] == "wavelet"
    assert hp["config"]["data"]["name"] == "TINY"


@pytest.mark.parametrize(
    "overrides",
    [
        ("fmap=lstsq", "loss=fmap_sup"),
        ("fmap=ot",),
        ("fmap=wavelet", "loss=fmap_sup"),
        ("fmap=ot", "loss=fmnet_sup"),
        ("fmap=lstsq", "loss=fmnet_sup"),
        ("fmap=wavelet", "loss.w_orth=1", "loss.w_bij=1", "loss.w_lap=1", "loss.w_desc=1"),
        ("backbone.input_features=wks",),
        ("backbone=resmlp", "fmap=ot"),
        ("refine=zoomout",),
        ("refine=mwp",),
    ],
)
def test_every_combination_trains_and_evaluates(tiny_root, tmp_path, overrides):
    from rfmnet.cli.train import run_training

    cfg = train_cfg(tiny_root, "TINY", "test_after_fit=true", *overrides)
    result = run_training(cfg, tmp_path / "run")
    assert np.isfinite(result["test"]["geo_err_mean"])


def test_bad_configuration_fails_before_preprocessing(tiny_root, tmp_path, monkeypatch):
    from rfmnet.cli.train import run_training

    def boom(*a, **k):
        raise AssertionError("preprocessing started before the config was checked")

    monkeypatch.setattr("rfmnet.data.shapeset.preprocess_files", boom)
    for bad, msg in [
        (("backbone.name=pointnet",), "unknown backbone"),
        (("fmap.name=sinkhorn3",), "unknown fmap"),
        (("loss.name=chamfer",), "unknown loss"),
        (("nonfinite_policy=ignore",), "nonfinite_policy"),
        (("fmap=lstsq", "loss=unsup"), "soft map P"),
        (("fmap=lstsq", "loss=fmap_sup", "backbone.out_channels=8"), "out_channels=8 < k=16"),
        (("data.pairs=partial",), "partial pairs"),
        (("data.feature=wks",), "data.feature=wks"),
    ]:
        with pytest.raises(ConfigError, match=msg):
            run_training(train_cfg(tiny_root, "TINY", *bad), tmp_path / "run")


@pytest.mark.parametrize("check", ["eager", "deferred"])
def test_nonfinite_loss_skips_the_step_and_leaves_weights_untouched(tiny_root, tmp_path, check):
    """Every step's loss is NaN: the steps are skipped with the weights untouched, and the run
    stops after ``max_skips_in_a_row`` of them (skipped steps never reach ``max_steps``)."""
    from rfmnet.cli.train import build_model, run_training
    from rfmnet.lit.module import NonFiniteError

    cfg = train_cfg(
        tiny_root,
        "TINY",
        "trainer.max_steps=5",
        "test_after_fit=false",
        f"nonfinite_check={check}",
        "max_skips_in_a_row=3",
    )
    model = build_model(cfg)
    # diffusion times start at 0 and are clamped to >= 1e-8 by the forward pass itself
    before = [
        p.detach().clone().clamp_min(1e-8) if "diffusion_time" in n else p.detach().clone()
        for n, p in model.named_parameters()
    ]
    real = model.loss_fn.forward

    def poisoned(out, spec_x, spec_y, batch=None, **kw):
        loss, parts = real(out, spec_x, spec_y, batch, **kw)
        return loss * float("nan"), parts

    model.loss_fn.forward = poisoned
    import rfmnet.cli.train as tc

    orig = tc.build_model
    tc.build_model = lambda c: model
    try:
        with pytest.raises(NonFiniteError, match="3 non-finite steps in a row"):
            run_training(cfg, tmp_path / "run")
        assert model.n_skipped == 3
        for a, b in zip(before, model.parameters(), strict=True):
            assert torch.equal(a, b.detach())
        with pytest.raises(NonFiniteError, match="shape_00.*nonfinite_policy=raise"):
            model.nonfinite_policy = "raise"
            run_training(cfg, tmp_path / "run2")
    finally:
        tc.build_model = orig


@pytest.mark.parametrize("check", ["eager", "deferred"])
def test_a_degenerate_pair_is_skipped_by_name_and_training_goes_on(tmp_path, caplog, check):
    """A shape whose descriptors overflow float32 in the network (a corrupt or absurdly scaled
    input) gives a non-finite loss on every pair it is in; those steps are skipped and logged with
    the pair's names, the others train, and the weights stay finite. The deferred check (the GPU
    default) skips on the device and names the pair one step later; its skipped steps count."""
    import rfmnet.data.pairs as pairs_mod
    from rfmnet.cli.train import build_model, run_training
    from rfmnet.runtime import denormals_flushed

    real = pairs_mod.shape_tensors

    def degenerate(shape, k, feature="hks"):
        out = real(shape, k, feature)
        if shape.name == "shape_001":
            out["feat"] = out["feat"] * 1e38
        return out

    root = tmp_path / "data"
    write_dataset(root, "DEGEN", n_shapes=4, split=(3, 1))  # 6 training pairs, 4 with shape_001
    cfg = train_cfg(
        root, "DEGEN", "trainer.max_steps=6", "test_after_fit=false", f"nonfinite_check={check}"
    )
    model = build_model(cfg)
    import rfmnet.cli.train as tc

    orig, tc.build_model = tc.build_model, lambda c: model
    pairs_mod.shape_tensors = degenerate
    threads = torch.get_num_threads()
    try:
        with caplog.at_level("WARNING"):
            run_training(cfg, tmp_path / "run")
    finally:
        tc.build_model, pairs_mod.shape_tensors = orig, real
    skipped = [r.getMessage() for r in caplog.records if "step skipped" in r.getMessage()]
    assert model.n_skipped == len(skipped) >= 1
    assert all("shape_001" in m for m in skipped)
    adam = model.trainer.optimizers[0]
    adam_steps = {int(s["step"]) for s in adam.state.values()}
    if check == "eager":  # skipped steps do not count: 6 healthy ones, 2 per epoch of 6 pairs
        assert model.global_step == 6 and adam_steps == {6}
        assert 8 <= model.n_skipped <= 12
    else:  # skipped on the device; they count toward max_steps: one epoch
        assert adam.defaults["fused"]
        assert model.global_step == 6 and model.n_skipped == 4
        assert adam_steps == {2}  # Adam's own step count saw only the healthy pairs
    assert all(torch.isfinite(p).all() for p in model.parameters())
    # the run's torch settings (one thread, denormals flushed) do not outlive it
    assert torch.get_num_threads() == threads and not denormals_flushed()


def test_partial_shapes_train_with_shot_resmlp_and_gt_evaluates_to_zero(tmp_path):
    from rfmnet.cli.evaluate import run_evaluation
    from rfmnet.cli.train import run_training

    root = tmp_path / "data"
    write_partial_datasets(root, "PFULL", {"PCUTS": "cuts"})
    common = [
        "data.full_name=PFULL",
        "data.pairs=partial",
        "data.preprocess.components=keep",
        "backbone=resmlp",
        "fmap=ot",
    ]
    cfg = train_cfg(root, "PCUTS", "test_after_fit=true", *common)
    result = run_training(cfg, tmp_path / "run")
    assert result["test"]["n_pairs"] == 2  # debug=tiny caps the test pairs
    ecfg = eval_cfg(
        "baseline=gt",
        "data=generic",
        f"data.root={root}",
        "data.name=PCUTS",
        "data.full_name=PFULL",
        "data.pairs=partial",
        "data.k=16",
        "data.preprocess.k=16",
    )
    summary = run_evaluation(ecfg, tmp_path / "gt")
    assert summary["geo_err_mean"] < 1e-6


def test_train_entry_point_and_ddp_with_two_cpu_processes(tiny_root, tmp_path):
    run = tmp_path / "ddp"
    cmd = [
        sys.executable,
        "train.py",
        "data=generic",
        f"data.root={tiny_root}",
        "data.name=TINY",
        "debug=tiny",
        "trainer=ddp",
        "trainer.accelerator=cpu",
        "trainer.devices=2",
        "trainer.max_steps=2",
        f"hydra.run.dir={run}",
    ]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert (run / "checkpoints" / "last.ckpt").exists()
    assert (run / "train_ddp_process_1.log").exists()  # the second rank really ran


def test_gpu_trainer_reads_values_every_25_steps_not_every_step(tiny_root):
    # On a GPU every read of the logged loss waits for the device: trainer=gpu logs and
    # refreshes the progress bar every 25 steps; the CPU default keeps every step.
    from lightning.pytorch.callbacks import TQDMProgressBar

    from rfmnet.cli.train import _progress_bar

    bar_on = "trainer.enable_progress_bar=true"  # debug=tiny turns it off
    gpu = train_cfg(tiny_root, "TINY", "trainer=gpu", bar_on).trainer
    cpu = train_cfg(tiny_root, "TINY", bar_on).trainer
    assert gpu.log_every_n_steps == 25
    (bar,) = _progress_bar(gpu, [])
    assert isinstance(bar, TQDMProgressBar) and bar.refresh_rate == 25
    assert _progress_bar(cpu, [])[0].refresh_rate == cpu.log_every_n_steps
    assert _progress_bar(cpu, [bar]) == []  # the run's own bar is kept
    quiet = train_cfg(tiny_root, "TINY").trainer
    assert _progress_bar(quiet, []) == []


def test_init_from_starts_a_new_run_from_a_checkpoints_weights(trained, tiny_root, tmp_path):
    """Fine-tuning: the weights come from the checkpoint, the run (steps, optimizer, config) is
    new; another architecture, or a resume as well, is an error before any data work."""
    from rfmnet.cli.checkpoints import CheckpointError
    from rfmnet.cli.train import build_model, run_training
    from rfmnet.lit.predict import load_model

    src = Path(trained[1]["best_ckpt"])
    cfg = train_cfg(tiny_root, "TINY", f"init_from={src}", "trainer.max_steps=1")
    result = run_training(cfg, tmp_path / "ft")
    ckpt = torch.load(result["best_ckpt"], map_location="cpu", weights_only=False)
    assert ckpt["global_step"] == 1  # a new run: one step, not the source's count plus one
    # after one step from the source's weights the network is close to them, unlike a fresh init
    base = load_model(src).state_dict()
    fresh = build_model(train_cfg(tiny_root, "TINY", "seed=5")).state_dict()
    tuned = ckpt["state_dict"]

    def dist(a, b):
        return sum(float((a[k].float() - b[k].float()).norm()) for k in base)

    assert dist(tuned, base) < 0.2 * dist(fresh, base)
    with pytest.raises(CheckpointError, match="do not fit"):
        run_training(
            train_cfg(tiny_root, "TINY", f"init_from={src}", "backbone.width=8"), tmp_path / "x"
        )
    assert not (tmp_path / "x").exists()
