"""A checkpoint never runs code: every command reads checkpoints through one safe reader
(``rfmnet.lit.checkpoint_io.read_checkpoint``, ``weights_only``), and a bad file is one error
naming it, for ``train.py`` (``ckpt_path=FILE``, ``ckpt_path=last``, ``init_from=``),
``eval.py`` and ``match.py`` alike."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import torch
from configs import generic_config, tiny_train_config
from synthdata import write_dataset

from rfmnet.errors import ConfigError
from rfmnet.lit.checkpoint_io import CheckpointError, UnsafeCheckpointError, read_checkpoint


class _Payload:
    """Unpickling this creates the file ``marker``: the stand-in for any code a pickle runs."""

    def __init__(self, marker: Path):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _poisoned(ckpt: Path, dst: Path, marker: Path) -> Path:
    """A copy of the real checkpoint ``ckpt`` with a payload riding in it."""
    contents = torch.load(ckpt, map_location="cpu", weights_only=True)
    contents["extra"] = _Payload(marker)
    dst.parent.mkdir(parents=True, exist_ok=True)
    torch.save(contents, dst)
    return dst


@pytest.fixture
def data_root(tmp_path):
    root = tmp_path / "data"
    write_dataset(root, "TINY", n_shapes=4, subdivisions=3, split=(3, 1))
    return root


def test_the_reader_refuses_a_payload_without_running_it(tiny_ckpt, tmp_path):
    marker = tmp_path / "ran"
    bad = _poisoned(tiny_ckpt, tmp_path / "bad.ckpt", marker)
    with pytest.raises(UnsafeCheckpointError, match=f"checkpoint {bad} holds objects") as err:
        read_checkpoint(bad)
    assert "\n" not in str(err.value) and not marker.exists()
    assert read_checkpoint(tiny_ckpt)["global_step"] >= 1  # the project's own checkpoints load


@pytest.mark.parametrize("how", ["ckpt_path", "init_from", "last"])
def test_train_refuses_a_payload_before_any_work(tiny_ckpt, data_root, tmp_path, how, monkeypatch):
    from rfmnet.cli.train import run_training

    marker = tmp_path / "ran"
    run = tmp_path / "run"

    def no_data(*a, **k):
        raise AssertionError("data work started before the checkpoint was checked")

    monkeypatch.setattr("rfmnet.cli.train.build_datamodule", no_data)
    if how == "last":
        (run / "checkpoints").mkdir(parents=True)
        shutil.copy(tiny_ckpt, run / "checkpoints" / "a.ckpt")  # readable: no fallback to it
        _poisoned(tiny_ckpt, run / "checkpoints" / "last.ckpt", marker)
        overrides = ["ckpt_path=last"]
    else:
        bad = _poisoned(tiny_ckpt, tmp_path / "bad.ckpt", marker)
        overrides = [f"{how}={bad}"]
    cfg = tiny_train_config(data_root, "TINY", "data.val_split=none", *overrides)
    with pytest.raises(UnsafeCheckpointError, match="holds objects other than tensors"):
        run_training(cfg, run, overrides=overrides)
    assert not marker.exists()


def test_eval_and_match_refuse_a_payload(tiny_ckpt, data_root, tmp_path):
    from rfmnet.cli.evaluate import run_evaluation
    from rfmnet.matching import match_shapes

    marker = tmp_path / "ran"
    bad = _poisoned(tiny_ckpt, tmp_path / "bad.ckpt", marker)
    cfg = generic_config("eval", data_root, "TINY", f"ckpt_path={bad}", "progress=false")
    with pytest.raises(UnsafeCheckpointError, match=f"checkpoint {bad} holds objects"):
        run_evaluation(cfg, tmp_path / "eval")
    shape = data_root / "TINY" / "off" / "shape_000.off"
    with pytest.raises(UnsafeCheckpointError, match=f"checkpoint {bad} holds objects"):
        match_shapes(shape, shape, bad, tmp_path / "match", cache_dir=None)
    assert not marker.exists() and not (tmp_path / "match").exists()


@pytest.mark.parametrize("damage", ["empty", "truncated", "garbage", "folder", "missing"])
def test_eval_and_match_name_a_bad_checkpoint_in_one_line(tiny_ckpt, data_root, tmp_path, damage):
    """Raw ``EOFError`` / ``PytorchStreamReader`` / ``UnpicklingError`` tracebacks were what
    eval.py gave; a folder was said not to exist."""
    from rfmnet.cli.evaluate import run_evaluation
    from rfmnet.matching import match_shapes

    bad = tmp_path / "bad.ckpt"
    if damage == "empty":
        bad.write_bytes(b"")
    elif damage == "truncated":
        bad.write_bytes(tiny_ckpt.read_bytes()[:4000])
    elif damage == "garbage":
        bad.write_bytes(b"\x80\x04garbage" * 100)
    elif damage == "folder":
        bad.mkdir()
    expected = {
        "folder": "is a folder, not a file",
        "missing": "does not exist",
    }.get(damage, "is unreadable")
    cfg = generic_config("eval", data_root, "TINY", f"ckpt_path={bad}", "progress=false")
    shape = data_root / "TINY" / "off" / "shape_000.off"
    for run in (
        lambda: run_evaluation(cfg, tmp_path / "eval"),
        lambda: match_shapes(shape, shape, bad, tmp_path / "m", cache_dir=None),
    ):
        with pytest.raises(CheckpointError, match=f"checkpoint {bad} {expected}") as err:
            run()
        assert "\n" not in str(err.value) and isinstance(err.value, ConfigError)
