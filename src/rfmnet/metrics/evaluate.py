"""Evaluating a pointwise-map predictor over the test pairs of a dataset.

:func:`evaluate_pairs` scores a predictor on index pairs of two shape sets; :func:`evaluate_with`
runs it over a data module's test pairs and writes the result files into ``out_dir``:
``pairs.csv`` (one row per pair), ``summary.json``, ``pck.png``, ``pck.csv`` (the pooled PCK
curve), and optionally ``maps/*.txt`` and ``color_transfer/*.png``. Any predictor works: a
trained model's (:func:`rfmnet.evaluation.evaluate_model`) or a baseline's
(:func:`rfmnet.baselines.baseline_predictor`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rfmnet.data.shapeset import ShapeSet
from rfmnet.errors import ConfigError
from rfmnet.metrics.geodesic_error import (
    GeodesicErrorAccumulator,
    check_norm,
    normalization,
    pair_geodesic_errors,
)
from rfmnet.metrics.pck import pck_curve
from rfmnet.metrics.report import setting_name, write_pair_csv, write_summary
from rfmnet.viz.plots import plot_pck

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
        norm: ``sqrt_area`` (shapes are unit-area, so 1) or ``diameter`` (the source's geodesic
            diameter, as the paper normalizes; the full shape's when the source is partial).
        progress: progress bar.
        on_pair: called as ``on_pair(i, j, p2p, errors)`` after each pair (e.g. to save maps).
        rows: score only a seeded subset of this many ground-truth rows per pair (quick looks;
            ``None``: all rows). See :func:`row_subset`.
        rows_seed: seed of that subset.

    Returns:
        The per-pair errors; ``.summary(dataset, method)`` gives the dataset numbers.
    """
    from tqdm.auto import tqdm

    check_norm(norm)
    acc = GeodesicErrorAccumulator()
    t_predict = t_geo = 0.0
    subsets: dict[int, np.ndarray | None] = {}
    t0 = time.perf_counter()
    for i, j in tqdm(pairs, desc="evaluating", disable=not progress, leave=False):
        t = time.perf_counter()
        p2p = np.asarray(predict(i, j), dtype=np.int64)
        t_predict += time.perf_counter() - t
        t = time.perf_counter()
        errors, extras = _pair_errors(set_x, set_y, i, j, p2p, norm, subsets, rows, rows_seed)
        t_geo += time.perf_counter() - t
        acc.add(f"{set_x.names[i]}->{set_y.names[j]}", errors, **extras)
        if on_pair is not None:
            on_pair(i, j, p2p, errors)
    acc.timing = _timing(len(pairs), time.perf_counter() - t0, t_predict, t_geo)
    return acc


def _pair_errors(
    set_x: ShapeSet,
    set_y: ShapeSet,
    i: int,
    j: int,
    p2p: np.ndarray,
    norm: str,
    subsets: dict[int, np.ndarray | None],
    rows: int | None,
    rows_seed: int,
) -> tuple[np.ndarray, dict]:
    """``([r] errors, extras)``: the normalized geodesic errors of the map ``p2p [m]`` of pair
    ``(i, j)`` on its ground-truth rows (their seeded subset, drawn once per row count into
    ``subsets``), and the keyword arguments of ``GeodesicErrorAccumulator.add``: the pair's mean
    error under the other normalization (keyed by its name) and its row errors against the
    mirrored ground truth (``sym_errors``, where the dataset has it)."""
    cx, cy = set_x.pair_corres(i, set_y, j)
    cy_sym = set_x.pair_corres_sym(i, set_y, j)
    if len(cx) not in subsets:  # the same rows for every pair of a row count
        subsets[len(cx)] = row_subset(len(cx), rows, rows_seed)
    sel = subsets[len(cx)]
    if sel is not None:
        cx, cy = cx[sel], cy[sel]
        cy_sym = None if cy_sym is None else cy_sym[sel]
    oracle = set_y.oracle(j)
    # the diameter is the source's (the paper's rule), the full shape's for a partial source
    source = oracle if set_x.partial_of is not None else set_x.oracle(i)
    div = _divisor(norm, oracle, source)
    errors = pair_geodesic_errors(p2p, cx, cy, oracle, norm=div)
    other = "diameter" if norm == "sqrt_area" else "sqrt_area"
    extras = (
        {other: float(errors.mean()) * div / _divisor(other, oracle, source)} if len(errors) else {}
    )
    if cy_sym is not None and len(errors):
        extras["sym_errors"] = pair_geodesic_errors(p2p, cx, cy_sym, oracle, norm=div)
    return errors, extras


