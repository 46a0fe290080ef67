"""Reading finished training runs: Hydra config, test summaries, PCK curves and logged metrics.

A *run* is a folder holding ``.hydra/config.yaml`` of a training config (one ``train.py`` job, or
one job of a ``-m`` sweep). What the collector reads from it::

    <run>/.hydra/config.yaml       the composed config (identity of the method, seed)
    <run>/.hydra/overrides.yaml    the job's overrides (for reference)
    <run>/csv/metrics.csv          train/loss per step, val/geo_err per validation, ...
    <run>/**/summary.json          one per test set: test/ after fit, test_<NAME>/ from
                                   ``python -m rfmnet.report --evaluate ...``
    <run>/**/pck.csv               optional, beside a summary: pooled PCK curve
                                   (columns threshold, fraction)
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from rfmnet.data.combined import training_name
from rfmnet.errors import ConfigError
from rfmnet.metrics.report import setting_name

log = logging.getLogger(__name__)

CONFIG_FILE = Path(".hydra") / "config.yaml"
OVERRIDES_FILE = Path(".hydra") / "overrides.yaml"
METRICS_FILE = Path("csv") / "metrics.csv"


@dataclass
class Curve:
    """A logged scalar against the training step.

    Attributes:
        steps: ``[T]`` int64 global steps, increasing.
        values: ``[T]`` float64 values (NaN where a logged value was not finite).
    """

    steps: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    values: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float64))

    def __len__(self) -> int:
        return len(self.steps)


@dataclass
class TestResult:
    """One evaluation of a run on one test set.

    Attributes:
        setting: ``"FAUST_r"`` (trained and tested on it) or ``"FAUST_r-on-SCAPE_r"``.
        summary: the ``summary.json`` dict (``geo_err_mean`` x 100, ``geo_err_median``,
            ``n_pairs``, ``pck_auc``, ...).
        pck: ``(thresholds [T], fractions [T])`` from ``pck.csv``, or ``None``.
        path: the folder holding ``summary.json``.
    """

    setting: str
    summary: dict
    pck: tuple[np.ndarray, np.ndarray] | None
    path: Path


@dataclass
class Run:
    """A finished (or interrupted) training run.

    Attributes:
        path: the run folder.
        config: the composed config, flattened to dotted keys (``"fmap.name"``) and resolved
            where possible (a leaf that cannot be resolved keeps its ``${...}`` text); lists
            become tuples.
        overrides: the job's command-line / sweep overrides.
        tests: ``setting -> TestResult``.
        train_loss: ``train/loss`` per step.
        val_error: ``val/geo_err`` (x 100) per validation.
        skipped_steps: steps skipped for a non-finite loss or gradient.
    """

    path: Path
    config: dict[str, Any]
    overrides: list[str]
    tests: dict[str, TestResult]
    train_loss: Curve
    val_error: Curve
    skipped_steps: int = 0

    @property
    def seed(self) -> int | None:
        seed = self.config.get("seed")
        return None if seed is None else int(seed)

    @property
    def train_name(self) -> str:
        """The training data's name (``FAUST_r+SCAPE_r`` with ``data.train_also``)."""
        return training_name(self.config.get("data.name"), self.config.get("data.train_also"))

    @property
    def method(self) -> str:
        """``backbone-fmap-loss``, as ``train.py`` names the method in its summaries."""
        return "-".join(str(self.config.get(f"{g}.name")) for g in ("backbone", "fmap", "loss"))


def find_run_dirs(root: str | os.PathLike) -> list[Path]:
    """Every training-run folder under ``root`` (``root`` itself included), sorted.

    Folders of other Hydra apps (an ``eval.py`` run written inside a run folder) are not runs:
    a training config has ``backbone`` and ``fmap`` groups.
    """
    root = Path(root)
    if not root.is_dir():
        raise ConfigError(f"{root} is not a folder; pass a run or sweep folder (multirun/...)")
    found = []
    for cfg_path in sorted(root.rglob("config.yaml")):
        if cfg_path.parent.name != ".hydra":
            continue
        run = cfg_path.parent.parent
        cfg = OmegaConf.load(cfg_path)
        if isinstance(cfg, DictConfig) and "backbone" in cfg and "fmap" in cfg:
            found.append(run)
    return sorted(found)


def load_runs(root: str | os.PathLike) -> list[Run]:
    """All training runs under ``root`` (a sweep folder, a run folder or any folder above them).

    Raises:
        ConfigError: no run under ``root``.
    """
    dirs = find_run_dirs(root)
    if not dirs:
        raise ConfigError(
            f"no training run under {root} (a run folder holds .hydra/config.yaml); pass the "
            "folder of a sweep (multirun/<sweep>/<time>) or of a run (outputs/train/...)"
        )
    return [load_run(d) for d in dirs]


