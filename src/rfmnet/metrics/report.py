"""Writing evaluation results: one CSV row per pair and a JSON summary per run (both atomic)."""

from __future__ import annotations

import csv
import io
import json
import math
import os
from pathlib import Path

import numpy as np

from rfmnet.atomic import atomic_write_text

SUMMARY_KEYS = ("geo_err_mean", "geo_err_median", "n_pairs", "dataset", "method", "pck_auc")


def _plain(value):
    """numpy scalars/arrays to Python values; non-finite floats to ``None`` (valid JSON)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def setting_name(train_name: str, test_name: str) -> str:
    """A test setting's name: ``"A"`` when a model is tested on its training data, else
    ``"A-on-B"`` (``A`` may name several sets: ``FAUST_r+SCAPE_r-on-SCAPE_r``)."""
    return test_name if test_name == train_name else f"{train_name}-on-{test_name}"


def write_pair_csv(path: str | os.PathLike, rows: list[dict]) -> None:
    """Write one CSV line per pair.

    Columns are the union of the rows' keys, in first-seen order; a missing value is empty.

    Args:
        path: destination ``.csv``.
        rows: one dict per pair, e.g. ``{"pair": "tr_reg_080-tr_reg_081", "geo_err": 1.3}``.
    """
    columns: list[str] = []
    for row in rows:
        columns.extend(k for k in row if k not in columns)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _plain(v) for k, v in row.items()})
    atomic_write_text(Path(path), buf.getvalue())


def write_summary(path: str | os.PathLike, summary: dict) -> None:
    """Write a run's summary as JSON.

    Args:
        path: destination ``.json``.
        summary: must hold ``geo_err_mean`` and ``geo_err_median`` (both x 100), ``n_pairs``,
            ``dataset``, ``method`` and ``pck_auc``; other keys are kept. NaN/inf become ``null``.

    Raises:
        ValueError: a required key is missing.
    """
    missing = [k for k in SUMMARY_KEYS if k not in summary]
    if missing:
        raise ValueError(
            f"summary lacks the required keys {missing}; every summary must hold "
            f"{', '.join(SUMMARY_KEYS)} (GeodesicErrorAccumulator.summary() builds them)"
        )
    text = json.dumps(_plain(summary), indent=2, allow_nan=False)
    atomic_write_text(Path(path), text + "\n")