def _divisor(norm: str, oracle, source) -> float:
    """The divisor of the errors measured on a target (in the units of its ``oracle``):
    ``sqrt(area)`` (1 on the unit-area shape, times the ``dist/*.mat`` scale of the oracle), or
    the geodesic diameter of ``source`` (the source shape's oracle), brought from the source's
    units into the target's through the unit-area shapes both are normalized to."""
    scale = getattr(oracle, "scale", 1.0)
    if norm == "diameter":
        diam = normalization("diameter", area=1.0, oracle=source)
        return diam / getattr(source, "scale", 1.0) * scale
    return scale


def _timing(n_pairs: int, total: float, t_predict: float, t_geo: float) -> dict[str, float]:
    """The seconds of an evaluation (in all, per pair, predicting, geodesics, the rest), logged
    in one line."""
    n = max(n_pairs, 1)
    log.info(
        "%d pairs in %.1f s (%.3f s per pair): predictions %.1f s, geodesic errors %.1f s "
        "(rows computed or loaded once per target shape), the rest %.1f s",
        n_pairs,
        total,
        total / n,
        t_predict,
        t_geo,
        total - t_predict - t_geo,
    )
    return {
        "eval_s": total,
        "eval_s_per_pair": total / n,
        "predict_s": t_predict,
        "geodesics_s": t_geo,
        "other_s": total - t_predict - t_geo,
    }


def evaluation_pairs(dm):
    """``(set_x, set_y, pairs)`` of ``dm``'s test pairs (after ``dm.setup("test")``).

    Raises:
        ConfigError: no test pairs, or a test shape without ground truth.
    """
    pairs_ds = dm.test_pairs()
    set_x, set_y, pairs = pairs_ds.set_x, pairs_ds.set_y, pairs_ds.pairs
    if not pairs:
        raise ConfigError(f"{dm.test_name}: no test pairs (is the test split a single shape?)")
    if not (set_x.has_corres and set_y.has_corres):
        raise ConfigError(
            f"{dm.test_name}: evaluation needs ground truth (corres/*.vts) for every test shape"
        )
    return set_x, set_y, pairs


def evaluate_with(
    predict: Predictor,
    dm,
    out_dir: Path,
    method: str,
    norm: str = "sqrt_area",
    progress: bool = True,
    save_maps: bool = False,
    n_color_pairs: int = 0,
    rows: int | None = None,
    rows_seed: int = 0,
    extra=None,
) -> dict:
    """Run ``predict`` over the test pairs of ``dm`` and write the result files.

    Args:
        predict: ``predict(i, j) -> p2p [m]`` (a vertex of ``set_y[j]`` for each of ``set_x[i]``).
        dm: a data module after ``setup("test")``.
        out_dir: where the result files go.
        method: the method's name in the summary, the plots and the log.
        norm: ``sqrt_area`` or ``diameter`` (see :func:`evaluate_pairs`).
        progress: progress bar.
        save_maps: also write ``maps/<x>-<y>.txt`` (1-based target vertex per source vertex).
        n_color_pairs: color-transfer PNGs of this many evenly spaced pairs.
        rows: score a seeded subset of this many ground-truth rows per pair (``None``: all);
            ``summary.json`` says which (``eval_rows``, ``eval_rows_seed``).
        rows_seed: seed of that subset.
        extra: ``extra() -> dict``, called after the predictions: more summary entries.

    Returns:
        The summary dict (also written to ``summary.json``).
    """
    check_norm(norm)  # before any file is written
    out_dir.mkdir(parents=True, exist_ok=True)
    set_x, set_y, pairs = evaluation_pairs(dm)
    on_pair = _pair_writer(out_dir, set_x, set_y, pairs, method, save_maps, n_color_pairs)
    acc = evaluate_pairs(
        set_x,
        set_y,
        pairs,
        predict,
        norm=norm,
        progress=progress,
        on_pair=on_pair,
        rows=rows,
        rows_seed=rows_seed,
    )
    setting = setting_name(dm.train_name, dm.test_name)
    summary = _summary(acc, dm, method, setting, norm, rows, rows_seed, extra)
    _write_results(out_dir, acc, summary, method, setting)
    log.info(
        "%s on %s: mean geodesic error %.2f (x100, %s), %d pairs; results in %s",
        method,
        setting,
        summary["geo_err_mean"],
        norm,
        summary["n_pairs"],
        out_dir,
    )
    return summary


