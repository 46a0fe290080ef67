"""Bad inputs and faults of the third reliability round: no silent wrong number, no raw library
traceback, and errors whose advice is right. Each case failed on the code before this round
(the checkpoint cases are in ``test_checkpoint_safety.py``)."""

from __future__ import annotations

import csv
import errno
import logging
import os
from pathlib import Path

import numpy as np
import pytest
import scipy.io
from configs import generic_config, tiny_train_config
from synthdata import write_dataset

from rfmnet.errors import ConfigError, CorrespondenceError, ShapeError, ShapeReadError
from rfmnet.geometry.io import read_shape, write_off

GT = ["baseline=gt", "progress=false", "data.k=20", "data.preprocess.k=20", "data.progress=false"]


@pytest.fixture
def root(tmp_path):
    root = tmp_path / "data"
    write_dataset(root, "TINY", n_shapes=4, subdivisions=2, split=(2, 2))
    return root


def _eval(cfg, out, overrides=None):
    from rfmnet.cli.evaluate import run_evaluation

    return run_evaluation(cfg, out, overrides=overrides)


# ------------------------------------------------------------------ silent wrong results
def test_eval_of_a_checkpoint_caches_where_this_machine_says(root, tmp_path, monkeypatch):
    """The checkpoint stores the training machine's absolute cache folder; evaluating it without
    data= must use this machine's RFMNET_CACHE, not that folder."""
    from hydra import compose, initialize_config_dir

    from rfmnet.cli.train import run_training

    stored = tmp_path / "training_machine_cache"
    cfg = tiny_train_config(
        root, "TINY", "data.val_split=none", f"data.cache_dir={stored}", "test_after_fit=false"
    )
    ckpt = run_training(cfg, tmp_path / "run")["best_ckpt"]
    before = sorted(stored.rglob("*"))
    here = tmp_path / "this_machine_cache"
    monkeypatch.setenv("RFMNET_CACHE", str(here))
    conf = str(Path(__file__).resolve().parents[1] / "conf")
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        cfg = compose("eval", overrides=[f"ckpt_path={ckpt}", "progress=false"])
    summary = _eval(cfg, tmp_path / "out", overrides=[f"ckpt_path={ckpt}"])
    assert summary["n_pairs"] == 2
    assert sorted(stored.rglob("*")) == before  # nothing new in the stored folder
    assert len(list(here.glob("*.npz"))) == 2  # this machine's cache holds the test shapes


