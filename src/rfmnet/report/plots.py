"""Figures of a sweep, rendered off-screen (matplotlib's Agg canvas, no pyplot state):

- ``plot_training_loss``: training loss averaged per 50 iterations (Fig. 10);
- ``plot_val_error``: validation geodesic error against iterations (Fig. 11);
- ``plot_error_against``: test error against k or against L (Fig. 12);
- ``plot_pck_curves``: PCK curves of every row on one test setting.

Each line is one row of the ``ResultTable`` (a method), averaged over its runs (seeds), with the
standard deviation over seeds shaded or as error bars.
"""

from __future__ import annotations

import io
import logging
import os
import warnings
from pathlib import Path

import numpy as np

from rfmnet.atomic import atomic_write_bytes
from rfmnet.report.runs import Curve
from rfmnet.report.tables import KEY_LABELS, ResultTable, setting_label, value_text

log = logging.getLogger(__name__)


def binned_mean(curve: Curve, every: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Average of a per-step curve over consecutive blocks of ``every`` iterations.

    Block ``b`` holds steps ``[b * every, (b + 1) * every)`` and is plotted at iteration
    ``(b + 1) * every``; blocks without a finite value are dropped.

    Args:
        curve: ``steps [T]``, ``values [T]``.
        every: block length in iterations (the paper: 50).

    Returns:
        ``(iterations [B], means [B])``.
    """
    if every < 1:
        raise ValueError(f"every={every}; the block length must be >= 1")
    ok = np.isfinite(curve.values)
    steps, values = curve.steps[ok], curve.values[ok]
    if steps.size == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.float64)
    blocks = steps // every
    uniq, inverse = np.unique(blocks, return_inverse=True)
    sums = np.bincount(inverse, weights=values)
    counts = np.bincount(inverse)
    return (uniq + 1) * every, sums / counts


def mean_over_runs(
    curves: list[tuple[np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and standard deviation (``ddof=0``) of several curves at every x any of them has.

    Args:
        curves: ``(x [T_i], y [T_i])`` per run.

    Returns:
        ``(x [T], mean [T], std [T])`` over the union of the x values; at an x only some runs
        have, the statistics use those runs.
    """
    curves = [(np.asarray(x), np.asarray(y, np.float64)) for x, y in curves if len(x)]
    if not curves:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    xs = np.unique(np.concatenate([x for x, _ in curves]))
    grid = np.full((len(curves), len(xs)), np.nan)
    for i, (x, y) in enumerate(curves):
        grid[i, np.searchsorted(xs, x)] = y
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # columns of NaN only
        return xs, np.nanmean(grid, axis=0), np.nanstd(grid, axis=0)


def _figure(figsize=(6.4, 4.4), dpi: int = 120):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi)
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot(1, 1, 1)


def _save(fig, path: str | os.PathLike) -> Path:
    path = Path(path)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    atomic_write_bytes(path, buf.getvalue())
    return path


def _log_scale_if_wide(ax, values: list[np.ndarray]) -> None:
    v = np.concatenate([x[np.isfinite(x)] for x in values]) if values else np.zeros(0)
    if v.size and v.min() > 0 and v.max() / v.min() > 100:
        ax.set_yscale("log")


