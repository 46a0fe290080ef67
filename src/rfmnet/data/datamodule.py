"""``ShapePairDataModule``: train / val / test pair loaders over ``ShapeSet``s.

Configured from ``conf/data/*.yaml`` (every key is a constructor argument) but usable from plain
Python::

    dm = ShapePairDataModule(root="data", name="FAUST_r", train_split="first:80",
                             test_split="last:20")
    dm.setup("fit")
"""

from __future__ import annotations

import logging
import random
from pathlib import Path

import lightning as L
from torch.utils.data import DataLoader

from rfmnet.data.layout import default_data_root
from rfmnet.data.pairs import PairDataset
from rfmnet.data.shapeset import ShapeSet
from rfmnet.data.splits import make_pairs
from rfmnet.errors import ConfigError
from rfmnet.geometry.preprocess import PreprocessConfig

log = logging.getLogger(__name__)


class ShapePairDataModule(L.LightningDataModule):
    """Pairs of preprocessed shapes for training and evaluation.

    Args:
        name: dataset folder name (training set, and test set unless ``test_name`` is given).
        root: data root (default ``$RFMNET_DATA`` or ``./data``).
        train_split: split spec of the training shapes (see ``rfmnet.data.splits``).
        test_split: split spec of the test shapes.
        test_name: test on another dataset (cross-dataset generalization, e.g. F on S).
        test_root: its data root (default ``root``).
        full_name: partial datasets: folder of the full shapes each partial shape maps to.
        full_split: split spec of those full shapes.
        pairs: ``all`` | ``category`` | ``partial``.
        include_self: add self-pairs to the training set.
        feature: backbone input descriptor (``hks``, ``wks``, ``xyz``, ``shot``).
        k: eigenpairs used by the model (``preprocess.k`` may be larger).
        preprocess: ``PreprocessConfig`` fields.
        geodesic_method: ``heat`` | ``exact`` (when ``dist/*.mat`` is absent).
        cache_dir: operator cache (``default``: ``$RFMNET_CACHE`` or ``~/.cache/rfmnet``).
        n_workers: preprocessing processes (default all cores).
        num_workers: DataLoader workers.
        max_val_pairs: validation uses this many test pairs (seeded sample).
        max_test_pairs: cap on the test pairs (seeded sample), ``None`` for all.
        max_train_pairs: cap on the training pairs (seeded sample), ``None`` for all.
        seed: sampling seed.
        progress: progress bars.
    """

    def __init__(
        self,
        name: str,
        root: str | None = None,
        train_split: str | list[str] = "auto",
        test_split: str | list[str] = "auto",
        test_name: str | None = None,
        test_root: str | None = None,
        full_name: str | None = None,
        full_split: str | list[str] = "all",
        pairs: str = "all",
        include_self: bool = False,
        feature: str = "hks",
        k: int = 128,
        preprocess: dict | None = None,
        geodesic_method: str = "heat",
        cache_dir: str | None = "default",
        n_workers: int | None = None,
        num_workers: int = 0,
        max_val_pairs: int | None = 20,
        max_test_pairs: int | None = None,
        max_train_pairs: int | None = None,
        seed: int = 0,
        progress: bool = True,
    ):
        super().__init__()
        self.name = name
        self.root = Path(root) if root else default_data_root()
        self.train_split, self.test_split = train_split, test_split
        self.test_name = test_name or name
        self.test_root = Path(test_root) if test_root else self.root
        self.full_name, self.full_split = full_name, full_split
        self.pair_mode, self.include_self = pairs, include_self
        self.feature, self.k = feature, int(k)
        pre = dict(preprocess or {})
        pre.setdefault("k", self.k)
        if feature == "shot":
            pre["shot"] = True
        self.preprocess = PreprocessConfig(**pre)
        if self.k > self.preprocess.k:
            raise ConfigError(
                f"model k={self.k} is larger than the preprocessed eigenpairs "
                f"preprocess.k={self.preprocess.k}; raise data.preprocess.k or lower k"
            )
        if pairs == "partial" and not full_name:
            raise ConfigError("data.pairs=partial needs data.full_name (the full shapes' folder)")
        self.geodesic_method, self.cache_dir = geodesic_method, cache_dir
        self.n_workers, self.num_workers = n_workers, num_workers
        self.max_val_pairs, self.max_test_pairs = max_val_pairs, max_test_pairs
        self.max_train_pairs, self.seed, self.progress = max_train_pairs, seed, progress
        self.train_set: ShapeSet | None = None
        self.test_set: ShapeSet | None = None
        self.full_set: ShapeSet | None = None

    # ---------------------------------------------------------------- sets
    def _set(self, root, name, split, which, partial_of=None) -> ShapeSet:
        return ShapeSet(
            root,
            name,
            split=split,
            which=which,
            preprocess=self.preprocess,
            cache_dir=self.cache_dir,
            n_workers=self.n_workers,
            geodesic_method=self.geodesic_method,
            progress=self.progress,
            partial_of=partial_of,
        )

    def _full(self, root) -> ShapeSet | None:
        if self.pair_mode != "partial":
            return None
        if self.full_set is None:
            self.full_set = self._set(root, self.full_name, self.full_split, "test")
        return self.full_set

    def setup(self, stage: str | None = None) -> None:
        if stage in (None, "fit") and self.train_set is None:
            self.train_set = self._set(
                self.root, self.name, self.train_split, "train", self._full(self.root)
            )
        if stage in (None, "fit", "validate", "test", "predict") and self.test_set is None:
            self.test_set = self._set(
                self.test_root, self.test_name, self.test_split, "test", self._full(self.test_root)
            )

    # ---------------------------------------------------------------- pairs
    def pairs_of(self, shape_set: ShapeSet, train: bool) -> tuple[ShapeSet, list]:
        """Target set and ``(i, j)`` pairs of a set under this module's pair mode."""
        if self.pair_mode == "partial":
            full = self.full_set
            return full, [(i, shape_set.full_index(i)) for i in range(len(shape_set))]
        pairs = make_pairs(
            shape_set.names, mode=self.pair_mode, include_self=train and self.include_self
        )
        return shape_set, pairs

    def _sample(self, pairs: list, cap: int | None) -> list:
        if cap is None or len(pairs) <= cap:
            return pairs
        return sorted(random.Random(self.seed).sample(pairs, cap))

    def train_pairs(self) -> PairDataset:
        target, pairs = self.pairs_of(self.train_set, train=True)
        pairs = self._sample(pairs, self.max_train_pairs)
        return PairDataset(self.train_set, target, pairs, self.k, self.feature)

    def test_pairs(self, cap: int | None = -1) -> PairDataset:
        target, pairs = self.pairs_of(self.test_set, train=False)
        pairs = self._sample(pairs, self.max_test_pairs if cap == -1 else cap)
        return PairDataset(self.test_set, target, pairs, self.k, self.feature)

    # ---------------------------------------------------------------- loaders
    def _loader(self, ds: PairDataset, shuffle: bool) -> DataLoader:
        return DataLoader(
            ds,
            batch_size=None,
            shuffle=shuffle,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_pairs(), shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.test_pairs(cap=self.max_val_pairs), shuffle=False)

    def test_dataloader(self) -> DataLoader:
        return self._loader(self.test_pairs(), shuffle=False)
