"""Torch datasets of shape pairs, the conversion of a ``SpectralShape`` to tensors, and the
geodesic rows that FMNet's loss reads from a training pair."""

from __future__ import annotations

import numpy as np
import torch
from torch.utils.data import Dataset

from rfmnet.data.rotate import Rotation, rotate_tensors
from rfmnet.data.shapeset import ShapeSet
from rfmnet.errors import ConfigError
from rfmnet.geometry.shape import SpectralShape
from rfmnet.geometry.sparse import to_torch_sparse

#: the fields of a shape's tensors (:func:`shape_tensors`); ``corres`` only with ground truth
SHAPE_FIELDS = (
    "name",
    "verts",
    "faces",
    "mass",
    "evals",
    "evecs",
    "feat",
    "gradX",
    "gradY",
    "corres",
)
MAX_GEO_ROWS = 1024  # geodesic rows per training pair for FMNet's loss (a seeded subset if more)


def shape_tensors(shape: SpectralShape, k: int, feature: str = "hks") -> dict:
    """The tensors a model needs for one shape (unbatched).

    Args:
        shape: preprocessed shape.
        k: eigenpairs to keep.
        feature: input descriptor (``hks``, ``wks``, ``xyz``, ``shot``).

    Returns:
        ``name``; ``verts [V, 3]``, ``faces [F, 3]``, ``mass [V]``, ``evals [k]``,
        ``evecs [V, k]``, ``feat [V, C]`` float32; ``gradX``, ``gradY`` sparse ``[V, V]``
        (``None`` when not computed); ``corres [R]`` long (absent without ground truth).
    """
    if k > shape.k:
        raise ValueError(f"{shape.name}: {shape.k} eigenpairs preprocessed, {k} requested")
    out = {
        "name": shape.name,
        "verts": torch.from_numpy(np.ascontiguousarray(shape.verts, np.float32)),
        "faces": torch.from_numpy(np.ascontiguousarray(shape.faces, np.int64)),
        "mass": torch.from_numpy(np.ascontiguousarray(shape.mass, np.float32)),
        "evals": torch.from_numpy(np.ascontiguousarray(shape.evals[:k], np.float32)),
        "evecs": torch.from_numpy(np.ascontiguousarray(shape.evecs[:, :k], np.float32)),
        "feat": torch.from_numpy(np.ascontiguousarray(shape.descriptor(feature, k), np.float32)),
        "gradX": None if shape.gradX is None else to_torch_sparse(shape.gradX),
        "gradY": None if shape.gradY is None else to_torch_sparse(shape.gradY),
    }
    if shape.corres is not None:
        out["corres"] = torch.from_numpy(shape.corres.astype(np.int64))
    return out


