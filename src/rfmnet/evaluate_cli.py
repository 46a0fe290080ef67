"""What ``eval.py`` does, callable from Python (and tests) with a composed config."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from rfmnet.baselines import ground_truth_p2p, zoomout_baseline
from rfmnet.builders import build_datamodule
from rfmnet.errors import ConfigError
from rfmnet.metrics import pck_curve, write_pair_csv, write_summary
from rfmnet.metrics.evaluate import evaluate_pairs
from rfmnet.viz.plots import plot_pck

log = logging.getLogger(__name__)

BASELINES = ("gt", "zoomout")


def run_evaluation(cfg: DictConfig, out_dir: Path) -> dict:
    """Evaluate the configured baseline or checkpoint and write the result files.

    Writes ``out_dir/pairs.csv`` (one row per pair), ``out_dir/summary.json`` and
    ``out_dir/pck.png``.

    Returns:
        The summary dict.
    """
    if (cfg.baseline is None) == (cfg.ckpt_path is None):
        raise ConfigError(
            "pass exactly one of baseline=gt|zoomout or ckpt_path=PATH "
            f"(got baseline={cfg.baseline}, ckpt_path={cfg.ckpt_path})"
        )
    if cfg.baseline is not None and cfg.baseline not in BASELINES:
        raise ConfigError(f"unknown baseline {cfg.baseline!r}; use one of {BASELINES}")
    out_dir.mkdir(parents=True, exist_ok=True)
    dm = build_datamodule(cfg.data)
    dm.setup("test")
    pairs_ds = dm.test_pairs()
    set_x, set_y, pairs = pairs_ds.set_x, pairs_ds.set_y, pairs_ds.pairs
    if not pairs:
        raise ConfigError(f"{dm.test_name}: no test pairs (is the test split a single shape?)")
    if not (set_x.has_corres and set_y.has_corres):
        raise ConfigError(
            f"{dm.test_name}: evaluation needs ground truth (corres/*.vts) for every test shape"
        )
    method = cfg.method or cfg.baseline or "rfmnet"
    predict = _predictor(cfg, dm, set_x, set_y)
    maps_dir = out_dir / "maps" if cfg.save_maps else None

    def on_pair(i, j, p2p, errors):
        if maps_dir is not None:
            maps_dir.mkdir(exist_ok=True)
            np.savetxt(maps_dir / f"{set_x.names[i]}-{set_y.names[j]}.txt", p2p + 1, fmt="%d")

    acc = evaluate_pairs(set_x, set_y, pairs, predict, norm=cfg.norm, progress=cfg.progress,
                         on_pair=on_pair)
    dataset = dm.test_name if dm.test_name == dm.name else f"{dm.name}-on-{dm.test_name}"
    summary = acc.summary(dataset=dm.test_name, method=method)
    summary.update({"train_dataset": dm.name, "setting": dataset, "norm": cfg.norm})
    write_pair_csv(out_dir / "pairs.csv", acc.pair_rows())
    write_summary(out_dir / "summary.json", summary)
    plot_pck(out_dir / "pck.png", {method: pck_curve(acc.pooled())}, title=f"PCK on {dataset}")
    log.info(
        "%s on %s: mean geodesic error %.2f (x100, %s), %d pairs; results in %s",
        method,
        dataset,
        summary["geo_err_mean"],
        cfg.norm,
        summary["n_pairs"],
        out_dir,
    )
    return summary


def _predictor(cfg, dm, set_x, set_y):
    if cfg.baseline == "gt":

        def predict(i, j):
            cx, cy = set_x.pair_corres(i, set_y, j)
            return ground_truth_p2p(set_x[i], set_y[j], cx, cy)

        return predict
    if cfg.baseline == "zoomout":
        z = cfg.zoomout

        def predict(i, j):
            return zoomout_baseline(
                set_x[i],
                set_y[j],
                k_init=z.k_init,
                k_end=z.k_end,
                step=z.step,
                descriptors=tuple(z.descriptors),
                lambda_reg=z.lambda_reg,
            )

        return predict
    from rfmnet.lit.predict import checkpoint_predictor  # trained models

    return checkpoint_predictor(cfg.ckpt_path, dm, set_x, set_y)
