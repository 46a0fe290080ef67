"""``ShapePairDataModule``: train / val / test pair loaders over ``ShapeSet``s.

Three disjoint splits: model selection (the best checkpoint, any ``val/*`` metric) sees only
validation pairs, drawn from shapes that are neither trained on nor in the test split. The
validation shapes are the dataset's ``val.txt`` when it has one (the embedded humans: their own
subjects and poses), else a seeded ``val_fraction`` of the training shapes, held out of training;
``val_split=none`` is the paper's protocol (train on every training shape, keep the last
checkpoint).

Configured from ``conf/data/*.yaml`` (every key is a constructor argument) but usable from plain
Python::

    dm = ShapePairDataModule(root="data", name="FAUST_r", train_split="first:80",
                             test_split="last:20")
    dm.setup("fit")
"""

from __future__ import annotations

import logging
import random
from collections.abc import Collection
from pathlib import Path
from typing import TYPE_CHECKING, Any

import lightning as L
import torch
from torch.utils.data import DataLoader, Sampler

from rfmnet.data.augment import CloudTwins
from rfmnet.data.combined import ConcatPairs, also_entries, training_name
from rfmnet.data.layout import default_data_root, locate_dataset
from rfmnet.data.pairs import PairDataset, add_geo_rows
from rfmnet.data.rotate import augment_rotation, eval_rotation, turn_shapes
from rfmnet.data.shapeset import ShapeSet
from rfmnet.data.splits import make_pairs, resolve_split
from rfmnet.errors import ConfigError
from rfmnet.geometry.preprocess import PreprocessConfig

if TYPE_CHECKING:  # the generator's settings; imported where cloud_scan is set
    from rfmnet.data.humans.benchmark_config import ScanConfig

log = logging.getLogger(__name__)


def preprocess_config(preprocess: dict | None, k: int, feature: str) -> PreprocessConfig:
    """The per-shape preprocessing of a data config: its ``preprocess`` fields, ``k``
    eigenpairs unless they say otherwise, and SHOT descriptors for ``feature="shot"``.

    Args:
        preprocess: ``PreprocessConfig`` fields (``data.preprocess``); ``None``: the defaults.
        k: eigenpairs the model uses (``data.k``).
        feature: the backbone's input descriptor (``data.feature``).
    """
    pre = dict(preprocess or {})
    pre.setdefault("k", int(k))
    if feature == "shot":
        pre["shot"] = True
    return PreprocessConfig(**pre)


def _pair_cap(key: str, value, minimum: int = 1) -> int | None:
    """``data.<key>`` as a cap on a number of pairs: ``None`` (all) or an integer of at least
    ``minimum``; anything else is a :class:`ConfigError`."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ConfigError(
            f"data.{key}={value!r}: use an integer >= {minimum} (a cap on the pairs) or null "
            "(all pairs)"
        )
    return int(value)


def _check_inputs(k: int, preprocess_k: int, pairs: str, full_name: str | None) -> None:
    """The model's ``k`` fits the preprocessed eigenpairs; partial pairs name their full set."""
    if k > preprocess_k:
        raise ConfigError(
            f"model k={k} is larger than the preprocessed eigenpairs "
            f"preprocess.k={preprocess_k}; raise data.preprocess.k or lower k"
        )
    if pairs == "partial" and not full_name:
        raise ConfigError("data.pairs=partial needs data.full_name (the full shapes' folder)")


def _check_cloud_augment(cloud_augment: float, cloud_copies: int, pairs: str) -> None:
    """``cloud_augment`` is a probability, ``cloud_copies >= 1``, and the pairs are full ones."""
    if not 0 <= float(cloud_augment) <= 1 or int(cloud_copies) < 1:
        raise ConfigError(
            f"data.cloud_augment={cloud_augment} must be in [0, 1] and "
            f"data.cloud_copies={cloud_copies} at least 1"
        )
    if float(cloud_augment) > 0 and pairs == "partial":
        raise ConfigError(
            "data.cloud_augment is for full shapes; partial pairs (data.pairs=partial) map "
            "to another set, whose shapes it does not resample: set data.cloud_augment=0"
        )