class PairDataset(Dataset):
    """Ordered shape pairs ``(set_x[i], set_y[j])``.

    Items are dicts ``{"x": shape_tensors, "y": shape_tensors, "index": (i, j)}``; with ground
    truth, ``x["corres"]`` / ``y["corres"]`` hold the pair's aligned rows. Use with
    ``DataLoader(batch_size=None)`` (one pair per step, as in the paper).

    Point-cloud augmentation (training): with ``clouds`` (the twins of ``set_x``, which must be
    ``set_y`` too), an item asked for as ``(pass, idx)`` (what ``EpochSampler(tag_pass=True)``
    yields) has each of its two shapes replaced by one of its cloud twins with probability
    ``cloud_prob``, drawn from ``(cloud_seed, pass, idx)`` alone: the same in a resumed run,
    and independent of the random state that dropout uses. A plain ``idx`` is never replaced.

    Rotation augmentation (training, :mod:`rfmnet.data.rotate`): with ``rotation``, each shape
    of a ``(pass, idx)`` item is turned by its own draw from ``(pass, idx, side)``, or with
    ``rotate_together`` both by the draw of side 0 (the pair stays aligned), after the cloud
    swap; a plain ``idx`` is never turned.

    Args:
        set_x: source shapes.
        set_y: target shapes (may be ``set_x``).
        pairs: ``(i, j)`` index pairs.
        k: eigenpairs.
        feature: input descriptor name.
        clouds: :class:`~rfmnet.data.augment.CloudTwins` of ``set_x``.
        cloud_prob: probability of replacing each shape of a pair by a twin.
        cloud_seed: seed of those draws.
        rotation: training rotations (:class:`~rfmnet.data.rotate.Rotation`), ``None``: off.
        rotate_together: turn both shapes of a pair by the same rotation.
    """

    def __init__(
        self,
        set_x: ShapeSet,
        set_y: ShapeSet,
        pairs: list[tuple[int, int]],
        k: int,
        feature: str = "hks",
        clouds=None,
        cloud_prob: float = 0.0,
        cloud_seed: int = 0,
        rotation: Rotation | None = None,
        rotate_together: bool = False,
    ):
        self.set_x, self.set_y, self.pairs = set_x, set_y, list(pairs)
        self.k, self.feature = k, feature
        if clouds is not None and set_x is not set_y:
            raise ConfigError("point-cloud augmentation needs pairs within one shape set")
        self.clouds, self.cloud_prob, self.cloud_seed = clouds, float(cloud_prob), int(cloud_seed)
        self.rotation, self.rotate_together = rotation, bool(rotate_together)
        self._tensors: dict[tuple[int, int], dict] = {}  # (id(set), index) -> tensors

    def __len__(self) -> int:
        return len(self.pairs)

    @property
    def augmented(self) -> bool:
        """Whether an item asked for as ``(pass, idx)`` may differ from pass to pass (cloud
        twins or rotations): its sampler must then tag the pass."""
        return self.clouds is not None or self.rotation is not None

    def _shape(self, shape_set, i: int) -> dict:
        key = (id(shape_set), i)
        if key not in self._tensors:  # converted once, reused by every pair
            s = shape_set[i]
            self._tensors[key] = shape_tensors(s, self.k, self.feature)
        return self._tensors[key]

    def _sides(self, idx) -> tuple[int, tuple, tuple]:
        """``(pair index, (set, i) of x, (set, j) of y)`` of an item (see the class docstring)."""
        pass_ = None
        if isinstance(idx, tuple):
            pass_, idx = idx
        i, j = self.pairs[idx]
        sides = [(self.set_x, i), (self.set_y, j)]
        if pass_ is not None and self.clouds is not None and self.cloud_prob > 0:
            rng = np.random.default_rng([self.cloud_seed, int(pass_), int(idx)])
            swap = rng.uniform(size=2) < self.cloud_prob
            copy = rng.integers(self.clouds.copies, size=2)
            sides = [
                (self.clouds, self.clouds.twin(s[1], int(c))) if w else s
                for s, w, c in zip(sides, swap, copy, strict=True)
            ]
        return idx, sides[0], sides[1]

    def __getitem__(self, idx) -> dict:
        visit = idx if isinstance(idx, tuple) else None
        idx, (set_x, i), (set_y, j) = self._sides(idx)
        x, y = dict(self._shape(set_x, i)), dict(self._shape(set_y, j))
        if self.rotation is not None and visit is not None:
            key = (int(visit[0]), int(visit[1]))
            side_y = 0 if self.rotate_together else 1  # together: side 0's draw for both
            x = rotate_tensors(x, self.rotation.matrix(*key, 0), self.feature)
            y = rotate_tensors(y, self.rotation.matrix(*key, side_y), self.feature)
        x.pop("corres", None)
        y.pop("corres", None)
        sx, sy = set_x[i], set_y[j]
        if sx.corres is not None and sy.corres is not None:
            cx, cy = set_x.pair_corres(i, set_y, j)
            x["corres"], y["corres"] = torch.from_numpy(cx), torch.from_numpy(cy)
        return {"x": x, "y": y, "index": self.pairs[idx]}


def add_geo_rows(
    batch: dict, target: ShapeSet, max_rows: int = MAX_GEO_ROWS, seed: int = 0
) -> dict:
    """Put FMNet's geodesic rows into a pair (in place): ``batch["y"]["geo_rows"] [R, n]``.

    Row ``r`` holds the distances on N (``target[j]``, ``j = batch["index"][1]``) from the
    ground-truth target vertex ``corres_y[r]`` to every vertex of N, on the unit-area shape. Only
    the rows valid on both shapes are kept, at most ``max_rows`` of them (a sorted subset drawn by
    ``numpy.random.default_rng(seed)`` when there are more); both sides' ``corres`` are cut to
    the same rows.

    Args:
        batch: a ``PairDataset`` item, its tensors on the model's device.
        target: the shape set that ``j`` indexes (the pairs' targets).
        max_rows: most rows per pair.
        seed: seed of the subset (the training step).

    Returns:
        ``batch``.

    Raises:
        ConfigError: the pair has no ground truth.
    """
    if "corres" not in batch["x"] or "corres" not in batch["y"]:
        raise ConfigError(
            "loss=fmnet_sup needs ground truth (corres/*.vts) for both shapes of every training "
            "pair; add it to the dataset or use loss=unsup"
        )
    j = int(batch["index"][1])
    cy = batch["y"]["corres"].cpu().numpy()
    keep = np.flatnonzero((cy >= 0) & (batch["x"]["corres"].cpu().numpy() >= 0))
    if len(keep) > max_rows:
        rng = np.random.default_rng(seed)
        keep = np.sort(rng.choice(keep, max_rows, replace=False))
    for side in ("x", "y"):
        batch[side]["corres"] = batch[side]["corres"][torch.as_tensor(keep)]
    oracle = target.oracle(j)
    rows = oracle.rows(cy[keep]) / getattr(oracle, "scale", 1.0)  # [R, n]
    evecs = batch["y"]["evecs"]
    batch["y"]["geo_rows"] = torch.as_tensor(rows, dtype=evecs.dtype, device=evecs.device)
    return batch
