"""What ``train.py`` does, callable from Python (and tests) with a composed config."""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Iterable
from pathlib import Path

import lightning as L
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from rfmnet.atomic import atomic_write_text
from rfmnet.cli.builders import build_datamodule
from rfmnet.cli.checkpoints import find_checkpoint, load_initial_weights, resumed_config
from rfmnet.cli.config_checks import check_run_config
from rfmnet.lit.checkpoint_io import AtomicCheckpointIO, read_checkpoint
from rfmnet.lit.module import RFMNetModule
from rfmnet.lit.resume import ResumeState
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


def run_training(cfg: DictConfig, run_dir: Path, overrides: Iterable[str] | None = None) -> dict:
    """Train, then (``test_after_fit``) evaluate the best checkpoint on the test pairs.

    With ``ckpt_path`` the run resumes that checkpoint with the run's own config (see
    ``rfmnet.cli.checkpoints.resumed_config``; ``overrides``: the command line's, ``None`` counts
    every difference to the stored config as intended).

    Returns:
        ``{"best_ckpt": path, "test": summary or None, "train_time_s": seconds}``.
    """
    # before anything touches the run dir or the data: the checkpoint must be readable, and
    # the run's config is the stored one
    found = find_checkpoint(cfg.get("ckpt_path"), run_dir)
    ckpt_path, resume_step = None, None
    if found is not None:
        path, ckpt = found
        ckpt_path, resume_step = str(path), int(ckpt["global_step"])
        stored = (ckpt.get("hyper_parameters") or {}).get("config")
        if stored is None:
            log.warning("%s stores no run config; resuming with this command's config", path)
        else:
            composed = OmegaConf.to_container(cfg, resolve=True)
            raw = OmegaConf.to_container(cfg, resolve=False)
            resumed = resumed_config(composed, stored, overrides, resume_step, unresolved=raw)
            cfg = OmegaConf.create(resumed)
        log.info("resuming %s at step %d", path, resume_step)
    with torch_settings(
        cfg.get("torch_threads"), cfg.get("flush_denormal", True), cfg.get("matmul_precision")
    ):
        return _run_training(cfg, run_dir, ckpt_path, resume_step)


def _run_training(
    cfg: DictConfig, run_dir: Path, ckpt_path: str | None, resume_step: int | None
) -> dict:
    L.seed_everything(cfg.seed, workers=True)
    model = build_model(cfg)  # config errors surface here, before any preprocessing
    if cfg.get("init_from") and ckpt_path is None:  # a resume has its own weights
        step = load_initial_weights(model, cfg.init_from)
        log.info(
            "initialized from %s (its step %d): a new run, fresh optimizer", cfg.init_from, step
        )
    dm = build_datamodule(cfg.data)
    dm.shuffle_seed = int(cfg.seed)
    validate = dm.has_validation
    run_dir.mkdir(parents=True, exist_ok=True)
    callbacks = [
        _instantiate_in(c, run_dir, "dirpath", "checkpoints")
        for c in _group(cfg, "callbacks")
        if validate or not c.get("monitor")
    ]
    callbacks += _progress_bar(cfg.trainer, callbacks)
    callbacks.append(ResumeState())
    loggers = [_instantiate_in(c, run_dir, "save_dir", "") for c in _group(cfg, "logger")]
    for lg in loggers:
        if hasattr(lg, "resume_step"):
            lg.resume_step = resume_step
    extra = {} if validate else {"limit_val_batches": 0}
    if not validate:
        log.info("no validation split: model selection keeps the last checkpoint")
    trainer = instantiate(
        cfg.trainer,
        callbacks=callbacks,
        logger=loggers or False,
        plugins=[AtomicCheckpointIO()],
        **extra,
    )
    dm.setup("fit")
    if trainer.is_global_zero:
        record = dm.splits_record()
        atomic_write_text(run_dir / "splits.json", json.dumps(record, indent=1) + "\n")
    start = time.perf_counter()
    trainer.fit(model, datamodule=dm, ckpt_path=ckpt_path, weights_only=True)
    train_time = time.perf_counter() - start
    _save_newest_last(trainer)
    best = _best_checkpoint(trainer, validate)
    result = {"best_ckpt": best, "test": None, "train_time_s": train_time}
    log.info("training done in %.0f s; best checkpoint: %s", train_time, best)
    if cfg.get("test_after_fit") and best and trainer.is_global_zero:
        from rfmnet.evaluation import evaluate_model
        from rfmnet.lit.predict import load_model

        result["test"] = evaluate_model(
            load_model(best), dm, run_dir / "test", method=_method_name(cfg)
        )
    return result


def resume_argv(argv: list[str]) -> list[str]:
    """``train.py``'s command line for a resume (``ckpt_path=`` given):

    - a checkpoint inside a run dir (``RUN/checkpoints/x.ckpt``, ``RUN/.hydra`` present) and no
      ``hydra.run.dir``: the run continues in ``RUN``;
    - Hydra writes this command's config files to ``.hydra/resume-<time>/``, so the run's own
      ``.hydra/config.yaml`` is never overwritten (also not by a resume that fails).
    """
    args = argv[1:]
    ckpt = next((a.split("=", 1)[1] for a in args if a.startswith("ckpt_path=")), None)
    if ckpt in (None, "", "null") or "-m" in args or "--multirun" in args:
        return argv
    extra = []
    if ckpt != "last" and not any(a.startswith("hydra.run.dir=") for a in args):
        path = Path(ckpt).resolve()
        if path.parent.name == "checkpoints" and (path.parent.parent / ".hydra").is_dir():
            extra.append(f"hydra.run.dir={path.parent.parent}")
    if not any(a.startswith("hydra.output_subdir=") for a in args):
        extra.append(f"hydra.output_subdir=.hydra/resume-{time.strftime('%Y-%m-%d_%H-%M-%S')}")
    return list(argv) + extra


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


def _save_newest_last(trainer) -> None:
    """``last.ckpt`` holds the final state, also when ``max_steps`` is no multiple of the
    periodic interval or the run was interrupted (Ctrl-C)."""
    for cb in trainer.checkpoint_callbacks:
        if not cb.save_last or not cb.dirpath:
            continue
        path = Path(cb.dirpath) / f"{cb.CHECKPOINT_NAME_LAST}{cb.FILE_EXTENSION}"
        saved = -1
        if path.exists():
            saved = int(read_checkpoint(path)["global_step"])
        if saved != trainer.global_step:
            trainer.save_checkpoint(path)
            cb.last_model_path = str(path)


def _best_checkpoint(trainer, validate: bool = True) -> str | None:
    """The best monitored checkpoint (with validation), else the newest ``last.ckpt``."""
    callbacks = list(trainer.checkpoint_callbacks)
    paths = [cb.last_model_path for cb in callbacks]
    if validate:
        paths = [cb.best_model_path for cb in callbacks] + paths
    for path in paths:
        if path and os.path.exists(path):
            return path
    return None


def _method_name(cfg: DictConfig) -> str:
    return f"{cfg.backbone.name}-{cfg.fmap.name}-{cfg.loss.name}"