def plot_training_loss(table: ResultTable, path: str | os.PathLike, every: int = 50) -> Path | None:
    """Training loss averaged per ``every`` iterations, one line per row (mean over seeds,
    shaded ± std). Returns the PNG path, or ``None`` when no run logged ``train/loss``."""
    fig, ax = _figure()
    drawn = []
    for row in table.rows:
        x, m, s = mean_over_runs([binned_mean(r.train_loss, every) for r in row.runs])
        if not len(x):
            continue
        line = ax.plot(x, m, marker="o", markersize=2.5, label=table.label(row))[0]
        ax.fill_between(x, m - s, m + s, color=line.get_color(), alpha=0.2, linewidth=0)
        drawn.append(m)
    if not drawn:
        log.info("no run logged train/loss; no training-loss plot")
        return None
    _log_scale_if_wide(ax, drawn)
    ax.set_xlabel("iteration")
    ax.set_ylabel(f"training loss (mean per {every} iterations)")
    ax.set_title("Training loss")
    ax.grid(True, alpha=0.4)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_val_error(table: ResultTable, path: str | os.PathLike) -> Path | None:
    """Validation geodesic error (x 100) against iterations, one line per row (mean over
    seeds, shaded ± std). ``None`` when no run logged ``val/geo_err``."""
    fig, ax = _figure()
    drawn = 0
    for row in table.rows:
        x, m, s = mean_over_runs([(r.val_error.steps, r.val_error.values) for r in row.runs])
        if not len(x):
            continue
        line = ax.plot(x, m, marker="o", markersize=3, label=table.label(row))[0]
        ax.fill_between(x, m - s, m + s, color=line.get_color(), alpha=0.2, linewidth=0)
        drawn += 1
    if not drawn:
        log.info("no run logged val/geo_err; no validation-error plot")
        return None
    ax.set_xlabel("iteration")
    ax.set_ylabel("validation geodesic error (×100)")
    ax.set_title("Validation error during training")
    ax.grid(True, alpha=0.4)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_error_against(table: ResultTable, key: str, path: str | os.PathLike) -> Path | None:
    """Test error (mean ± std over seeds) against a numeric row key (``k``, ``fmap.n_scales``):
    one line per value of the other row keys and per test setting. ``None`` when ``key`` is not
    a row key or no row has a test result."""
    if key not in table.keys:
        return None
    others = [k for k in table.keys if k != key]
    series: dict[str, list[tuple[float, float, float]]] = {}
    for row in table.rows:
        x = row.values[key]
        if isinstance(x, bool) or not isinstance(x, int | float):
            continue  # e.g. no L for a row without wavelets
        for setting in table.settings:
            st = row.stats(setting)
            if st.n == 0:
                continue
            name = ", ".join(value_text(k, row.values[k]) for k in others)
            if len(table.settings) > 1:
                name = f"{name}, {setting_label(setting)}" if name else setting_label(setting)
            std = 0.0 if st.n < 2 else st.std
            series.setdefault(name or "test", []).append((float(x), st.mean, std))
    if not series:
        log.info("no test results; no error-against-%s plot", key)
        return None
    fig, ax = _figure()
    for name, points in series.items():
        points.sort()
        x, m, s = (np.array(v) for v in zip(*points, strict=True))
        ax.errorbar(x, m, yerr=s, marker="o", capsize=3, label=name)
    label = KEY_LABELS.get(key, key)
    ax.set_xlabel(label)
    ax.set_ylabel("mean geodesic error (×100)")
    ax.set_title(f"Test error against {label}")
    ax.grid(True, alpha=0.4)
    ax.legend(fontsize=8)
    return _save(fig, path)


def plot_pck_curves(table: ResultTable, setting: str, path: str | os.PathLike) -> Path | None:
    """PCK curves on one test setting, one per row (fractions averaged over seeds; curves on
    other thresholds are interpolated onto the first run's). ``None`` without any ``pck.csv``."""
    from rfmnet.viz.plots import plot_pck

    curves = {}
    for row in table.rows:
        pcks = [r.tests[setting].pck for r in row.runs if setting in r.tests]
        pcks = [p for p in pcks if p is not None]
        if not pcks:
            continue
        t0 = pcks[0][0]
        f = np.mean([np.interp(t0, t, f) for t, f in pcks], axis=0)
        curves[table.label(row)] = (t0, f)
    if not curves:
        log.info("no pck.csv for %s; no PCK plot", setting)
        return None
    plot_pck(path, curves, title=f"PCK on {setting_label(setting)}")
    return Path(path)
