"""Training on two datasets at once (``data.train_also``): pairs within each, validation from
each, the other set's test split never trained on, and the run names both."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from configs import tiny_train_config
from omegaconf import OmegaConf
from synthdata import write_dataset

from rfmnet.data.combined import ConcatPairs, also_entries
from rfmnet.data.datamodule import ShapePairDataModule
from rfmnet.errors import ConfigError

B_ENTRY = {"name": "B", "train_split": "file", "test_split": "file"}


@pytest.fixture
def two(tmp_path):
    """Two datasets of different resolutions (so a shape's set shows in its vertex count), each
    with 4 training and 2 test shapes."""
    root = tmp_path / "data"
    write_dataset(root, "A", n_shapes=6, subdivisions=2, split=(4, 2), seed=0)
    write_dataset(root, "B", n_shapes=6, subdivisions=3, split=(4, 2), seed=1)
    return root


def _dm(root, **kw) -> ShapePairDataModule:
    args = dict(
        name="A",
        root=str(root),
        train_split="file",
        test_split="file",
        val_split="holdout",
        val_fraction=0.5,
        k=12,
        preprocess={"k": 12},
        n_workers=1,
        progress=False,
        max_val_pairs=None,
        train_also=[B_ENTRY],
    )
    args.update(kw)
    return ShapePairDataModule(**args)


def test_concat_pairs_routes_plain_and_tagged_indices_to_their_part():
    class Part:
        clouds = rotation = None

        def __init__(self, n, tag):
            self.n, self.tag = n, tag

        def __len__(self):
            return self.n

        def __getitem__(self, idx):
            return {"tag": self.tag, "idx": idx}

    cat = ConcatPairs([Part(3, "a"), Part(0, "empty"), Part(2, "b")])
    assert len(cat) == 5
    got = [(cat[i]["tag"], cat[i]["idx"], cat[i]["part"]) for i in range(5)]
    assert got == [("a", 0, 0), ("a", 1, 0), ("a", 2, 0), ("b", 0, 2), ("b", 1, 2)]
    assert cat[(7, 4)] == {"tag": "b", "idx": (7, 1), "part": 2}  # the pass travels along
    with pytest.raises(IndexError):
        cat[5]


def test_pairs_stay_within_each_dataset_and_validate_on_both(two):
    dm = _dm(two)
    dm.setup("fit")
    a, b = dm.split_names(), dm.also[0].split_names()
    assert len(a["train"]) == len(b["train"]) == 2 and len(a["val"]) == len(b["val"]) == 2
    assert set(b["train"] + b["val"]).isdisjoint(b["test"])  # B's test split is never seen
    train = dm.train_pairs()
    assert len(train) == 2 + 2  # the ordered pairs within A's 2 shapes and within B's 2
    n_a, n_b = (len(s.verts) for s in (dm.train_set[0], dm.also[0].train_set[0]))
    assert n_a != n_b
    for idx in range(len(train)):
        item = train[idx]
        part = dm.also[0] if item["part"] else dm
        expected = len(part.train_set[item["index"][0]].verts)
        assert len(item["x"]["verts"]) == len(item["y"]["verts"]) == expected  # never across
    assert sorted(train[i]["part"] for i in range(len(train))) == [0, 0, 1, 1]
    val = dm.val_pairs()
    assert [val[i]["part"] for i in range(len(val))] == [0, 0, 1, 1]
    for idx in range(len(val)):
        item = val[idx]
        source, target = dm.val_pair_sets(item)
        i, j = item["index"]
        assert source[i].name == item["x"]["name"] and target[j].name == item["y"]["name"]
        assert len(source[i].verts) == len(item["x"]["verts"])
        cx, cy = source.pair_corres(i, target, j)
        assert len(cx) == len(cy) > 0
    assert dm.train_name == "A+B"
    record = dm.splits_record()
    assert record["n_train_pairs"] == 4 and len(record["val_pairs"]) == 4
    assert record["train_also"][0]["dataset"] == "B"
    assert record["train_also"][0]["test"] == b["test"]


def test_without_train_also_nothing_changes(two):
    dm = _dm(two, train_also=None)
    dm.setup("fit")
    assert dm.train_name == "A" and not dm.also
    assert type(dm.train_pairs()).__name__ == "PairDataset"
    assert "part" not in dm.val_pairs()[0]
    assert "train_also" not in dm.splits_record()


@pytest.mark.parametrize(
    "entries, match",
    [
        ("B", "use a list of datasets"),
        (["B"], "use a dict with name, train_split and test_split"),
        ([{"name": "B", "train_split": "file"}], r"missing \['test_split'\]"),
        ([{**B_ENTRY, "spilt": "x"}], r"unknown fields \['spilt'\]"),
    ],
)
def test_bad_entries_say_what_an_entry_holds(entries, match):
    with pytest.raises(ConfigError, match=match):
        also_entries(entries)


def test_training_on_the_other_sets_test_shapes_is_an_error(two):
    overlap = {"name": "B", "train_split": "all", "test_split": "file"}
    with pytest.raises(ConfigError, match=r"train_also, dataset B: B: 2 test shapes are in"):
        _dm(two, train_also=[overlap]).split_names()
    (two / "B" / "train.txt").unlink()  # no list files: 'auto' is every shape for both splits
    (two / "B" / "test.txt").unlink()
    unsplit = {"name": "B", "train_split": "auto", "test_split": "auto"}
    with pytest.raises(ConfigError, match=r"train_also B: 6 of its training or validation"):
        _dm(two, train_also=[unsplit]).split_names()
    with pytest.raises(ConfigError, match="twice or as the main dataset"):
        _dm(two, train_also=[{**B_ENTRY, "name": "A"}]).split_names()
    # testing on B while training on B's test shapes: caught through the main test set too
    trains_b_test = {"name": "B", "train_split": "last:2", "test_split": "first:2"}
    with pytest.raises(ConfigError, match="train_also B"):
        _dm(two, test_name="B", test_split="last:2", train_also=[trains_b_test]).split_names()
    with pytest.raises(ConfigError, match="full-shape pairs"):
        _dm(two, pairs="partial", full_name="A")


def test_a_run_on_both_trains_validates_and_names_both(two, tmp_path, caplog):
    from rfmnet.cli.train import run_training
    from rfmnet.report.runs import load_run

    cfg = tiny_train_config(
        two,
        "A",
        "data.train_split=file",
        "data.test_split=file",
        "data.val_split=holdout",
        "data.val_fraction=0.5",
        "data.max_val_pairs=null",
        "trainer.limit_val_batches=4",
        "data.train_also=[{name:B,train_split:file,test_split:file}]",
        "test_after_fit=true",
    )
    run = tmp_path / "run"
    with caplog.at_level("INFO", logger="rfmnet.lit.module"):
        result = run_training(cfg, run)
    # A's 2 validation pairs and B's 2: a validation of A alone would score 2
    assert any("validation at step 2: 4 pairs" in r.getMessage() for r in caplog.records)
    splits = json.loads((run / "splits.json").read_text())
    assert splits["n_train_pairs"] == 4 and splits["train_also"][0]["dataset"] == "B"
    assert result["test"]["train_dataset"] == "A+B"
    assert result["test"]["n_pairs"] == 2  # the run's own test: A's 2 test shapes
    with next(run.glob("csv/**/metrics.csv")).open() as f:
        vals = [float(r["val/geo_err"]) for r in csv.DictReader(f) if r.get("val/geo_err")]
    assert vals and np.isfinite(vals).all()
    (run / ".hydra").mkdir()
    OmegaConf.save(cfg, run / ".hydra" / "config.yaml")  # what Hydra writes beside a run
    report = load_run(run)  # the report names the run as its summaries do
    assert report.train_name == "A+B" and set(report.tests) == {"A+B-on-A"}
    assert result["test"]["setting"] == "A+B-on-A"


def test_a_list_of_validation_names_is_the_main_sets_own(two):
    """``val_split`` as names of A's shapes does not carry over to B (whose shapes those are
    not): B holds out its own, as a rule would."""
    dm = _dm(two, val_split=["shape_002"])
    assert dm.split_names()["val"] == ["shape_002"]
    b = dm.also[0].split_names()
    assert len(b["val"]) == 2 and set(b["val"]) <= {
        "shape_000",
        "shape_001",
        "shape_002",
        "shape_003",
    }