def _pair_writer(
    out_dir: Path,
    set_x: ShapeSet,
    set_y: ShapeSet,
    pairs: list[tuple[int, int]],
    method: str,
    save_maps: bool,
    n_color_pairs: int,
) -> Callable[[int, int, np.ndarray, np.ndarray], None]:
    """The ``on_pair(i, j, p2p, errors)`` of :func:`evaluate_pairs` that writes
    ``maps/<x>-<y>.txt`` (with ``save_maps``) and the color-transfer PNGs of ``n_color_pairs``
    evenly spaced pairs."""
    maps_dir = out_dir / "maps" if save_maps else None
    color_pairs = set(pairs[:: max(1, len(pairs) // max(n_color_pairs, 1))][:n_color_pairs])

    def on_pair(i, j, p2p, errors):
        name = f"{set_x.names[i]}-{set_y.names[j]}"
        if maps_dir is not None:
            maps_dir.mkdir(exist_ok=True)
            np.savetxt(maps_dir / f"{name}.txt", p2p + 1, fmt="%d")
        if (i, j) in color_pairs:
            from rfmnet.viz.color_transfer import plot_color_transfer

            plot_color_transfer(
                out_dir / "color_transfer" / f"{name}.png",
                set_x[i],
                set_y[j],
                p2p,
                title=f"{method}: {name} (error {100 * errors.mean():.2f})",
            )

    return on_pair


def _summary(
    acc: GeodesicErrorAccumulator,
    dm,
    method: str,
    setting: str,
    norm: str,
    rows: int | None,
    rows_seed: int,
    extra,
) -> dict:
    """The summary of an evaluation: the accumulator's numbers, the datasets and setting, the
    scored rows, the rounded timings, then the ``extra()`` entries."""
    summary = acc.summary(dataset=dm.test_name, method=method)
    # the data module's training set; a model's evaluation replaces it with the model's own
    # (``extra``), a method without training has none
    summary.update({"train_dataset": dm.train_name, "setting": setting, "norm": norm})
    summary.update({"eval_rows": "all" if rows is None else int(rows)})
    if rows is not None:
        summary["eval_rows_seed"] = int(rows_seed)
    summary.update({k: round(v, 3) for k, v in acc.timing.items()})
    if extra is not None:
        summary.update(extra())
    return summary


def _write_results(
    out_dir: Path, acc: GeodesicErrorAccumulator, summary: dict, method: str, setting: str
) -> None:
    """``pairs.csv``, ``summary.json``, ``pck.png`` and ``pck.csv`` (the pooled PCK curve)."""
    write_pair_csv(out_dir / "pairs.csv", acc.pair_rows())
    write_summary(out_dir / "summary.json", summary)
    thresholds, fractions = pck_curve(acc.pooled())
    plot_pck(out_dir / "pck.png", {method: (thresholds, fractions)}, title=f"PCK on {setting}")
    pck_rows = [
        {"threshold": float(t), "fraction": float(f)}
        for t, f in zip(thresholds, fractions, strict=True)
    ]
    write_pair_csv(out_dir / "pck.csv", pck_rows)  # the pooled PCK curve, for reports
