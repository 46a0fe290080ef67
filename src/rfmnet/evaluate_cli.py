"""What ``eval.py`` does, callable from Python (and tests) with a composed config."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, OmegaConf, open_dict

from rfmnet.baselines import ground_truth_p2p, zoomout_baseline
from rfmnet.builders import build_datamodule
from rfmnet.errors import ConfigError
from rfmnet.metrics import pck_curve, write_pair_csv, write_summary
from rfmnet.metrics.evaluate import evaluate_pairs
from rfmnet.runtime import torch_settings
from rfmnet.viz.plots import plot_pck

log = logging.getLogger(__name__)

BASELINES = ("gt", "zoomout", "untrained")
#: baselines that need a checkpoint (for its architecture, not its weights)
NEEDS_CKPT = ("untrained",)


def run_evaluation(cfg: DictConfig, out_dir: Path, overrides: list[str] | None = None) -> dict:
    """Evaluate the configured baseline or checkpoint and write the result files.

    Writes ``out_dir/pairs.csv`` (one row per pair), ``out_dir/summary.json``,
    ``out_dir/pck.png`` and, for a trained model, color-transfer PNGs of a few pairs.

    Args:
        cfg: the composed ``eval.yaml`` config.
        out_dir: where the result files go.
        overrides: the command line's overrides (``eval.py`` passes them). With a checkpoint
            and no ``data=`` among them, the data is the checkpoint's own (its test split),
            with the command's ``data.*`` overrides on top; ``None`` (the Python API): ``cfg.data``.

    Returns:
        The summary dict.
    """
    with torch_settings(
        cfg.get("torch_threads"), cfg.get("flush_denormal", True), cfg.get("matmul_precision")
    ):
        return _run_evaluation(cfg, out_dir, overrides)


def _run_evaluation(cfg: DictConfig, out_dir: Path, overrides: list[str] | None = None) -> dict:
    if cfg.baseline is not None and cfg.baseline not in BASELINES:
        raise ConfigError(f"unknown baseline {cfg.baseline!r}; use one of {BASELINES}")
    if cfg.baseline in NEEDS_CKPT and cfg.ckpt_path is None:
        raise ConfigError(
            f"baseline={cfg.baseline} evaluates a checkpoint's network at its random "
            "initialization: pass ckpt_path=PATH too (its weights are not used)"
        )
    if cfg.baseline not in NEEDS_CKPT and (cfg.baseline is None) == (cfg.ckpt_path is None):
        raise ConfigError(
            "pass exactly one of baseline=gt|zoomout or ckpt_path=PATH "
            f"(got baseline={cfg.baseline}, ckpt_path={cfg.ckpt_path})"
        )
    data_cfg = cfg.data
    model = None
    if cfg.ckpt_path is not None:
        from rfmnet.lit.predict import load_model, untrained_like

        model = load_model(cfg.ckpt_path)
        if cfg.baseline == "untrained":
            model = untrained_like(model, seed=int(cfg.get("seed", 0)))
        data_cfg = _data_for_model(_checkpoint_data(cfg, model, overrides), model)
    dm = build_datamodule(data_cfg)
    dm.setup("test")
    ev = cfg.get("eval") or {}
    rows = {"rows": ev.get("rows"), "rows_seed": int(ev.get("rows_seed", 0))}
    if model is not None:
        return evaluate_model(
            model,
            dm,
            out_dir,
            method=cfg.method or cfg.baseline or "rfmnet",
            norm=cfg.norm,
            progress=cfg.progress,
            save_maps=cfg.save_maps,
            n_color_pairs=cfg.n_color_pairs,
            **rows,
        )
    set_x, set_y, pairs = _test_pairs(dm)
    predict = _baseline_predictor(cfg, set_x, set_y)
    return evaluate_with(
        predict,
        dm,
        out_dir,
        cfg.baseline if cfg.method is None else cfg.method,
        cfg.norm,
        cfg.progress,
        cfg.save_maps,
        n_color_pairs=0,
        **rows,
    )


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
) -> dict:
    """Evaluate a trained ``RFMNetModule`` on ``dm``'s test pairs (see ``run_evaluation``)."""
    from rfmnet.lit.predict import checkpoint_predictor

    set_x, set_y, _ = _test_pairs(dm)
    predict = checkpoint_predictor(None, dm, set_x, set_y, model=model)
    return evaluate_with(
        predict, dm, out_dir, method, norm, progress, save_maps, n_color_pairs, rows, rows_seed
    )


def _checkpoint_data(cfg: DictConfig, model, overrides: list[str] | None) -> DictConfig:
    """``cfg.data``, or the checkpoint's data config when the command did not choose one."""
    if overrides is None:
        return cfg.data
    keys = [o.split("=", 1)[0].lstrip("+~") for o in overrides]
    if "data" in keys:
        return cfg.data
    stored = (model.hparams.get("config") or {}).get("data")
    if not stored:
        log.warning("%s stores no data config; evaluating on data=%s", cfg.ckpt_path, cfg.data.name)
        return cfg.data
    data = OmegaConf.create(stored)
    dotlist = [o.lstrip("+") for o in overrides if o.lstrip("+~").startswith("data.")]
    if dotlist:
        data = OmegaConf.merge(data, OmegaConf.from_dotlist([d[len("data.") :] for d in dotlist]))
    log.info(
        "evaluating on the checkpoint's own data: %s (test split %s)%s",
        data.get("test_name") or data.name,
        data.get("test_split"),
        f", with {dotlist}" if dotlist else "",
    )
    return data


def _data_for_model(data_cfg: DictConfig, model) -> DictConfig:
    """The data config with the model's k and input descriptor (a checkpoint decides them)."""
    data_cfg = data_cfg.copy()
    with open_dict(data_cfg):
        data_cfg.k = model.k
        data_cfg.feature = model.feature
        data_cfg.preprocess.k = max(int(data_cfg.preprocess.k), model.k)
        if model.feature == "shot":
            data_cfg.preprocess.shot = True
    return data_cfg


def _test_pairs(dm):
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
    predict,
    dm,
    out_dir: Path,
    method: str,
    norm: str = "sqrt_area",
    progress: bool = True,
    save_maps: bool = False,
    n_color_pairs: int = 0,
    rows: int | None = None,
    rows_seed: int = 0,
) -> dict:
    """Run ``predict`` over the test pairs of ``dm`` and write the result files.

    ``rows``: score a seeded subset of this many ground-truth rows per pair (``None``: all);
    ``summary.json`` says which (``eval_rows``, ``eval_rows_seed``).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    set_x, set_y, pairs = _test_pairs(dm)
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


def _baseline_predictor(cfg, set_x, set_y):
    if cfg.baseline == "gt":

        def predict(i, j):
            cx, cy = set_x.pair_corres(i, set_y, j)
            return ground_truth_p2p(set_x[i], set_y[j], cx, cy)

        return predict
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
