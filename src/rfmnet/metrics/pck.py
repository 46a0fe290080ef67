"""Percentage of correct keypoints (PCK): the cumulative distribution of geodesic errors.

``PCK(t)`` is the fraction of ground-truth rows whose normalized error is ``<= t``; the curve is
drawn for ``t`` in ``[0, 0.25]`` (errors as fractions of ``sqrt(area)``, not x 100). Its area,
divided by the threshold range, is a single number in ``[0, 1]`` (1 = every error is 0).
"""

from __future__ import annotations

import numpy as np

DEFAULT_THRESHOLDS = np.linspace(0.0, 0.25, 101)


def pck_curve(
    errors: np.ndarray, thresholds: np.ndarray = DEFAULT_THRESHOLDS
) -> tuple[np.ndarray, np.ndarray]:
    """Fraction of errors at or below each threshold.

    Args:
        errors: ``[R]`` normalized errors (not x 100), non-negative; ``inf`` counts as never
            correct.
        thresholds: ``[T]`` non-decreasing thresholds.

    Returns:
        ``(thresholds [T], fractions [T])``; ``fractions`` is non-decreasing, in ``[0, 1]``.
    """
    errors = np.asarray(errors, dtype=np.float64).reshape(-1)
    thresholds = np.asarray(thresholds, dtype=np.float64).reshape(-1)
    if errors.size == 0:
        raise ValueError("pck_curve needs at least one error")
    if np.isnan(errors).any():
        raise ValueError("errors contain NaN")
    if thresholds.size == 0 or np.any(np.diff(thresholds) < 0):
        raise ValueError("thresholds must be a non-empty, non-decreasing array")
    sorted_err = np.sort(errors)
    counts = np.searchsorted(sorted_err, thresholds, side="right")  # number of errors <= t
    return thresholds, counts / errors.size


def pck_auc(thresholds: np.ndarray, fractions: np.ndarray) -> float:
    """Area under a PCK curve divided by the threshold range (trapezoid rule), in ``[0, 1]``.

    Args:
        thresholds: ``[T]`` with ``T >= 2`` and ``thresholds[-1] > thresholds[0]``.
        fractions: ``[T]``.
    """
    t = np.asarray(thresholds, dtype=np.float64)
    f = np.asarray(fractions, dtype=np.float64)
    if t.shape != f.shape or t.size < 2 or not t[-1] > t[0]:
        raise ValueError("pck_auc needs >= 2 matching thresholds/fractions over a positive range")
    area = np.sum(np.diff(t) * 0.5 * (f[1:] + f[:-1]))  # trapezoid rule (numpy-version-proof)
    return float(area / (t[-1] - t[0]))
