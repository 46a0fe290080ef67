"""What ``train.py`` does, callable from Python (and tests) with a composed config."""

from __future__ import annotations

import logging
import os
import time
from pathlib import Path

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from rfmnet.builders import build_datamodule
from rfmnet.config_checks import check_run_config
from rfmnet.errors import ConfigError
from rfmnet.lit.checkpoint_io import AtomicCheckpointIO
from rfmnet.lit.module import RFMNetModule
from rfmnet.runtime import torch_settings

log = logging.getLogger(__name__)


def build_model(cfg: DictConfig) -> RFMNetModule:
    """The LightningModule of a train config (checks the config before any heavy work)."""
    c = OmegaConf.to_container(cfg, resolve=True)
    check_run_config(c)
    return RFMNetModule(
        backbone=c["backbone"],
        fmap=c["fmap"],
        loss=c["loss"],
        optim=c["optim"],
        k=c["k"],
        partial=c["data"].get("pairs") == "partial",
        refine=c.get("refine"),
        zoomout=c.get("zoomout"),
        nonfinite_policy=c.get("nonfinite_policy", "skip"),
        nonfinite_check=c.get("nonfinite_check", "auto"),
        max_skips_in_a_row=c.get("max_skips_in_a_row", 50),
        config=c,
    )


def resolve_ckpt_path(ckpt_path: str | None, run_dir: Path) -> str | None:
    """``last`` -> ``run_dir/checkpoints/last.ckpt`` (must exist); a path must exist."""
    if ckpt_path is None:
        return None
    if ckpt_path == "last":
        path = run_dir / "checkpoints" / "last.ckpt"
        if not path.exists():
            raise ConfigError(
                f"ckpt_path=last but {path} does not exist; resume with the run's folder: "
                "python train.py hydra.run.dir=<run dir> ckpt_path=last"
            )
        return str(path)
    if not Path(ckpt_path).exists():
        raise ConfigError(f"ckpt_path={ckpt_path} does not exist")
    return str(ckpt_path)


def run_training(cfg: DictConfig, run_dir: Path) -> dict:
    """Train, then (``test_after_fit``) evaluate the best checkpoint on the test pairs.

    Returns:
        ``{"best_ckpt": path, "test": summary or None, "train_time_s": seconds}``.
    """
    with torch_settings(
        cfg.get("torch_threads"), cfg.get("flush_denormal", True), cfg.get("matmul_precision")
    ):
        return _run_training(cfg, run_dir)


def _run_training(cfg: DictConfig, run_dir: Path) -> dict:
    run_dir.mkdir(parents=True, exist_ok=True)
    L.seed_everything(cfg.seed, workers=True)
    model = build_model(cfg)  # config errors surface here, before any preprocessing
    ckpt_path = resolve_ckpt_path(cfg.get("ckpt_path"), run_dir)
    dm = build_datamodule(cfg.data)
    callbacks = [
        _instantiate_in(c, run_dir, "dirpath", "checkpoints") for c in _group(cfg, "callbacks")
    ]
    callbacks += _progress_bar(cfg.trainer, callbacks)
    loggers = [_instantiate_in(c, run_dir, "save_dir", "") for c in _group(cfg, "logger")]
    trainer = instantiate(
        cfg.trainer,
        callbacks=callbacks,
        logger=loggers or False,
        plugins=[AtomicCheckpointIO()],
    )
    start = time.perf_counter()
    trainer.fit(model, datamodule=dm, ckpt_path=ckpt_path)
    train_time = time.perf_counter() - start
    best = _best_checkpoint(trainer)
    result = {"best_ckpt": best, "test": None, "train_time_s": train_time}
    log.info("training done in %.0f s; best checkpoint: %s", train_time, best)
    if cfg.get("test_after_fit") and best and trainer.is_global_zero:
        from rfmnet.evaluate_cli import evaluate_model
        from rfmnet.lit.predict import load_model

        result["test"] = evaluate_model(
            load_model(best), dm, run_dir / "test", method=_method_name(cfg)
        )
    return result


def _progress_bar(trainer_cfg: DictConfig, callbacks: list) -> list:
    """A progress bar that refreshes every ``log_every_n_steps`` steps (Lightning's refreshes
    every step, and reading the shown loss waits for the GPU each time); none when the run
    disables it or its callbacks bring their own."""
    from lightning.pytorch.callbacks import ProgressBar, TQDMProgressBar

    if not trainer_cfg.get("enable_progress_bar", True):
        return []
    if any(isinstance(cb, ProgressBar) for cb in callbacks):
        return []
    return [TQDMProgressBar(refresh_rate=max(1, int(trainer_cfg.get("log_every_n_steps") or 1)))]


def _group(cfg: DictConfig, key: str) -> list:
    return list((cfg.get(key) or {}).values())


def _instantiate_in(node: DictConfig, run_dir: Path, key: str, sub: str):
    """Instantiate a callback / logger, placing it in the run dir when its ``key`` is null."""
    if key in node and node[key] is None:
        return instantiate(node, **{key: str(run_dir / sub) if sub else str(run_dir)})
    return instantiate(node)


def _best_checkpoint(trainer) -> str | None:
    """The best monitored checkpoint, else the newest ``last.ckpt``."""
    callbacks = list(trainer.checkpoint_callbacks)
    for path in [cb.best_model_path for cb in callbacks] + [cb.last_model_path for cb in callbacks]:
        if path and os.path.exists(path):
            return path
    return None


def _method_name(cfg: DictConfig) -> str:
    return f"{cfg.backbone.name}-{cfg.fmap.name}-{cfg.loss.name}"
