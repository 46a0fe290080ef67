"""A resume is the same run: its config, its order, its log, its newest state; bad checkpoints
are caught before any data work; three disjoint splits and ``splits.json``."""

from __future__ import annotations

import csv
import json
import logging
from pathlib import Path

import pytest
import torch
from configs import tiny_train_config
from hydra import compose, initialize_config_dir
from synthdata import write_dataset

from rfmnet.errors import ConfigError

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def cfg_of(root: Path, *overrides: str):
    return tiny_train_config(
        root,
        "TINY",
        "callbacks.periodic.every_n_train_steps=1",
        "trainer.max_epochs=1000",
        "trainer.val_check_interval=2",
        *overrides,
    )


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    write_dataset(root, "TINY", n_shapes=7, split=(3, 2, 2))
    return root


def _train(root, run, *overrides, cli: list[str] | None = None):
    from rfmnet.cli.train import run_training

    return run_training(cfg_of(root, *overrides), run, overrides=cli)


def _files(run: Path) -> dict[Path, bytes]:
    return {p: p.read_bytes() for p in run.rglob("*") if p.is_file()}


def _rows(run: Path) -> list[dict]:
    with open(run / "csv" / "metrics.csv") as fh:
        return list(csv.DictReader(fh))


def test_resume_continues_the_run_bit_for_bit_and_appends_to_its_log(root, tmp_path):
    """A run stopped at step 5 and resumed to 8 (with validation every 2 steps and an epoch
    boundary at 6 on the way) logs exactly the rows of a run of 8 steps."""
    _train(root, tmp_path / "a", "trainer.max_steps=8")
    _train(root, tmp_path / "b", "trainer.max_steps=5")
    first_rows = _rows(tmp_path / "b")
    cli = ["trainer.max_steps=8", "ckpt_path=last"]
    _train(root, tmp_path / "b", *cli, cli=cli)
    a, b = _rows(tmp_path / "a"), _rows(tmp_path / "b")
    keys = ("step", "train/loss", "val/geo_err")
    assert [[r.get(k) for k in keys] for r in a] == [[r.get(k) for k in keys] for r in b]
    assert sum(1 for r in b if r.get("val/geo_err")) == 4
    assert b[: len(first_rows)] == first_rows  # the rows logged before the resume are kept
    last = torch.load(tmp_path / "b" / "checkpoints" / "last.ckpt", weights_only=False)
    assert last["global_step"] == 8


def test_a_resume_continues_the_learning_rate_schedule(root, tmp_path):
    """A cosine run of 6 steps stopped at 3 and resumed logs the rates and losses of the run
    that was never stopped (the schedule's length fixed by ``optim.schedule_steps``)."""
    sched = ("optim.schedule=cosine", "optim.schedule_steps=6")
    _train(root, tmp_path / "a", "trainer.max_steps=6", *sched)
    _train(root, tmp_path / "b", "trainer.max_steps=3", *sched)
    cli = ["trainer.max_steps=6", "ckpt_path=last"]
    _train(root, tmp_path / "b", *sched, *cli, cli=cli)
    keys = ("step", "train/loss", "lr-Adam")
    a = [[r.get(k) for k in keys] for r in _rows(tmp_path / "a")]
    b = [[r.get(k) for k in keys] for r in _rows(tmp_path / "b")]
    assert a == b
    rates = [float(r[2]) for r in a if r[2]]
    assert rates[0] == pytest.approx(1e-3) and rates[-1] < 0.5e-3  # it decays


def test_resume_restores_the_runs_config_and_refuses_changes(root, tmp_path):
    run = tmp_path / "run"
    _train(root, run, "trainer.max_steps=2", "optim.lr=0.0005", "k=12")
    before = _files(run)
    # a composed default (lr 1e-3, k 16) is not a change: the run's own values continue
    cli = ["trainer.max_steps=3", "ckpt_path=last"]
    _train(root, run, *cli, cli=cli)
    last = torch.load(run / "checkpoints" / "last.ckpt", weights_only=False)
    assert last["global_step"] == 3
    config = last["hyper_parameters"]["config"]
    assert config["optim"]["lr"] == 0.0005 and config["k"] == 12
    before = _files(run)
    for bad, key in [
        (["fmap=ot"], "fmap.name: the run has 'wavelet', this command 'ot'"),
        (["k=64"], "k: the run has 12"),
        (["trainer.max_steps=2"], "at step 3"),
    ]:
        cli = [*bad, "ckpt_path=last"]
        with pytest.raises(ConfigError, match=key):
            _train(root, run, *cli, cli=cli)
        assert _files(run) == before  # a failed resume changes no file of the run


def test_corrupt_last_checkpoint_falls_back_before_any_data_work(
    root, tmp_path, monkeypatch, caplog
):
    from rfmnet.cli.checkpoints import find_checkpoint

    run = tmp_path / "run"
    _train(root, run, "trainer.max_steps=4")
    ckpts = run / "checkpoints"
    best = next(p for p in ckpts.glob("*.ckpt") if p.name != "last.ckpt")
    last = ckpts / "last.ckpt"
    last.write_bytes(last.read_bytes()[:1000])  # truncated

    def no_data(*a, **k):
        raise AssertionError("data work started before the checkpoint was checked")

    monkeypatch.setattr("rfmnet.cli.train.build_datamodule", no_data)
    with caplog.at_level(logging.WARNING, logger="rfmnet"):
        path, ckpt = find_checkpoint("last", run)
    assert path == best and "unreadable" in caplog.text and str(best) in caplog.text
    with pytest.raises(ConfigError, match=f"checkpoint {best} is unreadable"):
        best.write_bytes(b"garbage")
        _train(root, run, "trainer.max_steps=9", f"ckpt_path={best}")
    with pytest.raises(ConfigError, match="no other readable checkpoint"):
        _train(root, run, "trainer.max_steps=9", "ckpt_path=last")


