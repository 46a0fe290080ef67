"""Evaluating a trained model or a baseline on the test pairs of a data module.

The library layer under ``eval.py`` (:mod:`rfmnet.cli.evaluate`, which reads the Hydra config),
the test after training (:mod:`rfmnet.cli.train`) and the evaluation of finished runs on other
test sets (:mod:`rfmnet.report.crosseval`). Every evaluation writes into ``out_dir``:
``pairs.csv`` (one row per pair), ``summary.json``, ``pck.png``, ``pck.csv`` (the pooled PCK
curve), and optionally ``maps/*.txt`` and ``color_transfer/*.png``.

Example::

    from rfmnet.lit.predict import load_model

    model = load_model("outputs/.../last.ckpt")
    summary = evaluate_model_on_data(model, data_cfg, Path("eval_out"))
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, open_dict

from rfmnet.baselines import ground_truth_p2p, zoomout_baseline
from rfmnet.cli.builders import build_datamodule
from rfmnet.errors import ConfigError
from rfmnet.metrics import pck_curve, write_pair_csv, write_summary
from rfmnet.metrics.evaluate import Predictor, evaluate_pairs
from rfmnet.viz.plots import plot_pck

log = logging.getLogger(__name__)

__all__ = [
    "baseline_predictor",
    "data_for_model",
    "evaluate_model",
    "evaluate_model_on_data",
    "evaluate_with",
    "evaluation_pairs",
]


def evaluate_model_on_data(model, data_cfg: DictConfig, out_dir: Path, **kwargs) -> dict:
    """Evaluate a loaded ``RFMNetModule`` on the test split of a data config.

    The data module is built from ``data_cfg`` with the model's ``k`` and input descriptor (see
    :func:`data_for_model`); ``kwargs`` are those of :func:`evaluate_model`.

    Returns:
        The summary dict.
    """
    dm = build_datamodule(data_for_model(data_cfg, model))
    dm.setup("test")
    return evaluate_model(model, dm, out_dir, **kwargs)


def evaluate_model(
    model,
    dm,
    out_dir: Path,
    method: str = "rfmnet",
    norm: str = "sqrt_area",
    progress: bool = True,
    save_maps: bool = False,
    n_color_pairs: int = 3,
    rows: int | None = None,
    rows_seed: int = 0,
    tta=None,
) -> dict:
    """Evaluate a trained ``RFMNetModule`` on ``dm``'s test pairs (see :func:`evaluate_with`).

    Args:
        tta: a :class:`~rfmnet.lit.adapt.TTAConfig`: adapt the model at test time first
            (``refine=tta``; the per-step losses go to ``tta_losses.csv``, the settings and the
            adaptation time per pair to the summary); ``None``: predict with the model as is.
        Others: see :func:`evaluate_with`.
    """
    from rfmnet.lit.predict import checkpoint_predictor, tta_predictor

    set_x, set_y, pairs = evaluation_pairs(dm)
    if tta is None:
        predict = checkpoint_predictor(None, dm, set_x, set_y, model=model)
        extra = None
    else:
        predict = tta_predictor(model, dm, set_x, set_y, pairs, tta)

        def extra() -> dict:
            return _tta_summary(predict.records, tta, out_dir, len(pairs))

    return evaluate_with(
        predict,
        dm,
        out_dir,
        method,
        norm,
        progress,
        save_maps,
        n_color_pairs,
        rows,
        rows_seed,
        extra=extra,
    )


def _tta_summary(records: list[dict], tta, out_dir: Path, n_pairs: int) -> dict:
    """Write ``tta_losses.csv`` (one row per adaptation step) and return the summary's
    ``tta_*`` entries: the settings, the adaptation time (per pair) and the mean first and last
    step losses."""
    rows = [
        {"adaptation": r["label"], "step": s, "loss": loss}
        for r in records
        for s, loss in enumerate(r["losses"])
    ]
    write_pair_csv(out_dir / "tta_losses.csv", rows)
    seconds = sum(r["seconds"] for r in records)
    first = [r["losses"][0] for r in records if r["losses"]]
    last = [r["losses"][-1] for r in records if r["losses"]]
    return {
        "tta": dataclasses.asdict(tta),
        "tta_s": round(seconds, 3),
        "tta_s_per_pair": round(seconds / max(n_pairs, 1), 3),
        "tta_loss_first": float(np.mean(first)) if first else None,
        "tta_loss_last": float(np.mean(last)) if last else None,
    }


def data_for_model(data_cfg: DictConfig, model) -> DictConfig:
    """A copy of the data config with what the model decides (a checkpoint's network only works
    with its own inputs): ``k``, ``feature``, ``preprocess.k >= k``, ``preprocess.shot`` for SHOT
    and ``preprocess.mesh_normals`` (see :func:`model_mesh_normals`)."""
    data_cfg = data_cfg.copy()
    with open_dict(data_cfg):
        data_cfg.k = model.k
        data_cfg.feature = model.feature
        data_cfg.preprocess.k = max(int(data_cfg.preprocess.k), model.k)
        if model.feature == "shot":
            data_cfg.preprocess.shot = True
        normals = model_mesh_normals(model)
        if normals is not None:
            if data_cfg.preprocess.get("mesh_normals", normals) != normals:
                log.info(
                    "mesh normals: %s (the model was trained with them), not data's %s",
                    normals,
                    data_cfg.preprocess.mesh_normals,
                )
            data_cfg.preprocess.mesh_normals = normals
    return data_cfg


def model_mesh_normals(model) -> str | None:
    """The mesh-normal weighting a model was trained with: its stored
    ``data.preprocess.mesh_normals``, ``"area"`` for a checkpoint that stores a preprocessing
    without that option (made before it existed, with area-weighted normals), ``None`` when the
    model stores no data config."""
    stored = ((model.hparams.get("config") or {}).get("data") or {}).get("preprocess")
    if not stored:
        return None
    return str(stored.get("mesh_normals", "area"))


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
        norm: ``sqrt_area`` or ``diameter`` (see :func:`rfmnet.metrics.evaluate.evaluate_pairs`).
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
    out_dir.mkdir(parents=True, exist_ok=True)
    set_x, set_y, pairs = evaluation_pairs(dm)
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
    setting = dm.test_name if dm.test_name == dm.name else f"{dm.name}-on-{dm.test_name}"
    summary = acc.summary(dataset=dm.test_name, method=method)
    summary.update({"train_dataset": dm.name, "setting": setting, "norm": norm})
    summary.update({"eval_rows": "all" if rows is None else int(rows)})
    if rows is not None:
        summary["eval_rows_seed"] = int(rows_seed)
    summary.update({k: round(v, 3) for k, v in acc.timing.items()})
    if extra is not None:
        summary.update(extra())
    write_pair_csv(out_dir / "pairs.csv", acc.pair_rows())
    write_summary(out_dir / "summary.json", summary)
    thresholds, fractions = pck_curve(acc.pooled())
    plot_pck(out_dir / "pck.png", {method: (thresholds, fractions)}, title=f"PCK on {setting}")
    pck_rows = [
        {"threshold": float(t), "fraction": float(f)}
        for t, f in zip(thresholds, fractions, strict=True)
    ]
    write_pair_csv(out_dir / "pck.csv", pck_rows)  # the pooled PCK curve, for reports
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


def baseline_predictor(name: str, set_x, set_y, zoomout: Mapping | None = None) -> Predictor:
    """The predictor of a baseline that needs no network.

    Args:
        name: ``gt`` (the ground-truth map, a sanity check) or ``zoomout`` (ZoomOut from a
            descriptor-based initial map).
        set_x: source shapes.
        set_y: target shapes.
        zoomout: ZoomOut's settings (``k_init``, ``k_end``, ``step``, ``descriptors``,
            ``lambda_reg``, as in ``eval.yaml``'s ``zoomout``); needed for ``zoomout``.

    Raises:
        ConfigError: another name, or ``zoomout`` without its settings.
    """
    if name == "gt":

        def predict(i, j):
            cx, cy = set_x.pair_corres(i, set_y, j)
            return ground_truth_p2p(set_x[i], set_y[j], cx, cy)

        return predict
    if name != "zoomout":
        raise ConfigError(f"unknown baseline {name!r}; use gt or zoomout")
    if zoomout is None:
        raise ConfigError("the zoomout baseline needs its settings (eval.yaml's zoomout: group)")
    z = zoomout

    def predict(i, j):
        return zoomout_baseline(
            set_x[i],
            set_y[j],
            k_init=z["k_init"],
            k_end=z["k_end"],
            step=z["step"],
            descriptors=tuple(z["descriptors"]),
            lambda_reg=z["lambda_reg"],
        )

    return predict