def scan_settings(cloud_scan: bool | dict | None, cloud_augment: float) -> ScanConfig | None:
    """The ``ScanConfig`` of ``data.cloud_scan`` (``None`` when off), checked."""
    if cloud_scan is None or cloud_scan is False:
        return None
    from rfmnet.data.humans.benchmark_config import ScanConfig

    if cloud_scan is True:
        fields = {}
    elif isinstance(cloud_scan, dict):
        fields = dict(cloud_scan)
    else:
        raise ConfigError(f"data.cloud_scan={cloud_scan!r}: use null, true or a dict of fields")
    known = {*ScanConfig.MAKING, "max_draws"} - {"points"}  # a twin has the mesh's density
    unknown = sorted(set(fields) - known)
    if unknown:
        raise ConfigError(f"data.cloud_scan: unknown fields {unknown}; known: {sorted(known)}")
    if not float(cloud_augment) > 0:
        raise ConfigError(
            "data.cloud_scan makes the twins of data.cloud_augment scan-like, which is 0: set "
            "data.cloud_augment (e.g. 0.5)"
        )
    scan = ScanConfig(**fields)
    scan.validate_making()
    return scan


class ShapePairDataModule(L.LightningDataModule):
    """Pairs of preprocessed shapes for training and evaluation.

    Args:
        name: dataset folder name (training set, and test set unless ``test_name`` is given).
        root: data root (default ``$RFMNET_DATA`` or ``./data``).
        train_split: split spec of the training shapes (see ``rfmnet.data.splits``).
        test_split: split spec of the test shapes.
        val_split: validation shapes: ``auto`` (the dataset's ``val.txt`` when present, else
            ``holdout``), ``holdout`` (a seeded ``val_fraction`` of the training shapes that are
            not test shapes, removed from training), ``none`` (no validation: the last
            checkpoint is kept), or any split spec (its shapes are removed from training; none
            may be a test shape).
        val_fraction: share of the training shapes held out by ``holdout``.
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
        max_val_pairs: validation uses this many validation pairs (seeded sample).
        max_test_pairs: cap on the test pairs (seeded sample), ``None`` for all.
        max_train_pairs: cap on the training pairs (seeded sample), ``None`` for all.
        seed: sampling seed (pair subsets, the validation hold-out).
        shuffle_seed: seed of the training order (default ``seed``; ``train.py`` passes the
            run's seed). Epoch ``e`` visits the pairs in a permutation drawn from
            ``(shuffle_seed, e)`` alone, so a resumed run continues the same order.
        progress: progress bars.
        cloud_augment: training only: the probability that each shape of a training pair is
            replaced by a point cloud resampled from it (:mod:`rfmnet.data.augment`; 0: off).
            The shapes of a pair are drawn independently, so mesh-cloud pairs occur too.
        cloud_copies: point-cloud twins per training shape (each a new sample of its surface).
        cloud_scan: make the twins scan-like (missing patches, noise; see
            :mod:`rfmnet.data.augment`): ``true`` for the scan benchmark's defaults
            (:class:`~rfmnet.data.humans.ScanConfig`: 2-4 patches of 2.5-3.5 % of the area,
            noise 0.5 % of the bounding-box diagonal), or a dict of those fields; ``None`` /
            ``false``: clean clouds.
        rotate_augment: training only: turn each shape of a training pair by a random angle
            about this axis (``x`` | ``y`` | ``z``; ``so3``: any rotation), drawn anew at
            every visit (:mod:`rfmnet.data.rotate`); for ``xyz`` inputs. ``None``: off.
        test_rotate: robustness: turn every test shape by this many degrees about
            ``test_rotate_axis``, or ``random`` (each shape by its own angle, seeded by its
            name and ``seed``); ``None``: off. Every method evaluated on the module sees the
            turned shapes (for partial pairs: the partial shapes; their full targets stay).
        rotate_pairs: ``each``: every shape of a training pair turned by its own draw;
            ``together``: both by one draw, so the pair stays aligned (its shapes in one frame).
        test_rotate_axis: the axis of ``test_rotate`` (``so3`` with ``random``: any rotation).
        test_in_train: test shapes may be in the training split (an unsupervised protocol that
            trains on every shape, as TOSCA_r's); otherwise such an overlap is an error (a
            dataset without any split, where both are every shape, only warns).
        train_also: more datasets to train on (:mod:`rfmnet.data.combined`): a list of dicts
            ``{name, train_split, test_split}`` (optionally ``root``, ``val_split``). Each
            gives its own pairs (never pairs across datasets) and validation shapes, held out as
            this dataset's are; its test split is never trained on. Validation and training
            visit the pairs of every dataset; testing is this module's test split alone.
    """

    def __init__(
        self,
        name: str,
        root: str | None = None,
        train_split: str | list[str] = "auto",
        test_split: str | list[str] = "auto",
        val_split: str | list[str] = "auto",
        val_fraction: float = 0.1,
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
        shuffle_seed: int | None = None,
        progress: bool = True,
        cloud_augment: float = 0.0,
        cloud_copies: int = 1,
        cloud_scan: bool | dict | None = None,
        rotate_augment: str | None = None,
        test_rotate: float | str | None = None,
        test_rotate_axis: str = "z",
        rotate_pairs: str = "each",
        test_in_train: bool = False,
        train_also: list[dict] | None = None,
    ):
        super().__init__()
        self.name = name
        self.root = Path(root) if root else default_data_root()
        self.train_split, self.test_split = train_split, test_split
        self.val_split, self.val_fraction = val_split, float(val_fraction)
        if not 0 < self.val_fraction < 1:
            raise ConfigError(f"data.val_fraction={val_fraction} must be in (0, 1)")
        self.test_name = test_name or name
        self.test_root = Path(test_root) if test_root else self.root
        self.full_name, self.full_split = full_name, full_split
        self.pair_mode, self.include_self = pairs, include_self
        self.feature, self.k = feature, int(k)
        self.preprocess = preprocess_config(preprocess, self.k, feature)
        _check_inputs(self.k, self.preprocess.k, pairs, full_name)
        self.geodesic_method, self.cache_dir = geodesic_method, cache_dir
        self.n_workers, self.num_workers = n_workers, num_workers
        self.max_val_pairs = _pair_cap("max_val_pairs", max_val_pairs, minimum=0)
        self.max_test_pairs = _pair_cap("max_test_pairs", max_test_pairs)
        self.max_train_pairs = _pair_cap("max_train_pairs", max_train_pairs)
        self.seed, self.progress = seed, progress
        self.cloud_augment, self.cloud_copies = float(cloud_augment), int(cloud_copies)
        _check_cloud_augment(cloud_augment, cloud_copies, pairs)
        self.cloud_scan = scan_settings(cloud_scan, cloud_augment)
        self.shuffle_seed = seed if shuffle_seed is None else int(shuffle_seed)
        self.rotation = augment_rotation(rotate_augment, feature, self.shuffle_seed)
        self.turn = eval_rotation(test_rotate, test_rotate_axis, seed)
        if rotate_pairs not in ("each", "together"):
            raise ConfigError(f"data.rotate_pairs={rotate_pairs!r}: use each or together")
        self.rotate_pairs = rotate_pairs
        self.test_in_train = bool(test_in_train)
        entries = also_entries(train_also)
        if entries and pairs == "partial":
            raise ConfigError(
                "data.train_also is for full-shape pairs; partial pairs (data.pairs=partial) "
                "map to one full set: set data.train_also=null"
            )
        shared = dict(
            # a rule (auto / holdout / none) carries over; a list of this set's names does not
            val_split=val_split if val_split in ("auto", "holdout", "none") else "auto",
            val_fraction=val_fraction,
            pairs=pairs,
            include_self=include_self,
            feature=feature,
            k=k,
            preprocess=preprocess,
            geodesic_method=geodesic_method,
            cache_dir=cache_dir,
            n_workers=n_workers,
            num_workers=num_workers,
            max_val_pairs=max_val_pairs,
            max_train_pairs=max_train_pairs,
            seed=seed,
            shuffle_seed=self.shuffle_seed,
            progress=progress,
            cloud_augment=cloud_augment,
            cloud_copies=cloud_copies,
            cloud_scan=cloud_scan,
            rotate_augment=rotate_augment,
            rotate_pairs=rotate_pairs,
        )
        #: the datasets of ``train_also``, one module each (only their fit side is used)
        self.also: list[ShapePairDataModule] = [
            ShapePairDataModule(**{**shared, **e, "root": e.get("root") or str(self.root)})
            for e in entries
        ]
        self.train_sampler: EpochSampler | None = None
        self.train_set: ShapeSet | None = None
        self.train_clouds: CloudTwins | None = None
        self.val_set: ShapeSet | None = None
        self.test_set: ShapeSet | None = None
        self.full_set: ShapeSet | None = None
        self._splits: dict[str, list[str]] | None = None

    # ---------------------------------------------------------------- splits
    def split_names(self) -> dict[str, list[str]]:
        """Shape names of the ``train``, ``val`` and ``test`` splits (read from the list files,
        no preprocessing). ``val`` is empty when the run has no validation."""
        if self._splits is None:
            self._splits = self._resolve_splits()
        return self._splits

    def _resolve_splits(self) -> dict[str, list[str]]:
        files = locate_dataset(self.root, self.name)
        train = resolve_split(files, self.train_split, "train")
        test_files = locate_dataset(self.test_root, self.test_name)
        test = resolve_split(test_files, self.test_split, "test")
        same = (self.test_root.resolve(), self.test_name) == (self.root.resolve(), self.name)
        in_test = set(test) if same else set()
        self._check_test_in_train(files, train, test, in_test)
        spec = self.val_split
        if spec == "auto":
            spec = "file" if "val" in files.split_files else "holdout"
        if spec == "none":
            val = []
        elif spec == "holdout":
            val = self._holdout(train, in_test)
        else:
            val = resolve_split(files, spec, "val")
            clash = sorted(set(val) & in_test)
            if clash:
                raise ConfigError(
                    f"{self.name}: {len(clash)} validation shapes are test shapes (e.g. "
                    f"{clash[:3]}); model selection must not see the test split: fix "
                    "data.val_split or the val list file"
                )
        held = set(val)
        train = [n for n in train if n not in held]
        if not train:
            raise ConfigError(f"{self.name}: no training shape is left after the validation split")
        self._check_also(test)
        return {"train": train, "val": val, "test": test}

    def _check_also(self, test: list[str]) -> None:
        """The datasets of ``train_also`` are other datasets than this one and each other, train
        on none of their own test shapes, and neither train nor validate on this module's
        test shapes when they are the test set."""
        seen = {(self.root.resolve(), self.name)}
        test_key = (self.test_root.resolve(), self.test_name)
        for sub in self.also:
            key = (sub.root.resolve(), sub.name)
            if key in seen:
                raise ConfigError(
                    f"data.train_also names {sub.name} ({sub.root}) twice or as the main "
                    "dataset: name each dataset once"
                )
            seen.add(key)
            try:
                split = sub.split_names()
            except ConfigError as err:
                raise ConfigError(f"data.train_also, dataset {sub.name}: {err}") from err
            own_test = set(split["test"]) | (set(test) if key == test_key else set())
            clash = sorted(set(split["train"] + split["val"]) & own_test)
            if clash:
                raise ConfigError(
                    f"data.train_also {sub.name}: {len(clash)} of its training or validation "
                    f"shapes are test shapes (e.g. {clash[:3]}; train split {sub.train_split!r}, "
                    f"test split {sub.test_split!r}); give it a train_split and a test_split "
                    "that do not overlap"
                )

    def _check_test_in_train(self, files, train: list[str], test: list[str], in_test: set) -> None:
        """Test shapes in the training split are an error, unless ``data.test_in_train`` says
        they are meant (an unsupervised protocol that trains on every shape, as TOSCA_r's), or
        the dataset has no split at all (no list files, no split given: a warning)."""
        overlap = sorted(n for n in train if n in in_test)
        if not overlap:
            return
        unsplit = self.train_split == self.test_split == "auto" and not {"train", "test"} & set(
            files.split_files
        )
        if self.test_in_train:
            log.info(
                "%s: %d of the %d test shapes are trained on (data.test_in_train=true)",
                self.name,
                len(overlap),
                len(test),
            )
        elif unsplit:
            log.warning(
                "%s: the training and test splits are the same %d shapes (no train.txt / "
                "test.txt in %s): test numbers then measure fitting, not generalization; write "
                "the list files or set data.train_split / data.test_split (data.test_in_train="
                "true says it is meant)",
                self.name,
                len(train),
                files.folder,
            )
        else:
            raise ConfigError(
                f"{self.name}: {len(overlap)} test shapes are in the training split too (e.g. "
                f"{overlap[:3]}; train split {self.train_split!r}, test split "
                f"{self.test_split!r}); a test number must come from shapes never trained on: "
                "fix the list files or data.train_split / data.test_split, or pass "
                "data.test_in_train=true if training on them is meant (an unsupervised "
                "protocol that trains on every shape)"
            )

    def _holdout(self, train: list[str], in_test: set[str]) -> list[str]:
        candidates = [n for n in train if n not in in_test]
        n = max(2, round(self.val_fraction * len(train)))
        if len(candidates) < n or len(train) - n < 2:
            log.warning(
                "%s: no validation split (%d training shapes, %d of them outside the test split: "
                "too few to hold out %d); the last checkpoint is kept. Write a val.txt or set "
                "data.val_split",
                self.name,
                len(train),
                len(candidates),
                n,
            )
            return []
        return sorted(random.Random(self.seed).sample(candidates, n))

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
        if stage in (None, "fit"):
            self._setup_fit()
            for sub in self.also:
                sub._setup_fit()
        if stage in (None, "fit", "validate", "test", "predict") and self.test_set is None:
            self.test_set = self._set(
                self.test_root, self.test_name, self.test_split, "test", self._full(self.test_root)
            )
            if self.turn is not None:
                turn_shapes(self.test_set.shapes, self.turn)

    def _setup_fit(self) -> None:
        """The training shapes (with their cloud twins) and the validation shapes."""
        if self.train_set is None:
            splits = self.split_names()
            full = self._full(self.root)
            self.train_set = self._set(self.root, self.name, splits["train"], "train", full)
            if self.cloud_augment > 0 and self.train_clouds is None:
                self.train_clouds = CloudTwins(
                    self.train_set,
                    self.preprocess,
                    copies=self.cloud_copies,
                    seed=self.seed,
                    cache=self.train_set.cache,
                    n_workers=self.n_workers,
                    progress=self.progress,
                    scan=self.cloud_scan,
                )
            if self._own_validation and self.val_set is None:
                self.val_set = self._set(self.root, self.name, splits["val"], "val", full)

    @property
    def _own_validation(self) -> bool:
        val = self.split_names()["val"]
        if self.pair_mode == "partial":
            return bool(val)
        return bool(make_pairs(val, mode=self.pair_mode))

    @property
    def has_validation(self) -> bool:
        """Whether the run has validation pairs (else model selection keeps the last step)."""
        return any(m._own_validation for m in (self, *self.also))

    @property
    def train_name(self) -> str:
        """The training data's name: this dataset's, joined by ``+`` to those of
        ``train_also`` (``FAUST_r+SCAPE_r``)."""
        return training_name(self.name, [{"name": m.name} for m in self.also])

    # ---------------------------------------------------------------- pairs
    def target_of(self, shape_set: ShapeSet) -> ShapeSet:
        """The set the pairs of ``shape_set`` map to: the full shapes for partial pairs."""
        return self.full_set if self.pair_mode == "partial" else shape_set

    def pairs_of(self, shape_set: ShapeSet, train: bool) -> tuple[ShapeSet, list]:
        """Target set and ``(i, j)`` pairs of a set under this module's pair mode."""
        if self.pair_mode == "partial":
            pairs = [(i, shape_set.full_index(i)) for i in range(len(shape_set))]
            return self.target_of(shape_set), pairs
        pairs = make_pairs(
            shape_set.names, mode=self.pair_mode, include_self=train and self.include_self
        )
        return self.target_of(shape_set), pairs

    def _sample(self, pairs: list, cap: int | None) -> list:
        if cap is None or len(pairs) <= cap:
            return pairs
        return sorted(random.Random(self.seed).sample(pairs, cap))

    def train_pairs(self) -> PairDataset | ConcatPairs:
        """The training pairs; with ``train_also``, those of every dataset as one."""
        if not self.also:
            return self._own_train_pairs()
        return ConcatPairs([m._own_train_pairs() for m in (self, *self.also)])

    def _own_train_pairs(self) -> PairDataset:
        target, pairs = self.pairs_of(self.train_set, train=True)
        pairs = self._sample(pairs, self.max_train_pairs)
        return PairDataset(
            self.train_set,
            target,
            pairs,
            self.k,
            self.feature,
            clouds=self.train_clouds,
            cloud_prob=self.cloud_augment,
            cloud_seed=self.shuffle_seed,
            rotation=self.rotation,
            rotate_together=self.rotate_pairs == "together",
        )

    def _val_sources(self) -> list[ShapePairDataModule]:
        """The modules whose validation pairs the run validates on, in the order of
        :meth:`val_pairs`' parts."""
        return [m for m in (self, *self.also) if m.val_set is not None]

    def val_pairs(self) -> PairDataset | ConcatPairs | None:
        """The validation pairs (a seeded sample of ``max_val_pairs`` per dataset), ``None``
        without any; with ``train_also``, those of every dataset as one."""
        sources = self._val_sources()
        if not sources:
            return None
        if not self.also:
            return self._own_val_pairs()
        return ConcatPairs([m._own_val_pairs() for m in sources])

    def _own_val_pairs(self) -> PairDataset:
        target, pairs = self.pairs_of(self.val_set, train=False)
        pairs = self._sample(pairs, self.max_val_pairs)
        return PairDataset(self.val_set, target, pairs, self.k, self.feature)

    def val_pair_sets(self, batch: dict) -> tuple[ShapeSet, ShapeSet] | None:
        """``(source set, target set)`` that a validation pair's ``index`` refers to, ``None``
        when the run has no validation shapes."""
        sources = self._val_sources()
        if not sources:
            return None
        source = sources[int(batch.get("part", 0))]
        return source.val_set, source.target_of(source.val_set)

    def test_pairs(self, cap: int | None = -1) -> PairDataset:
        target, pairs = self.pairs_of(self.test_set, train=False)
        pairs = self._sample(pairs, self.max_test_pairs if cap == -1 else cap)
        return PairDataset(self.test_set, target, pairs, self.k, self.feature)

    def add_loss_inputs(self, batch: dict, needs: Collection[str], seed: int = 0) -> dict:
        """Put into a training pair (in place) what a loss needs beyond the shapes' tensors.

        Args:
            batch: a training ``PairDataset`` item, on the model's device.
            needs: the data inputs of the loss (``FmapLoss.needs``): ``"geo_rows"`` puts FMNet's
                geodesic rows ``batch["y"]["geo_rows"]`` there (see
                :func:`~rfmnet.data.pairs.add_geo_rows`).
            seed: seed of the geodesic rows' subset (the training step).

        Returns:
            ``batch``.
        """
        unknown = sorted(set(needs) - {"geo_rows"})
        if unknown:
            raise ConfigError(f"the training data cannot provide {unknown}; it provides geo_rows")
        if "geo_rows" in needs:
            if self.also:
                raise ConfigError(
                    "loss=fmnet_sup reads the geodesic rows of one training set; with "
                    "data.train_also the pairs come from several: set data.train_also=null"
                )
            if self.train_clouds is not None:
                raise ConfigError(
                    "loss=fmnet_sup reads geodesic rows of the training meshes, which the "
                    "point-cloud twins of data.cloud_augment do not have: set "
                    "data.cloud_augment=0 or use another loss"
                )
            add_geo_rows(batch, self.target_of(self.train_set), seed=seed)
        return batch

    def splits_record(self) -> dict[str, Any]:
        """What ``splits.json`` of a run holds: the shape names of each split and the pairs the
        run trained, validated and tested on (as ``[source, target]`` names)."""
        record: dict[str, Any] = {"dataset": self.name, "test_dataset": self.test_name}
        record.update(self.split_names())

        def named(ds: PairDataset | None) -> list[list[str]]:
            if ds is None:
                return []
            return [[ds.set_x.names[i], ds.set_y.names[j]] for i, j in ds.pairs]

        record["n_train_pairs"] = len(self.train_pairs()) if self.train_set is not None else 0
        record["val_pairs"] = [p for m in self._val_sources() for p in named(m._own_val_pairs())]
        if self.also:
            record["train_also"] = [
                {"dataset": m.name, "root": str(m.root), **m.split_names()} for m in self.also
            ]
        if self.test_set is not None:
            record["test_pairs"] = named(self.test_pairs())
        elif self.pair_mode != "partial":  # from the names: the test set is not loaded yet
            test = record["test"]
            pairs = self._sample(make_pairs(test, mode=self.pair_mode), self.max_test_pairs)
            record["test_pairs"] = [[test[i], test[j]] for i, j in pairs]
        elif self.full_set is not None:  # partial: each shape with its full shape (by name)
            full = self.full_set.names
            record["test_pairs"] = [
                [n, f] for n in record["test"] for f in full if f in n.split("_")
            ]
        return record

    # ---------------------------------------------------------------- loaders
    def _loader(self, ds: PairDataset, sampler: Sampler | None = None) -> DataLoader:
        return (ResumableLoader if sampler is not None else DataLoader)(
            ds,
            batch_size=None,
            sampler=sampler,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
            # its own generator: creating an iterator (every epoch, every validation) draws the
            # workers' base seed from it, never from the global RNG that dropout uses
            generator=torch.Generator().manual_seed(self.shuffle_seed),
        )

    def train_dataloader(self) -> DataLoader:
        pairs = self.train_pairs()
        self.train_sampler = EpochSampler(len(pairs), self.shuffle_seed, tag_pass=pairs.augmented)
        return self._loader(pairs, self.train_sampler)

    def val_dataloader(self) -> DataLoader | list:
        pairs = self.val_pairs()
        return [] if pairs is None else self._loader(pairs)

    def test_dataloader(self) -> DataLoader:
        return self._loader(self.test_pairs())