def test_norm_must_be_known_before_any_work(root, tmp_path):
    cfg = generic_config("eval", root, "TINY", *GT, "norm=foo")
    with pytest.raises(ConfigError, match="norm='foo': use one of sqrt_area, diameter"):
        _eval(cfg, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_a_model_summary_names_the_data_it_was_trained_on(tiny_ckpt, root, tmp_path):
    cfg = generic_config("eval", root, "TINY", f"ckpt_path={tiny_ckpt}", "progress=false")
    summary = _eval(cfg, tmp_path / "out")
    assert summary["dataset"] == "TINY" and summary["train_dataset"] == "TINY"
    other = write_dataset(tmp_path / "other", "OTHER", n_shapes=3, subdivisions=3)
    cfg = generic_config("eval", other.parent, "OTHER", f"ckpt_path={tiny_ckpt}", "progress=false")
    summary = _eval(cfg, tmp_path / "out2")
    assert summary["dataset"] == "OTHER" and summary["train_dataset"] == "TINY"  # not OTHER
    gt = _eval(generic_config("eval", root, "TINY", *GT), tmp_path / "gt")
    assert gt["train_dataset"] is None  # no training behind the ground truth


def test_test_shapes_in_the_training_split_are_an_error_unless_meant(root, tmp_path):
    from rfmnet.cli.train import run_training

    (root / "TINY" / "train.txt").write_text("shape_000\nshape_001\nshape_002\n")  # 002: test
    cfg = tiny_train_config(root, "TINY", "data.val_split=none", "trainer.max_steps=1")
    with pytest.raises(ConfigError, match=r"1 test shapes are in the training split.*shape_002"):
        run_training(cfg, tmp_path / "run")
    meant = tiny_train_config(
        root, "TINY", "data.val_split=none", "trainer.max_steps=1", "data.test_in_train=true"
    )
    assert run_training(meant, tmp_path / "run2")["best_ckpt"]


@pytest.mark.parametrize(
    "override, match",
    [
        ("trainer.max_steps=0", "trains nothing.*baseline=untrained"),
        ("optim.lr=-0.01", r"optim.lr=-0.01: the learning rate must be a positive number"),
        ("optim.weight_decay=-1", r"optim.weight_decay=-1: must be a number >= 0"),
        ("data.max_test_pairs=-1", r"data.max_test_pairs=-1: use an integer >= 1"),
        ("data.max_train_pairs=0", r"data.max_train_pairs=0: use an integer >= 1"),
    ],
)
def test_bad_numbers_are_config_errors_before_training(root, tmp_path, override, match):
    from rfmnet.cli.train import run_training

    cfg = tiny_train_config(root, "TINY", "data.val_split=none", override)
    with pytest.raises(ConfigError, match=match):
        run_training(cfg, tmp_path / "run")
    assert not list((tmp_path / "run").glob("checkpoints/*"))


def test_a_negative_test_cap_in_eval_is_a_config_error(root, tmp_path):
    cfg = generic_config("eval", root, "TINY", *GT, "data.max_test_pairs=-1")
    with pytest.raises(ConfigError, match="data.max_test_pairs=-1"):
        _eval(cfg, tmp_path / "out")


# ------------------------------------------------------------------ faults while writing
def _enospc(*args, **kwargs):
    raise OSError(errno.ENOSPC, "No space left on device")


def test_a_full_cache_disk_is_a_warning_and_the_match_goes_on(tiny_ckpt, root, tmp_path, caplog):
    from rfmnet.geometry import cache as cache_mod
    from rfmnet.matching import match_shapes

    shape = root / "TINY" / "off" / "shape_000.off"
    with pytest.MonkeyPatch.context() as m, caplog.at_level(logging.WARNING):
        m.setattr(cache_mod, "atomic_write_bytes", _enospc)
        result = match_shapes(shape, shape, tiny_ckpt, tmp_path / "out", cache_dir=tmp_path / "c")
    assert (tmp_path / "out" / "summary.json").is_file() and len(result["p2p"]) > 0
    assert "could not write" in caplog.text and "No space left" in caplog.text


def test_a_full_out_folder_leaves_no_half_set_of_results(tiny_ckpt, root, tmp_path):
    from rfmnet import matching
    from rfmnet.matching import match_shapes

    shape = root / "TINY" / "off" / "shape_000.off"
    real = matching.atomic_write_text

    def full_at_summary(path, text):
        if Path(path).name == "summary.json":
            _enospc()
        real(path, text)

    for out in (tmp_path / "new", tmp_path / "empty"):
        if out.name == "empty":
            out.mkdir()
        with pytest.MonkeyPatch.context() as m:
            m.setattr(matching, "atomic_write_text", full_at_summary)
            with pytest.raises(ConfigError, match="could not write the results.*nothing was left"):
                match_shapes(shape, shape, tiny_ckpt, out, cache_dir=None)
        assert (out.exists() and not any(out.iterdir())) == (out.name == "empty")
        assert out.exists() == (out.name == "empty")


@pytest.fixture
def printable_logs():
    """The CLI's filter on the test's own log handlers too (pytest's capture handlers would
    carry the raw bytes into a report that pytest-xdist cannot send)."""
    from rfmnet.cli.hydra_logging import PrintableRecords

    handlers, flt = list(logging.getLogger().handlers), PrintableRecords()
    for handler in handlers:
        handler.addFilter(flt)
    yield
    for handler in handlers:
        handler.removeFilter(flt)


def test_file_names_that_are_not_utf8_reach_every_output(tiny_ckpt, tmp_path, printable_logs):
    from rfmnet.matching import match_shapes

    folder = write_dataset(tmp_path / "data", "NU", n_shapes=3, subdivisions=2)
    odd = os.fsdecode(b"shape_\xff")
    for ext, sub in ((".off", "off"), (".vts", "corres")):
        os.rename(folder / sub / f"shape_001{ext}", folder / sub / f"{odd}{ext}")
    summary = _eval(generic_config("eval", folder.parent, "NU", *GT), tmp_path / "out")
    assert summary["n_pairs"] == 6
    with open(tmp_path / "out" / "pairs.csv", encoding="utf-8") as fh:
        pairs = [row["pair"] for row in csv.DictReader(fh)]
    assert "shape_000->shape_\\xff" in pairs
    shape = folder / "off" / f"{odd}.off"
    result = match_shapes(shape, shape, tiny_ckpt, tmp_path / "m", cache_dir=None)
    assert (tmp_path / "m" / "transfer.png").is_file() and len(result["p2p"]) == 162


def test_log_records_with_such_names_are_written(tmp_path):
    from rfmnet.cli.hydra_logging import PrintableRecords

    handler = logging.FileHandler(tmp_path / "log.txt", encoding="utf-8")
    handler.addFilter(PrintableRecords())
    logger = logging.getLogger("rfmnet.test_printable")
    logger.addHandler(handler)
    try:
        logger.warning("read %s", os.fsdecode(b"a\xffb.off"))
    finally:
        logger.removeHandler(handler)
        handler.close()
    assert (tmp_path / "log.txt").read_text(encoding="utf-8") == "read a\\xffb.off\n"


# ------------------------------------------------------------------ errors that say the right thing
def test_a_tiny_mesh_in_match_names_the_checkpoints_k(tiny_ckpt, tmp_path):
    from rfmnet.matching import match_shapes

    small = tmp_path / "small.off"
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0], [1, 1, 1]], dtype=float)
    write_off(
        small, v, np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 4], [1, 4, 3], [2, 3, 4]])
    )
    with pytest.raises(ShapeError, match="the checkpoint's model uses k=16") as err:
        match_shapes(small, small, tiny_ckpt, tmp_path / "out", cache_dir=None)
    assert "data.preprocess.k" not in str(err.value) and str(small) in str(err.value)


