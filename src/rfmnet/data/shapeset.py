"""``ShapeSet``: the preprocessed shapes of one split of one dataset, with their ground truth and
geodesic distances.

Partial datasets (SHREC'16 cuts / holes): each partial shape's ``.vts`` lists, for each of its
vertices, the 1-based index of the corresponding vertex on its full shape; the full shapes live in
another dataset folder (``full_name``, e.g. ``SHREC16_null``) and a partial shape's full shape is
the one whose name appears as a ``_``-separated token of its name (``cuts_cat_shape_1`` -> ``cat``).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import re
from pathlib import Path

import numpy as np

from rfmnet.data.layout import locate_dataset
from rfmnet.data.splits import resolve_split
from rfmnet.data.vts import check_row_counts, read_vts
from rfmnet.errors import CorrespondenceError, DatasetNotFoundError
from rfmnet.geometry.cache import OperatorCache, default_cache_dir
from rfmnet.geometry.geodesics import GeodesicOracle, dist_mat_scale
from rfmnet.geometry.preprocess import PreprocessConfig, preprocess_files
from rfmnet.geometry.shape import SpectralShape

log = logging.getLogger(__name__)


class ShapeSet:
    """Shapes of one split, preprocessed (in parallel, through the operator cache).

    Args:
        root: data root holding ``<name>/``.
        name: dataset folder name.
        split: split spec (see ``rfmnet.data.splits``).
        which: ``train`` or ``test``.
        preprocess: per-shape options.
        cache_dir: operator cache folder (default ``$RFMNET_CACHE`` or ``~/.cache/rfmnet``);
            ``None`` disables caching, ``"default"`` uses the default.
        n_workers: preprocessing processes (default: all cores).
        geodesic_method: ``heat`` or ``exact`` when ``dist/*.mat`` is absent.
        require_corres: raise if a shape has no ``.vts`` (needed for evaluation).
        progress: progress bar.
        partial_of: for a partial dataset, the ``ShapeSet`` of its full shapes; the ``.vts`` of
            each partial shape then indexes its full shape (see module docstring).
    """

    def __init__(
        self,
        root: str | os.PathLike,
        name: str,
        split: str | list[str] = "auto",
        which: str = "test",
        preprocess: PreprocessConfig | None = None,
        cache_dir: str | os.PathLike | None = "default",
        n_workers: int | None = None,
        geodesic_method: str = "heat",
        require_corres: bool = False,
        progress: bool = True,
        partial_of: ShapeSet | None = None,
    ):
        self.root = Path(root)
        self.name = name
        self.files = locate_dataset(root, name)
        self.names = resolve_split(self.files, split, which)
        if not self.names:
            raise DatasetNotFoundError(f"{name}: split {which!r} ({split!r}) is empty")
        self.preprocess = preprocess or PreprocessConfig()
        if cache_dir == "default":
            cache_dir = default_cache_dir()
        self.cache = OperatorCache(cache_dir)
        self.geodesic_method = geodesic_method
        self.partial_of = partial_of
        paths = [self.files.shapes[n] for n in self.names]
        self.shapes: list[SpectralShape] = preprocess_files(
            paths, self._configs(), self.cache, n_workers, progress, desc=f"{name} ({which})"
        )
        log.info("%s", repair_summary(f"{name} ({which})", self.shapes))
        self._attach_corres(require_corres)
        if partial_of is not None:  # full shapes: ground-truth rows are their own vertices
            for full in partial_of.shapes:
                if full.corres is None:
                    n_raw = _n_raw(full)
                    full.corres = _through(full.vertex_map, np.arange(n_raw))
        self._oracles: dict[int, GeodesicOracle] = {}

    def _configs(self) -> list[PreprocessConfig]:
        """Each shape's preprocessing: a partial shape is scaled by its full shape's area (as
        read), not its own, so that it keeps its area fraction (SPEC "Partial shapes": the
        slanted diagonal of ``C`` and ``k_M`` depend on it, and SHOT's radius is the full
        shape's)."""
        if self.partial_of is None or not self.preprocess.normalize:
            return [self.preprocess] * len(self.names)
        return [
            dataclasses.replace(
                self.preprocess, reference_area=float(self.partial_of[self.full_index(i)].area)
            )
            for i in range(len(self.names))
        ]

    def __len__(self) -> int:
        return len(self.shapes)

    def __getitem__(self, i: int) -> SpectralShape:
        return self.shapes[i]

    @property
    def has_corres(self) -> bool:
        return all(s.corres is not None for s in self.shapes)

    def full_index(self, i: int) -> int:
        """Index in ``partial_of`` of the full shape of partial shape ``i``."""
        if self.partial_of is None:
            raise ValueError(f"{self.name} is not a partial dataset")
        tokens = set(self.names[i].split("_"))
        hits = [j for j, n in enumerate(self.partial_of.names) if n in tokens]
        if len(hits) != 1:
            raise CorrespondenceError(
                f"{self.name}: cannot tell the full shape of {self.names[i]!r} (candidates "
                f"{[self.partial_of.names[j] for j in hits]}); its name must contain exactly one "
                f"full-shape name of {self.partial_of.name} as a '_'-separated token"
            )
        return hits[0]

    def _attach_corres(self, require: bool) -> None:
        raw = {}
        self._partial_gt: dict[int, np.ndarray] = {}
        for i, (name, shape) in enumerate(zip(self.names, self.shapes, strict=True)):
            path = self.files.vts_path(name)
            if path is None:
                if require:
                    raise DatasetNotFoundError(
                        f"{self.name}: no ground truth for {name}: expected "
                        f"{self.files.folder / 'corres' / (name + '.vts')}"
                    )
                continue
            n_raw = _n_raw(shape)
            if self.partial_of is not None:
                full = self.partial_of[self.full_index(i)]
                n_full = _n_raw(full)
                idx = read_vts(path, n_full)
                if len(idx) != n_raw:
                    raise CorrespondenceError(
                        f"{path}: partial ground truth has {len(idx)} rows but {name} has "
                        f"{n_raw} vertices; expected one full-shape index per partial vertex"
                    )
                self._partial_gt[i] = idx
                raw[name] = idx
                continue
            raw[name] = read_vts(path, n_raw)
        if self.partial_of is None:
            check_row_counts(raw, self.name)
            for name, shape in zip(self.names, self.shapes, strict=True):
                if name in raw:
                    shape.corres = _through(shape.vertex_map, raw[name])
            self._attach_sym()
        else:  # rows = the partial shape's own vertices
            for i in self._partial_gt:
                shape = self.shapes[i]
                n_raw = _n_raw(shape)
                shape.corres = _through(shape.vertex_map, np.arange(n_raw))

    def _attach_sym(self) -> None:
        """``corres_sym`` of every shape from ``corres_sym/*.sym.vts``, when each shape with
        ground truth has such a file of as many rows (else none: flips are not counted)."""
        paths = {
            n: self.files.sym_path(n)
            for n, s in zip(self.names, self.shapes, strict=True)
            if s.corres is not None
        }
        if not paths or any(p is None for p in paths.values()):
            return
        for name, shape in zip(self.names, self.shapes, strict=True):
            if name not in paths:
                continue
            n_raw = _n_raw(shape)
            rows = read_vts(paths[name], n_raw)
            if len(rows) != len(shape.corres):
                raise CorrespondenceError(
                    f"{paths[name]}: {len(rows)} rows, but {name}'s .vts has "
                    f"{len(shape.corres)}; the mirrored ground truth must list the same rows"
                )
            shape.corres_sym = _through(shape.vertex_map, rows)

    def pair_corres_sym(self, i: int, other: ShapeSet, j: int) -> np.ndarray | None:
        """The target's mirrored ground-truth rows ``[R]`` of the pair (self[i], other[j]) (its
        source rows are :meth:`pair_corres`'s), or ``None`` without them."""
        if self.partial_of is not None:
            return None
        return other.shapes[j].corres_sym

    def pair_corres(self, i: int, other: ShapeSet, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth rows ``(corres_x [R], corres_y [R])`` of the pair (self[i], other[j]),
        0-based vertex indices into the preprocessed shapes (``-1``: unusable row)."""
        x, y = self.shapes[i], other.shapes[j]
        if x.corres is None or y.corres is None:
            missing = self.names[i] if x.corres is None else other.names[j]
            raise DatasetNotFoundError(f"no ground-truth correspondence (.vts) for {missing}")
        if self.partial_of is not None:
            if other is not self.partial_of or j != self.full_index(i):
                raise ValueError(f"{self.names[i]} is partial: pair it with its full shape")
            return x.corres, _through(y.vertex_map, self._partial_gt[i])
        return x.corres, y.corres

    def oracle(self, i: int) -> GeodesicOracle:
        """Geodesic distances on shape ``i`` (from ``dist/NAME.mat`` when present and usable)."""
        if i not in self._oracles:
            s = self.shapes[i]
            mat = self.files.dist_path(self.names[i])
            identity = s.vertex_map is None or np.array_equal(s.vertex_map, np.arange(s.n_verts))
            if mat is not None and not identity:
                log.warning(
                    "%s: %s ignored because preprocessing repaired the mesh (vertex indices "
                    "changed); geodesics are computed instead",
                    self.names[i],
                    mat,
                )
                mat = None
            geo_cache = None if self.cache.root is None else self.cache.root / "geodesics"
            self._oracles[i] = GeodesicOracle(
                s.verts.astype(np.float64),
                s.faces,
                dist_mat_path=mat,
                cache_dir=geo_cache,
                method=self.geodesic_method,
            )
            self._oracles[i].scale = _dist_scale(self._oracles[i], s, mat)
        return self._oracles[i]


def _n_raw(shape: SpectralShape) -> int:
    """The number of vertices in ``shape``'s file (before validation dropped or merged any)."""
    return len(shape.vertex_map) if shape.vertex_map is not None else shape.n_verts


def repair_summary(label: str, shapes: list[SpectralShape]) -> str:
    """One line: how many of ``shapes`` validation repaired, and how (each kind of repair with
    its count of shapes), e.g. ``FAUST_r (test): 20 shapes, all read as given``."""
    kinds: dict[str, int] = {}
    for shape in shapes:
        for kind in dict.fromkeys(re.sub(r"\d+", "N", note) for note in shape.repairs):
            kinds[kind] = kinds.get(kind, 0) + 1
    n_repaired = sum(1 for shape in shapes if shape.repairs)
    if not n_repaired:
        return f"{label}: {len(shapes)} shapes, all read as given"
    how = "; ".join(f"{kind} ({count})" for kind, count in kinds.items())
    return f"{label}: {n_repaired} of {len(shapes)} shapes repaired: {how}"


def _through(vertex_map: np.ndarray | None, idx: np.ndarray) -> np.ndarray:
    """Map input-file vertex indices to preprocessed indices (-1 stays -1)."""
    if vertex_map is None:
        return idx
    out = np.full(len(idx), -1, np.int64)
    ok = idx >= 0
    out[ok] = vertex_map[idx[ok]]
    return out


def _dist_scale(oracle: GeodesicOracle, shape: SpectralShape, mat: Path | None) -> float:
    """Factor that brings the oracle's distances to the unit-area shape (1 when computed here).

    ``dist/*.mat`` files are meant to hold distances on the unit-area shape, but some datasets
    ship them at the original scale: a few of its rows are compared with the heat method's, and
    the factor is 1 or ``sqrt(area)`` (:func:`~rfmnet.geometry.geodesics.dist_mat_scale`); a
    matrix at any other scale is an error naming the file.
    """
    if mat is None:
        return 1.0
    src = np.unique(np.linspace(0, shape.n_verts - 1, min(shape.n_verts, 4)).astype(np.int64))
    given = oracle.rows(src)
    ref = GeodesicOracle(shape.verts.astype(np.float64), shape.faces, method="heat").rows(src)
    factor = dist_mat_scale(given, ref, shape.area, mat, sources=src)
    if factor != 1.0:
        log.warning(
            "%s: distances are those of the shape at its file's scale (%.4g times those of the "
            "unit-area shape); rescaling them by sqrt(area)",
            mat,
            factor,
        )
    return factor
