"""Mean geodesic error of a pointwise map, the standard shape-correspondence benchmark metric.

For a pair (M, N), a predicted map ``T`` from vertices of M to vertices of N (``p2p [m]``) and
ground-truth rows ``r`` (``corres_M[r]`` on M corresponds to ``corres_N[r]`` on N), the error of
row ``r`` is ``e_r = d_N(T(corres_M[r]), corres_N[r]) / norm``, with ``norm = sqrt(area_N)`` (the
default; 1 for unit-area shapes) or the geodesic diameter of the source M (the paper's rule; of
the full shape when M is partial). Papers report ``100 * mean``.

Ground-truth indices are 0-based; ``-1`` marks a row with no correspondence (a template point
removed from a partial or remeshed shape). Such rows are skipped: they contribute to no mean,
median or PCK curve.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from rfmnet.errors import ConfigError, CorrespondenceError

NORMALIZATIONS = ("sqrt_area", "diameter")


class DistanceOracle(Protocol):
    """What the metric needs from a shape's geodesics (e.g. ``GeodesicOracle``)."""

    n_verts: int

    def distances(self, i: np.ndarray, j: np.ndarray) -> np.ndarray: ...

    def diameter(self) -> float: ...


def valid_rows(corres_x: np.ndarray, corres_y: np.ndarray) -> np.ndarray:
    """Mask ``[R]`` of the ground-truth rows present on both shapes (neither index is ``-1``)."""
    corres_x, corres_y = np.asarray(corres_x), np.asarray(corres_y)
    if corres_x.shape != corres_y.shape or corres_x.ndim != 1:
        raise CorrespondenceError(
            f"ground-truth correspondences must be two 1-D arrays of equal length, got shapes "
            f"{corres_x.shape} and {corres_y.shape}; every .vts of a dataset must have the same "
            "number of rows"
        )
    return (corres_x != -1) & (corres_y != -1)


def _check_index(name: str, idx: np.ndarray, n: int, what: str) -> None:
    if idx.size and (idx.min() < 0 or idx.max() >= n):
        raise CorrespondenceError(
            f"{name} holds indices in [{idx.min()}, {idx.max()}] but {what} has {n} vertices; "
            "indices must be 0-based (subtract 1 from .vts files) and -1 only for missing rows"
        )


def pair_geodesic_errors(
    p2p: np.ndarray,
    corres_x: np.ndarray,
    corres_y: np.ndarray,
    oracle_y: DistanceOracle,
    norm: float = 1.0,
) -> np.ndarray:
    """Per-row geodesic errors of one pair.

    Args:
        p2p: ``[m]`` predicted target vertex on Y for every vertex of X.
        corres_x: ``[R]`` ground-truth vertex on X of each row (0-based, ``-1`` = missing).
        corres_y: ``[R]`` ground-truth vertex on Y of each row (0-based, ``-1`` = missing).
        oracle_y: geodesic distances on Y (e.g. ``GeodesicOracle``).
        norm: divisor, see :func:`normalization`.

    Returns:
        ``[R']`` errors ``d_Y(p2p[corres_x[r]], corres_y[r]) / norm`` for the ``R' <= R`` rows
        where neither index is ``-1`` (in row order; see :func:`valid_rows`). Not multiplied by
        100.

    Raises:
        CorrespondenceError: mismatched lengths or out-of-range indices.
    """
    p2p = np.asarray(p2p)
    if p2p.ndim != 1 or not np.issubdtype(p2p.dtype, np.integer):
        raise CorrespondenceError(
            f"p2p must be a 1-D integer array [m], got shape {p2p.shape} dtype {p2p.dtype}"
        )
    if not (np.isfinite(norm) and norm > 0):
        raise ValueError(f"normalization must be a positive number, got {norm}")
    mask = valid_rows(corres_x, corres_y)
    cx = np.asarray(corres_x, dtype=np.int64)[mask]
    cy = np.asarray(corres_y, dtype=np.int64)[mask]
    _check_index("p2p", p2p, oracle_y.n_verts, "the target shape")
    _check_index("corres_x", cx, len(p2p), "the source shape (len(p2p))")
    _check_index("corres_y", cy, oracle_y.n_verts, "the target shape")
    return oracle_y.distances(p2p[cx].astype(np.int64), cy) / float(norm)


#: a pair whose mean error (x 100) is above this has failed (the field's "pairs above 10")
FAILED_PAIR = 10.0


