"""Ground-truth correspondence files (``.vts``): one 1-based vertex index per line.

Row ``r`` of every shape's file is the same template point, so ``corres_M[r] <-> corres_N[r]``.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rfmnet.errors import CorrespondenceError


def read_vts(path: str | os.PathLike, n_verts: int) -> np.ndarray:
    """Read a ``.vts`` file and convert it to 0-based indices.

    Args:
        path: the file.
        n_verts: vertex count of the shape (as read from its file) to validate the range.

    Returns:
        ``[R]`` int64, 0-based.

    Raises:
        CorrespondenceError: unreadable file, non-integer entries, or indices outside
            ``1..n_verts``.
    """
    path = Path(path)
    try:
        text = path.read_text()
        values = np.array(text.split(), dtype=np.float64)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise CorrespondenceError(
            f"{path}: cannot read as a list of vertex indices ({exc})"
        ) from exc
    if values.size == 0:
        raise CorrespondenceError(f"{path}: empty correspondence file")
    if not np.all(np.isfinite(values)) or np.any(values != np.round(values)):
        raise CorrespondenceError(f"{path}: entries must be integers (1-based vertex indices)")
    lo_f, hi_f = float(values.min()), float(values.max())  # check before any integer cast
    if lo_f < 1 or hi_f > n_verts:
        lo, hi = f"{lo_f:.15g}", f"{hi_f:.15g}"
        hint = " (the file looks 0-based; .vts files are 1-based)" if lo_f == 0 else ""
        raise CorrespondenceError(
            f"{path}: indices range over [{lo}, {hi}] but the shape has {n_verts} vertices; "
            f"expected 1-based indices in [1, {n_verts}]{hint}"
        )
    return values.astype(np.int64) - 1


def check_row_counts(corres: dict[str, np.ndarray], dataset: str) -> None:
    """All ``.vts`` files of a dataset must have the same number of rows (one per template
    point); raise a ``CorrespondenceError`` naming the odd ones otherwise."""
    if not corres:
        return
    lengths = {name: len(c) for name, c in corres.items()}
    values, counts = np.unique(list(lengths.values()), return_counts=True)
    if len(values) > 1:
        # the most frequent length; on a tie the longest (a file cut short is the likely damage)
        common = int(max(zip(counts, values, strict=True))[1])
        odd = [f"{n} ({r} rows)" for n, r in lengths.items() if r != common][:5]
        raise CorrespondenceError(
            f"{dataset}: .vts files have different row counts (most have {common}); "
            f"mismatched: {', '.join(odd)}. Every row must be the same template point on all "
            "shapes: regenerate these files or remove the shapes"
        )
