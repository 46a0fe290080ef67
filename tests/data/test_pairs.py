"""What the data side puts into a training pair for a loss: FMNet's geodesic rows."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from rfmnet.data.datamodule import ShapePairDataModule
from rfmnet.data.pairs import add_geo_rows
from rfmnet.errors import ConfigError


class _Oracle:
    """Distances on a shape of ``n`` vertices: ``d(s, j) = |s - j|`` (times 2: the file's scale)."""

    scale = 2.0

    def __init__(self, n: int):
        self.n = n

    def rows(self, sources: np.ndarray) -> np.ndarray:
        return 2.0 * np.abs(np.asarray(sources)[:, None] - np.arange(self.n)[None]).astype(float)


class _Targets:
    def __init__(self, n: int):
        self.asked: list[int] = []
        self.n = n

    def oracle(self, j: int) -> _Oracle:
        self.asked.append(j)
        return _Oracle(self.n)


def _pair(cx, cy, n=40):
    return {
        "x": {"corres": torch.tensor(cx)},
        "y": {"corres": torch.tensor(cy), "evecs": torch.zeros(n, 3, dtype=torch.float32)},
        "index": (0, 3),
    }


def test_rows_are_the_valid_ground_truth_rows_on_the_unit_area_shape():
    cx, cy = [0, 5, -1, 7, 9], [4, -1, 2, 30, 1]
    batch = add_geo_rows(_pair(cx, cy), targets := _Targets(40))
    assert targets.asked == [3]  # the pair's target shape
    assert batch["x"]["corres"].tolist() == [0, 7, 9] and batch["y"]["corres"].tolist() == [
        4,
        30,
        1,
    ]
    geo = batch["y"]["geo_rows"]
    assert geo.dtype == torch.float32 and geo.shape == (3, 40)
    np.testing.assert_array_equal(
        geo.numpy(), np.abs(np.array([4, 30, 1])[:, None] - np.arange(40))
    )


def test_more_rows_than_the_cap_give_a_subset_seeded_by_the_step():
    n = 30
    cx, cy = list(range(n)), list(range(n))[::-1]
    a = add_geo_rows(_pair(cx, cy, n), _Targets(n), max_rows=8, seed=5)
    keep = np.sort(np.random.default_rng(5).choice(np.arange(n), 8, replace=False))
    assert a["x"]["corres"].tolist() == keep.tolist()
    assert a["y"]["corres"].tolist() == (n - 1 - keep).tolist()  # the same rows on both sides
    assert a["y"]["geo_rows"].shape == (8, n)
    b = add_geo_rows(_pair(cx, cy, n), _Targets(n), max_rows=8, seed=5)
    c = add_geo_rows(_pair(cx, cy, n), _Targets(n), max_rows=8, seed=6)
    assert torch.equal(a["x"]["corres"], b["x"]["corres"])
    assert not torch.equal(a["x"]["corres"], c["x"]["corres"])


def test_rows_need_ground_truth_and_the_datamodule_provides_only_what_it_knows():
    batch = _pair([0], [0])
    del batch["x"]["corres"]
    with pytest.raises(ConfigError, match="loss=fmnet_sup needs ground truth"):
        add_geo_rows(batch, _Targets(40))
    dm = ShapePairDataModule(name="TINY", root="/nonexistent")
    with pytest.raises(ConfigError, match="cannot provide"):
        dm.add_loss_inputs(_pair([0], [0]), {"normals"})
    assert dm.add_loss_inputs(batch, set()) is batch  # nothing asked, nothing added
