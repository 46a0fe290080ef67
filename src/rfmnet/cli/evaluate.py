"""What ``eval.py`` does, callable from Python (and tests) with a composed config.

This module reads the config (which baseline or checkpoint, which data, the command line's
overrides, the torch settings); the evaluation itself is :func:`rfmnet.evaluation.evaluate_model`
(a checkpoint) or :func:`rfmnet.metrics.evaluate.evaluate_with` (a baseline's predictor).
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig, OmegaConf, open_dict

from rfmnet.baselines import baseline_predictor
from rfmnet.cli.builders import build_datamodule, evaluate_model_on_data
from rfmnet.errors import ConfigError
from rfmnet.lit.orient import orient_settings
from rfmnet.metrics.evaluate import evaluate_with, evaluation_pairs
from rfmnet.metrics.geodesic_error import check_norm
from rfmnet.pretrained import resolve_checkpoint
from rfmnet.runtime import torch_settings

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
    check_norm(cfg.norm)  # before any data or model work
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
    ev = cfg.get("eval") or {}
    rows = {"rows": ev.get("rows"), "rows_seed": int(ev.get("rows_seed", 0))}
    refine = cfg.get("refine", "checkpoint")
    if refine != "checkpoint" and cfg.ckpt_path is None:
        raise ConfigError(
            f"refine={refine} refines a model's maps: pass ckpt_path=PATH (baselines take none)"
        )
    if cfg.get("orient") and cfg.ckpt_path is None:
        raise ConfigError("orient=search turns the shapes a model maps: pass ckpt_path=PATH")
    if cfg.ckpt_path is not None:
        from rfmnet.lit.predict import load_model, set_marginals, untrained_like

        model = load_model(resolve_checkpoint(cfg.ckpt_path))
        if cfg.baseline == "untrained":
            model = untrained_like(model, seed=int(cfg.get("seed", 0)))
        set_marginals(model, cfg.get("marginals"))
        tta, suffix = _refinement(cfg, model, refine)
        orient = orient_settings(cfg)
        suffix += "+orient" if orient else ""
        return evaluate_model_on_data(
            model,
            _checkpoint_data(cfg, model, overrides),
            out_dir,
            tta=tta,
            orient=orient,
            method=cfg.method or (cfg.baseline or "rfmnet") + suffix,
            norm=cfg.norm,
            progress=cfg.progress,
            save_maps=cfg.save_maps,
            n_color_pairs=cfg.n_color_pairs,
            **rows,
        )
    dm = build_datamodule(cfg.data)
    dm.setup("test")
    set_x, set_y, _ = evaluation_pairs(dm)
    predict = baseline_predictor(cfg.baseline, set_x, set_y, zoomout=cfg.get("zoomout"))
    return evaluate_with(
        predict,
        dm,
        out_dir,
        cfg.baseline if cfg.method is None else cfg.method,
        cfg.norm,
        cfg.progress,
        cfg.save_maps,
        n_color_pairs=0,
        extra=lambda: {"train_dataset": None},  # a method without training
        **rows,
    )


def _refinement(cfg: DictConfig, model, refine):
    """``(tta, method suffix)`` of ``refine=``: ``checkpoint`` keeps the model's own
    refinement; ``null`` / ``zoomout`` / ``mwp`` replace it; ``tta`` adapts the model at test
    time (the ``tta:`` group) and refines with ``tta.then``."""
    from rfmnet.fmap.refine import check_refinement
    from rfmnet.lit.adapt import TTAConfig

    if refine == "checkpoint":
        return None, ""
    if refine == "tta":
        group = cfg.get("tta")
        tta = TTAConfig.from_mapping(
            None if group is None else OmegaConf.to_container(group, resolve=True)
        )
        return tta, "+tta" + (f"+{tta.then}" if tta.then else "")
    try:
        check_refinement(refine)
    except ConfigError as exc:
        raise ConfigError(f"{exc}, tta or checkpoint (the model's own)") from exc
    model.refine = refine
    return None, f"+{refine}" if refine else ""


#: data keys that belong to the machine, not to the model: a checkpoint's stored values (the
#: training machine's cache folder, its core count) never override this machine's
MACHINE_LOCAL = ("cache_dir", "n_workers", "num_workers", "progress")


def _checkpoint_data(cfg: DictConfig, model, overrides: list[str] | None) -> DictConfig:
    """``cfg.data``, or the checkpoint's data config when the command did not choose one (with
    this machine's :data:`MACHINE_LOCAL` keys, and its data root where the checkpoint's is not
    on this machine)."""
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
    with open_dict(data):
        for key in MACHINE_LOCAL:  # where this machine caches, how many workers: its own
            if key in cfg.data:
                data[key] = OmegaConf.select(cfg.data, key)
        if data.get("root") is not None and not Path(str(data.root)).is_dir():
            log.info(
                "the checkpoint's data root %s is not on this machine: %s", data.root, cfg.data.root
            )
            data.root = cfg.data.root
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