class EpochSampler(Sampler[int]):
    """Shuffled order of ``n`` items; pass ``e`` (counted by the sampler itself, from 0) is the
    permutation drawn from ``(seed, e)`` alone. With ``tag_pass`` it yields ``(e, item)``.

    Its state (``state_dict``: the pass being iterated and how many of its items training has
    consumed, counted by ``rfmnet.lit.resume.ResumeState``) travels in checkpoints through the
    training loader; after a restore the next pass is the saved one without the consumed items,
    so a resumed run sees exactly the pairs the uninterrupted one would have seen.
    """

    def __init__(self, n: int, seed: int = 0, tag_pass: bool = False):
        self.n, self.seed, self.tag_pass = int(n), int(seed), bool(tag_pass)
        self.epoch, self.consumed = 0, 0  # the pass being iterated, items consumed in it
        self._next: tuple[int, int] = (0, 0)  # (pass, items to skip) of the next iteration

    def order(self, epoch: int) -> list[int]:
        """The permutation of pass ``epoch``."""
        g = torch.Generator().manual_seed(self.seed * 1_000_003 + epoch)
        return torch.randperm(self.n, generator=g).tolist()

    def __iter__(self):
        (self.epoch, skip), self._next = self._next, (self._next[0] + 1, 0)
        self.consumed = skip
        order = self.order(self.epoch)[skip:]
        if self.tag_pass:  # (pass, item): what PairDataset's augmentation draws from
            return iter([(self.epoch, i) for i in order])
        return iter(order)

    def __len__(self) -> int:
        return self.n

    def state_dict(self) -> dict[str, int]:
        return {"epoch": self.epoch, "consumed": self.consumed}

    def load_state_dict(self, state: dict[str, int]) -> None:
        epoch, consumed = int(state["epoch"]), int(state["consumed"])
        if consumed >= self.n:  # saved after the last item of a pass
            epoch, consumed = epoch + 1, 0
        self._next = (epoch, consumed)


class ResumableLoader(DataLoader):
    """``DataLoader`` whose ``EpochSampler`` state Lightning saves in checkpoints and restores
    just before it iterates again (Lightning calls these two methods on stateful loaders)."""

    def state_dict(self) -> dict[str, int]:
        return self.sampler.state_dict() if isinstance(self.sampler, EpochSampler) else {}

    def load_state_dict(self, state: dict[str, int]) -> None:
        if isinstance(self.sampler, EpochSampler) and state:
            self.sampler.load_state_dict(state)