def load_run(path: str | os.PathLike) -> Run:
    """Read one run folder (see the module docstring for the files)."""
    path = Path(path)
    cfg = OmegaConf.load(path / CONFIG_FILE)
    config = flatten_config(cfg)
    overrides_path = path / OVERRIDES_FILE
    overrides = []
    if overrides_path.exists():
        overrides = [str(o) for o in (OmegaConf.load(overrides_path) or [])]
    metrics = read_metrics(path / METRICS_FILE)
    skipped = metrics.get("train/skipped_steps", Curve())
    n_skipped = int(np.nanmax(skipped.values)) if len(skipped) else 0
    return Run(
        path=path,
        config=config,
        overrides=overrides,
        tests=read_tests(
            path, training_name(config.get("data.name"), config.get("data.train_also"))
        ),
        train_loss=metrics.get("train/loss", Curve()),
        val_error=metrics.get("val/geo_err", Curve()),
        skipped_steps=n_skipped,
    )


def flatten_config(cfg: DictConfig) -> dict[str, Any]:
    """Dotted-key leaves of a config, resolved where possible (lists as tuples)."""
    raw = OmegaConf.to_container(cfg, resolve=False)
    out: dict[str, Any] = {}
    for key, value in _leaves(raw, ""):
        try:
            resolved = OmegaConf.select(cfg, key, throw_on_resolution_failure=True)
        except Exception:  # an env resolver or a missing value: keep the raw text
            resolved = value
        if isinstance(resolved, DictConfig | dict):
            continue
        if not isinstance(resolved, str | int | float | bool | type(None)):
            resolved = _hashable(OmegaConf.to_container(resolved, resolve=False))
        out[key] = resolved
    return out


def _leaves(node: Any, prefix: str):
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, f"{prefix}{k}" if not prefix else f"{prefix}.{k}")
    elif prefix:
        yield prefix, _hashable(node)


def _hashable(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return tuple(_hashable(v) for v in value)
    if isinstance(value, dict):
        return tuple(sorted((str(k), _hashable(v)) for k, v in value.items()))
    return value


def read_metrics(path: str | os.PathLike) -> dict[str, Curve]:
    """Curves of a Lightning ``CSVLogger`` file (``step`` column + one column per metric).

    A step logged twice (a resumed run) keeps its last value. A missing file gives ``{}``.
    """
    path = Path(path)
    if not path.exists():
        return {}
    series: dict[str, dict[int, float]] = {}
    with path.open(newline="") as fh:
        for row in csv.DictReader(fh):
            step = _number(row.get("step"))
            if step is None:
                continue
            for key, text in row.items():
                if key in (None, "step", "epoch"):
                    continue
                value = _number(text)
                if value is not None:
                    series.setdefault(key, {})[int(step)] = value
    curves = {}
    for key, by_step in series.items():
        steps = np.array(sorted(by_step), dtype=np.int64)
        curves[key] = Curve(steps, np.array([by_step[s] for s in steps], dtype=np.float64))
    return curves


def _number(text: str | None) -> float | None:
    if text is None or text.strip() == "":
        return None
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else math.nan


def read_tests(run_dir: Path, train_name: str) -> dict[str, TestResult]:
    """Every ``summary.json`` under ``run_dir`` (not under ``checkpoints/``), by setting.

    The setting is computed from the run's training dataset and the summary's ``dataset``, so
    a checkpoint evaluated afterwards on another dataset is labelled ``"<train>-on-<test>"``
    whatever its evaluation config called it. Two summaries of one setting: the newer wins.
    """
    found: dict[str, TestResult] = {}
    for path in sorted(run_dir.rglob("summary.json"), key=lambda p: p.stat().st_mtime):
        if "checkpoints" in path.relative_to(run_dir).parts:
            continue
        try:
            summary = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            log.warning("skipping unreadable %s: %s", path, exc)
            continue
        if not isinstance(summary, dict) or "geo_err_mean" not in summary:
            continue
        setting = setting_name(train_name, str(summary.get("dataset", train_name)))
        if setting in found:
            log.info("%s: two summaries for %s; keeping the newer %s", run_dir, setting, path)
        pck = read_pck(path.parent / "pck.csv")
        found[setting] = TestResult(setting, summary, pck, path.parent)
    return found


def read_pck(path: Path) -> tuple[np.ndarray, np.ndarray] | None:
    """``(thresholds [T], fractions [T])`` from a ``pck.csv``, ``None`` when absent."""
    if not path.exists():
        return None
    t, f = [], []
    try:
        with path.open(newline="") as fh:
            for row in csv.DictReader(fh):
                t.append(float(row["threshold"]))
                f.append(float(row["fraction"]))
    except (KeyError, TypeError, ValueError) as exc:
        log.warning("skipping %s (expected columns threshold, fraction): %s", path, exc)
        return None
    if not t:
        return None
    return np.asarray(t, np.float64), np.asarray(f, np.float64)