def test_a_short_vts_is_the_one_named(root, tmp_path):
    from rfmnet.data.shapeset import ShapeSet

    vts = root / "TINY" / "corres" / "shape_003.vts"
    rows = vts.read_text().split()
    vts.write_text("\n".join(rows[:-5]) + "\n")
    with pytest.raises(CorrespondenceError, match=r"most have 162\); mismatched: shape_003 \(157"):
        ShapeSet(root, "TINY", split="last:2", cache_dir=None, n_workers=1, progress=False)


def test_a_dist_mat_in_another_vertex_order_is_called_that(root, tmp_path):
    from rfmnet.data.geodesics.__main__ import main
    from rfmnet.data.shapeset import ShapeSet

    assert main([str(root / "TINY"), "--in-place", "--quiet", "--shapes", "shape_002"]) == 0
    mat = root / "TINY" / "dist" / "shape_002.mat"
    dist = scipy.io.loadmat(mat)["dist"]
    perm = np.random.default_rng(0).permutation(len(dist))
    scipy.io.savemat(mat, {"dist": dist[perm][:, perm]})  # symmetric, zero diagonal, reordered
    ss = ShapeSet(root, "TINY", split="last:2", cache_dir=None, n_workers=1, progress=False)
    with pytest.raises(ShapeReadError, match="another vertex order") as err:
        ss.oracle(0)
    assert "times those computed" not in str(err.value)


def test_a_folder_given_as_a_shape_is_called_a_folder(tmp_path):
    with pytest.raises(ShapeReadError, match="is a folder, not a file"):
        read_shape(tmp_path)


@pytest.mark.parametrize(
    "argv, match",
    [
        (
            ["data.root=/my", "data"],
            r"""the shell split 'data.root=/my data'.*'data.root="/my data"'""",
        ),
        (["data.root=/données"], r"""unquoted.*'data.root="/données"'"""),
    ],
)
def test_unquoted_values_get_the_quoting_that_works(argv, match):
    from rfmnet.cli.argv import check_override_syntax

    with pytest.raises(ConfigError, match=match):
        check_override_syntax(["baseline=gt", *argv], "eval.py")


def test_valid_command_lines_pass_the_syntax_check():
    from rfmnet.cli.argv import check_override_syntax

    for argv in (
        ["-m", "experiment=table1_faust,table1_scape", "seed=0,1,2"],
        ["--cfg", "job", "data=faust_r", 'data.root="/my data"', "data.root='/données'"],
        ["+tta.loss={w_orth: 1.0}", "~logger", "hydra.run.dir=RUN", "ckpt_path=last"],
    ):
        check_override_syntax(argv, "train.py")


# ------------------------------------------------------------------ resume of any group choice
GROUP_CHOICES = [
    ("fmap", "ot"),
    ("fmap", "lstsq"),
    ("backbone", "resmlp"),
    ("loss", "fmap_sup"),
    ("optim", "sgd"),
    ("logger", "tensorboard"),
    ("trainer", "gpu"),
]


@pytest.mark.parametrize("group, choice", GROUP_CHOICES)
def test_a_resume_keeps_the_runs_group_choice(root, group, choice):
    """The resume composes the defaults (fmap=wavelet, ...); keys of the default choice that
    the run's choice lacks must not be merged into the run's config."""
    from omegaconf import OmegaConf

    from rfmnet.cli.checkpoints import _flatten, resumed_config

    run = tiny_train_config(root, "TINY", f"{group}={choice}")
    resume = tiny_train_config(root, "TINY", "ckpt_path=last")
    stored = OmegaConf.to_container(run, resolve=True)
    composed = OmegaConf.to_container(resume, resolve=True)
    out = resumed_config(composed, stored, ["ckpt_path=last"], 0)
    theirs = {k: v for k, v in _flatten(out).items() if k != "ckpt_path"}
    ours = {k: v for k, v in _flatten(stored).items() if k != "ckpt_path"}
    assert theirs == ours


def test_a_resume_of_an_ot_run_continues_it(root, tmp_path):
    """The reported case, end to end: fmap=ot k=16, killed after a checkpoint, resumed."""
    from rfmnet.cli.train import run_training

    run = tmp_path / "run"
    first = ["fmap=ot", "data.val_split=none", "callbacks.periodic.every_n_train_steps=1"]
    run_training(tiny_train_config(root, "TINY", *first, "trainer.max_steps=2"), run)
    cli = ["ckpt_path=last", "trainer.max_steps=3"]
    result = run_training(tiny_train_config(root, "TINY", *cli), run, overrides=cli)
    assert Path(result["best_ckpt"]).is_file()
    from rfmnet.lit.checkpoint_io import read_checkpoint

    ckpt = read_checkpoint(run / "checkpoints" / "last.ckpt")
    assert ckpt["global_step"] == 3 and ckpt["hyper_parameters"]["config"]["fmap"]["name"] == "ot"
