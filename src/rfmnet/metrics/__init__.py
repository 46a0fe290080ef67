"""Evaluation metrics: mean geodesic error, PCK curves and result files."""

from rfmnet.metrics.geodesic_error import (
    NORMALIZATIONS,
    GeodesicErrorAccumulator,
    normalization,
    pair_geodesic_errors,
    valid_rows,
)
from rfmnet.metrics.pck import DEFAULT_THRESHOLDS, pck_auc, pck_curve
from rfmnet.metrics.report import SUMMARY_KEYS, write_pair_csv, write_summary

__all__ = [
    "DEFAULT_THRESHOLDS",
    "NORMALIZATIONS",
    "SUMMARY_KEYS",
    "GeodesicErrorAccumulator",
    "normalization",
    "pair_geodesic_errors",
    "pck_auc",
    "pck_curve",
    "valid_rows",
    "write_pair_csv",
    "write_summary",
]