#: a row is flipped when its error is above this (x 100, the run's normalization) and its
#: error against the mirrored ground truth is under half of it: the map landed on the wrong side
FLIPPED_ROW = 5.0
#: a pair is part-flipped when at least this share of its rows is flipped (a whole limb or the
#: upper body on the wrong side, while the pair's mean stays nearer the true ground truth)
PART_FLIPPED = 0.1


def flipped_rows(errors: np.ndarray, sym_errors: np.ndarray) -> float:
    """Share of the rows of a pair that are flipped (see :data:`FLIPPED_ROW`), from its row
    errors and its row errors against the mirrored ground truth (not x 100)."""
    errors, sym_errors = np.asarray(errors), np.asarray(sym_errors)
    if errors.size == 0:
        return 0.0
    return float(((100.0 * errors > FLIPPED_ROW) & (sym_errors < 0.5 * errors)).mean())


def _flipped(error, sym_error):
    """A symmetric flip: the map is nearer the mirrored ground truth than the true one."""
    return np.asarray(sym_error) < np.asarray(error)


#: the normalizations of the geodesic error (``norm=``)
NORMS = ("sqrt_area", "diameter")


def check_norm(norm: str) -> str:
    """``norm`` if it is one of :data:`NORMS`, else a :class:`ConfigError` saying which are."""
    if norm not in NORMS:
        raise ConfigError(f"norm={norm!r}: use one of {', '.join(NORMS)}")
    return norm


def normalization(
    kind: str = "sqrt_area", area: float | None = None, oracle: DistanceOracle | None = None
) -> float:
    """The divisor of the geodesic error.

    Args:
        kind: ``"sqrt_area"`` (``sqrt(area)``; 1 for unit-area shapes) or ``"diameter"``
            (``oracle.diameter()``, that shape's approximate geodesic diameter).
        area: target surface area, needed by ``"sqrt_area"``.
        oracle: geodesics of the shape whose diameter divides (the paper: the source), needed
            by ``"diameter"``.

    Returns:
        The positive divisor.
    """
    if kind == "sqrt_area":
        if area is None or not (np.isfinite(area) and area > 0):
            raise ValueError(f"normalization 'sqrt_area' needs a positive area, got {area}")
        return float(np.sqrt(area))
    if kind == "diameter":
        if oracle is None:
            raise ValueError("normalization 'diameter' needs a geodesic oracle")
        diam = float(oracle.diameter())
        if not (np.isfinite(diam) and diam > 0):
            raise ValueError(f"geodesic diameter is {diam}; cannot normalize by it")
        return diam
    raise ConfigError(
        f"unknown geodesic error normalization {kind!r}; use one of {', '.join(NORMALIZATIONS)}"
    )


