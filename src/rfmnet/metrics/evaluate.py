"""Evaluating a pointwise-map predictor over the test pairs of a dataset."""

from __future__ import annotations

import logging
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


def evaluate_pairs(
    set_x: ShapeSet,
    set_y: ShapeSet,
    pairs: list[tuple[int, int]],
    predict: Predictor,
    norm: str = "sqrt_area",
    progress: bool = True,
    on_pair: Callable[[int, int, np.ndarray, np.ndarray], None] | None = None,
) -> GeodesicErrorAccumulator:
    """Mean geodesic error of ``predict`` over ``pairs``.

    Args:
        set_x: source shapes (with ground truth).
        set_y: target shapes (with ground truth).
        pairs: ``(i, j)`` index pairs.
        predict: the map to evaluate.
        norm: ``sqrt_area`` (shapes are unit-area, so 1) or ``diameter`` (of the target).
        progress: progress bar.
        on_pair: called as ``on_pair(i, j, p2p, errors)`` after each pair (e.g. to save maps).

    Returns:
        The per-pair errors; ``.summary(dataset, method)`` gives the dataset numbers.
    """
    from tqdm.auto import tqdm

    acc = GeodesicErrorAccumulator()
    for i, j in tqdm(pairs, desc="evaluating", disable=not progress, leave=False):
        p2p = np.asarray(predict(i, j), dtype=np.int64)
        cx, cy = set_x.pair_corres(i, set_y, j)
        oracle = set_y.oracle(j)
        scale = getattr(oracle, "scale", 1.0)
        div = normalization(norm, area=1.0, oracle=oracle) if norm == "diameter" else scale
        errors = pair_geodesic_errors(p2p, cx, cy, oracle, norm=div)
        acc.add(f"{set_x.names[i]}->{set_y.names[j]}", errors)
        if on_pair is not None:
            on_pair(i, j, p2p, errors)
    return acc
