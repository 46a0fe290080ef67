"""Evaluation plots, rendered off-screen (matplotlib's Agg canvas, no pyplot global state)."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np

from rfmnet.atomic import atomic_write_bytes
from rfmnet.text import printable


def plot_pck(
    path_png: str | os.PathLike,
    curves: dict[str, tuple[np.ndarray, np.ndarray]],
    title: str = "PCK: fraction of correspondences within a geodesic error",
    xlabel: str = "geodesic error threshold (fraction of sqrt(area))",
    dpi: int = 120,
) -> None:
    """Plot PCK curves, one per method, into a PNG (written atomically).

    Args:
        path_png: destination ``.png``.
        curves: ``label -> (thresholds [T], fractions [T])`` as returned by
            :func:`rfmnet.metrics.pck.pck_curve`.
        title: figure title.
        xlabel: x-axis label (change it when errors are normalized by the diameter).
        dpi: resolution.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not curves:
        raise ValueError("plot_pck needs at least one curve")
    fig = Figure(figsize=(6.0, 4.5), dpi=dpi)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for label, (t, f) in curves.items():
        t, f = np.asarray(t, dtype=np.float64), np.asarray(f, dtype=np.float64)
        if t.shape != f.shape:
            raise ValueError(f"curve {label!r}: thresholds {t.shape} != fractions {f.shape}")
        ax.plot(t, 100.0 * f, label=str(label), linewidth=1.8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("correspondences (%)")
    ax.set_title(printable(title))
    ax.set_ylim(0, 100)
    ax.set_xlim(left=0)
    ax.grid(True, alpha=0.4)
    ax.legend(loc="lower right")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(Path(path_png), buf.getvalue())