@dataclass
class GeodesicErrorAccumulator:
    """Collects per-pair errors over a dataset and summarizes them.

    ``geo_err_mean`` is the mean over pairs of each pair's mean error (the benchmark convention;
    equal to the pooled mean when every pair has the same number of rows), ``geo_err_median``
    the median of all pooled row errors, both ``x 100``. The PCK curve uses the pooled errors.
    """

    names: list[str] = field(default_factory=list)
    errors: list[np.ndarray] = field(default_factory=list)
    timing: dict[str, float] = field(default_factory=dict)  # seconds, set by evaluate_pairs
    #: per pair, more mean errors (not x 100): under another normalization, by its name
    #: (``diameter`` / ``sqrt_area``), and ``sym``, against the left-right mirrored ground truth
    extras: list[dict[str, float]] = field(default_factory=list)
    #: per pair, the share of its rows that are flipped (:func:`flipped_rows`), ``None`` for a
    #: pair without mirrored ground truth on the same rows
    flipped: list[float | None] = field(default_factory=list)

    def add(
        self, name: str, errors: np.ndarray, sym_errors: np.ndarray | None = None, **extras: float
    ) -> float:
        """Record one pair's row errors ``[R']`` (not x 100), its row errors against the
        mirrored ground truth where the dataset has it (``sym_errors``: their mean becomes the
        ``sym`` extra, and, on the same rows, the pair's flipped share) and its ``extras``
        (mean errors, see :attr:`extras`); returns the pair's mean."""
        errors = np.asarray(errors, dtype=np.float64).reshape(-1)
        if errors.size == 0:
            raise CorrespondenceError(
                f"pair {name}: no ground-truth row is present on both shapes; check its .vts files"
            )
        if np.isnan(errors).any():
            raise ValueError(f"pair {name}: geodesic errors contain NaN")
        more = {k: float(v) for k, v in extras.items()}
        share = None
        if sym_errors is not None and len(sym_errors):
            sym_errors = np.asarray(sym_errors, dtype=np.float64).reshape(-1)
            more["sym"] = float(sym_errors.mean())
            if len(sym_errors) == len(errors):  # rows missing on one side only: no row match
                share = flipped_rows(errors, sym_errors)
        self.names.append(str(name))
        self.errors.append(errors)
        self.extras.append(more)
        self.flipped.append(share)
        return float(errors.mean())

    def extra_means(self, key: str) -> np.ndarray | None:
        """``[P]`` the per-pair ``extras[key]`` (not x 100), ``None`` unless every pair has it."""
        if not self.extras or any(key not in e for e in self.extras):
            return None
        return np.array([e[key] for e in self.extras], dtype=np.float64)

    def __len__(self) -> int:
        return len(self.errors)

    def pair_means(self) -> np.ndarray:
        """``[P]`` mean error of each pair, in insertion order (not x 100)."""
        return np.array([e.mean() for e in self.errors], dtype=np.float64)

    def pooled(self) -> np.ndarray:
        """All row errors of all pairs, concatenated (not x 100)."""
        if not self.errors:
            return np.zeros(0, dtype=np.float64)
        return np.concatenate(self.errors)

    def pair_rows(self) -> list[dict]:
        """One dict per pair for :func:`rfmnet.metrics.report.write_pair_csv`."""
        rows = []
        for n, e, more, share in zip(
            self.names, self.errors, self.extras, self.flipped, strict=True
        ):
            row = {
                "pair": n,
                "geo_err": 100.0 * float(e.mean()),
                "geo_err_median": 100.0 * float(np.median(e)),
                "n_rows": int(e.size),
            }
            for key, value in more.items():
                row[f"geo_err_{key}"] = 100.0 * value
            if "sym" in more:
                row["sym_flip"] = int(_flipped(float(e.mean()), more["sym"]))
            if share is not None:
                row["flipped_rows"] = share
            rows.append(row)
        return rows

    def summary(self, dataset: str, method: str, thresholds: np.ndarray | None = None) -> dict:
        """Dataset summary with the keys :func:`rfmnet.metrics.report.write_summary` requires.

        Args:
            dataset: dataset name (e.g. ``"FAUST_r"`` or ``"FAUST_r-on-SCAPE_r"``).
            method: method / run name.
            thresholds: PCK thresholds, default ``linspace(0, 0.25, 101)``.

        Returns:
            ``{geo_err_mean, geo_err_median, n_pairs, n_rows, dataset, method, pck_auc,
            n_pairs_above_10, worst_pair}``, plus ``geo_err_mean_<norm>`` for another
            normalization and ``n_sym_flips``, ``flipped_rows_mean`` (the mean share of flipped
            rows) and ``n_pairs_part_flipped`` (pairs with at least :data:`PART_FLIPPED` of
            their rows flipped) when every pair has those extras.
        """
        from rfmnet.metrics.pck import DEFAULT_THRESHOLDS, pck_auc, pck_curve

        if not self.errors:
            raise ValueError("no pair was added; nothing to summarize")
        pooled = self.pooled()
        t, f = pck_curve(pooled, DEFAULT_THRESHOLDS if thresholds is None else thresholds)
        means = self.pair_means()
        out = {
            "dataset": dataset,
            "method": method,
            "geo_err_mean": 100.0 * float(means.mean()),
            "geo_err_median": 100.0 * float(np.median(pooled)),
            "n_pairs": len(self.errors),
            "n_rows": int(pooled.size),
            "pck_auc": pck_auc(t, f),
            "n_pairs_above_10": int((100.0 * means > FAILED_PAIR).sum()),
            "worst_pair": 100.0 * float(means.max()),
        }
        for norm in NORMS:
            other = self.extra_means(norm)
            if other is not None:
                out[f"geo_err_mean_{norm}"] = 100.0 * float(other.mean())
        sym = self.extra_means("sym")
        if sym is not None:
            out["n_sym_flips"] = int(_flipped(means, sym).sum())
        if self.flipped and all(share is not None for share in self.flipped):
            part = np.array(self.flipped, dtype=np.float64)
            out["flipped_rows_mean"] = float(part.mean())
            out["n_pairs_part_flipped"] = int((part >= PART_FLIPPED).sum())
        return out