def test_last_checkpoint_stays_the_newest_when_the_interval_changes(root, tmp_path):
    run = tmp_path / "run"
    _train(root, run, "trainer.max_steps=3")
    cli = ["trainer.max_steps=7", "callbacks.periodic.every_n_train_steps=5", "ckpt_path=last"]
    _train(root, run, *cli, cli=cli)
    names = sorted(p.name for p in (run / "checkpoints").glob("last*.ckpt"))
    assert names == ["last.ckpt"]
    assert torch.load(run / "checkpoints" / "last.ckpt", weights_only=False)["global_step"] == 7


def test_resume_argv_runs_in_the_checkpoints_run_dir_and_keeps_its_hydra_files(tmp_path):
    from rfmnet.cli.train import resume_argv

    (tmp_path / "run" / ".hydra").mkdir(parents=True)
    ckpt = tmp_path / "run" / "checkpoints" / "last.ckpt"
    argv = resume_argv(["train.py", f"ckpt_path={ckpt}"])
    assert f"hydra.run.dir={tmp_path / 'run'}" in argv
    assert any(a.startswith("hydra.output_subdir=.hydra/resume-") for a in argv)
    assert resume_argv(["train.py", "k=3"]) == ["train.py", "k=3"]


def test_splits_are_disjoint_and_written_to_the_run(root, tmp_path):
    run = tmp_path / "run"
    _train(root, run, "trainer.max_steps=2")
    record = json.loads((run / "splits.json").read_text())
    train, val, test = (set(record[k]) for k in ("train", "val", "test"))
    assert val == {"shape_005", "shape_006"} and test == {"shape_003", "shape_004"}
    assert not (train & val or train & test or val & test)
    assert {n for pair in record["val_pairs"] for n in pair} <= val
    assert len(record["val_pairs"]) == 1 and record["n_train_pairs"] == 6  # debug: 1 val pair
    assert sorted(map(tuple, record["test_pairs"])) == [
        ("shape_003", "shape_004"),
        ("shape_004", "shape_003"),
    ]


def test_holdout_none_and_explicit_validation_splits(tmp_path, caplog):
    from rfmnet.data.datamodule import ShapePairDataModule

    write_dataset(tmp_path, "D", n_shapes=12, split=(10, 2))
    dm = ShapePairDataModule("D", root=str(tmp_path), seed=3)
    s = dm.split_names()  # no val.txt: a seeded 10 % of the training shapes, held out
    assert len(s["val"]) == 2 and not set(s["val"]) & set(s["train"]) and len(s["train"]) == 8
    assert ShapePairDataModule("D", root=str(tmp_path), seed=3).split_names() == s
    assert ShapePairDataModule("D", root=str(tmp_path), seed=4).split_names()["val"] != s["val"]
    none = ShapePairDataModule("D", root=str(tmp_path), val_split="none").split_names()
    assert none["val"] == [] and len(none["train"]) == 10
    with pytest.raises(ConfigError, match="validation shapes are test shapes"):
        ShapePairDataModule("D", root=str(tmp_path), val_split=["shape_011"]).split_names()
    write_dataset(tmp_path, "NOSPLIT", n_shapes=4)
    with caplog.at_level(logging.WARNING, logger="rfmnet"):
        s = ShapePairDataModule("NOSPLIT", root=str(tmp_path)).split_names()
    assert "the training and test splits are the same" in caplog.text
    assert s["val"] == []  # every shape is a test shape: nothing may be held out


def test_eval_of_a_checkpoint_without_data_uses_the_checkpoints_data(root, tmp_path):
    from rfmnet.cli.evaluate import run_evaluation

    result = _train(root, tmp_path / "run", "trainer.max_steps=2")
    ckpt = result["best_ckpt"]
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("eval", overrides=[f"ckpt_path={ckpt}", "progress=false"])
    assert cfg.data.name == "HUMANS"  # what the defaults alone would evaluate (and generate)
    summary = run_evaluation(
        cfg, tmp_path / "eval", overrides=[f"ckpt_path={ckpt}", "data.max_test_pairs=1"]
    )
    assert summary["dataset"] == "TINY" and summary["n_pairs"] == 1


def test_a_safe_override_reaches_the_keys_that_interpolate_it():
    """``paths.cache_dir=X`` on a resume also moves ``data.cache_dir: ${paths.cache_dir}``;
    a key interpolating an unsafe one (``data.root: ${paths.data_dir}``) is refused with it."""
    from rfmnet.cli.checkpoints import resumed_config

    stored = {"paths": {"cache_dir": "a", "data_dir": "d"}, "data": {"cache_dir": "a", "root": "d"}}
    composed = {
        "paths": {"cache_dir": "b", "data_dir": "e"},
        "data": {"cache_dir": "b", "root": "e"},
    }
    raw = {
        "paths": {"cache_dir": "b", "data_dir": "e"},
        "data": {"cache_dir": "${paths.cache_dir}", "root": "${paths.data_dir}"},
    }
    out = resumed_config(composed, stored, ["paths.cache_dir=b"], 0, unresolved=raw)
    assert out["data"]["cache_dir"] == "b" and out["data"]["root"] == "d"
    with pytest.raises(ConfigError, match="data.root: the run has 'd'"):
        resumed_config(composed, stored, ["paths.data_dir=e"], 0, unresolved=raw)
