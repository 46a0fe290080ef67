"""Evaluating a pointwise-map predictor over the test pairs of a dataset."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np

from rfmnet.data.shapeset import ShapeSet
from rfmnet.metrics.geodesic_error import (
    GeodesicErrorAccumulator,
    normalization,
    pair_geodesic_errors,
)

log = logging.getLogger(__name__)

#: ``predict(i, j) -> p2p [m]``: for every vertex of ``set_x[i]`` a vertex of ``set_y[j]``
Predictor = Callable[[int, int], np.ndarray]


def row_subset(n_rows: int, rows: int | None, seed: int = 0) -> np.ndarray | None:
    """Indices ``[r]`` of a seeded subset of ``rows`` of ``n_rows`` ground-truth rows (sorted),
    or ``None`` for all rows. The same ``(n_rows, rows, seed)`` always gives the same subset, so
    every pair of a dataset is scored on the same template points."""
    if rows is None:
        return None
    rows = int(rows)
    if rows <= 0:
        raise ValueError(f"eval.rows={rows}: must be a positive number of rows, or null for all")
    if rows >= n_rows:
        return None
    rng = np.random.default_rng([int(seed), int(n_rows)])
    return np.sort(rng.choice(n_rows, size=rows, replace=False))


def evaluate_pairs(
    set_x: ShapeSet,
    set_y: ShapeSet,
    pairs: list[tuple[int, int]],
    predict: Predictor,
    norm: str = "sqrt_area",
    progress: bool = True,
    on_pair: Callable[[int, int, np.ndarray, np.ndarray], None] | None = None,
    rows: int | None = None,
    rows_seed: int = 0,
) -> GeodesicErrorAccumulator:
    """Mean geodesic error of ``predict`` over ``pairs``.

    The time spent predicting, in geodesics (rows computed or loaded) and in the rest is logged
    once at the end and kept in the returned accumulator's ``timing``.

    Args:
        set_x: source shapes (with ground truth).
        set_y: target shapes (with ground truth).
        pairs: ``(i, j)`` index pairs.
        predict: the map to evaluate.
        norm: ``sqrt_area`` (shapes are unit-area, so 1) or ``diameter`` (of the target).
        progress: progress bar.
        on_pair: called as ``on_pair(i, j, p2p, errors)`` after each pair (e.g. to save maps).
        rows: score only a seeded subset of this many ground-truth rows per pair (quick looks;
            ``None``: all rows). See :func:`row_subset`.
        rows_seed: seed of that subset.

    Returns:
        The per-pair errors; ``.summary(dataset, method)`` gives the dataset numbers.
    """
    from tqdm.auto import tqdm

    acc = GeodesicErrorAccumulator()
    t_predict = t_geo = 0.0
    subsets: dict[int, np.ndarray | None] = {}
    t0 = time.perf_counter()
    for i, j in tqdm(pairs, desc="evaluating", disable=not progress, leave=False):
        t = time.perf_counter()
        p2p = np.asarray(predict(i, j), dtype=np.int64)
        t_predict += time.perf_counter() - t
        t = time.perf_counter()
        cx, cy = set_x.pair_corres(i, set_y, j)
        if len(cx) not in subsets:  # the same rows for every pair of a row count
            subsets[len(cx)] = row_subset(len(cx), rows, rows_seed)
        sel = subsets[len(cx)]
        if sel is not None:
            cx, cy = cx[sel], cy[sel]
        oracle = set_y.oracle(j)
        scale = getattr(oracle, "scale", 1.0)
        div = normalization(norm, area=1.0, oracle=oracle) if norm == "diameter" else scale
        errors = pair_geodesic_errors(p2p, cx, cy, oracle, norm=div)
        t_geo += time.perf_counter() - t
        acc.add(f"{set_x.names[i]}->{set_y.names[j]}", errors)
        if on_pair is not None:
            on_pair(i, j, p2p, errors)
    total = time.perf_counter() - t0
    n = max(len(pairs), 1)
    acc.timing = {
        "eval_s": total,
        "eval_s_per_pair": total / n,
        "predict_s": t_predict,
        "geodesics_s": t_geo,
        "other_s": total - t_predict - t_geo,
    }
    log.info(
        "%d pairs in %.1f s (%.3f s per pair): predictions %.1f s, geodesic errors %.1f s "
        "(rows computed or loaded once per target shape), the rest %.1f s",
        len(pairs),
        total,
        total / n,
        t_predict,
        t_geo,
        total - t_predict - t_geo,
    )
    return acc
