"""Evaluating the checkpoints of finished runs on other test sets (e.g. Table 7's F on S column).

Each run's own data config (``.hydra/config.yaml``) is reused with ``data.*`` overrides, so the
data root, the preprocessing and the training dataset stay those of the run::

    python -m rfmnet.report multirun/ablation/<time> \
        --evaluate data.test_name=SCAPE_r data.test_split=last:20

writes ``<run>/test_SCAPE_r/summary.json`` (setting ``FAUST_r-on-SCAPE_r``) beside ``<run>/test``.
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import OmegaConf

from rfmnet.errors import ConfigError
from rfmnet.report.runs import CONFIG_FILE, Run
from rfmnet.runtime import torch_settings

log = logging.getLogger(__name__)


def best_checkpoint(run_dir: str | Path) -> Path:
    """The run's monitored (best) checkpoint, else its ``last.ckpt``.

    Raises:
        ConfigError: the run has no checkpoint.
    """
    folder = Path(run_dir) / "checkpoints"
    best = sorted(
        (p for p in folder.glob("*.ckpt") if p.name != "last.ckpt"),
        key=lambda p: p.stat().st_mtime,
    )
    if best:
        return best[-1]
    if (folder / "last.ckpt").exists():
        return folder / "last.ckpt"
    raise ConfigError(f"{run_dir}: no checkpoint in {folder}; did the run train at all?")


def eval_data_config(run_dir: str | Path, overrides: list[str]) -> dict:
    """The run's ``data`` config with ``overrides`` applied, resolved in the run's config.

    Args:
        run_dir: the run folder.
        overrides: ``data.KEY=VALUE`` strings (only ``data.*`` keys).

    Raises:
        ConfigError: an override outside ``data.`` or not of the form ``KEY=VALUE``.
    """
    for o in overrides:
        if "=" not in o or not o.startswith("data."):
            raise ConfigError(
                f"--evaluate override {o!r}: only data.KEY=VALUE overrides are allowed "
                "(e.g. data.test_name=SCAPE_r data.test_split=last:20)"
            )
    cfg = OmegaConf.load(Path(run_dir) / CONFIG_FILE)
    cfg.merge_with_dotlist(list(overrides))
    return OmegaConf.to_container(cfg.data, resolve=True)


def evaluate_run(
    run: Run,
    overrides: list[str],
    force: bool = False,
    n_color_pairs: int = 0,
    progress: bool = False,
) -> Path:
    """Evaluate a run's best checkpoint on the test set named by ``overrides``.

    Args:
        run: the run.
        overrides: ``data.*`` overrides that pick the test set.
        force: re-evaluate when ``<run>/test_<NAME>/summary.json`` exists.
        n_color_pairs: color-transfer PNGs to draw.
        progress: progress bars.

    Returns:
        The folder written (``<run>/test_<test dataset>``).
    """
    from rfmnet.cli.builders import evaluate_model_on_data
    from rfmnet.lit.predict import load_model

    data = eval_data_config(run.path, overrides)
    test_name = data.get("test_name") or data["name"]
    out = run.path / f"test_{test_name}"
    if (out / "summary.json").exists() and not force:
        log.info("%s exists; skipping (force=True re-evaluates)", out / "summary.json")
        return out
    data["progress"] = progress
    ckpt = best_checkpoint(run.path)
    with torch_settings():  # eval.py's defaults
        evaluate_model_on_data(
            load_model(str(ckpt)),
            OmegaConf.create(data),
            out,
            method=run.method or "rfmnet",
            norm="sqrt_area",
            progress=progress,
            save_maps=False,
            n_color_pairs=n_color_pairs,
        )
    return out


def evaluate_runs(runs: list[Run], overrides: list[str], **kw) -> list[Path]:
    """``evaluate_run`` on every run (keyword arguments as there); returns the folders."""
    return [evaluate_run(run, overrides, **kw) for run in runs]
