"""Which checkpoint a run resumes, and with which config.

- ``find_checkpoint``: ``ckpt_path=last`` is the run's ``last.ckpt``, or (when that file is
  unreadable) the newest readable checkpoint of the run, with a warning; an explicit path must
  be readable. Every candidate is loaded once here, before any data work, so a truncated file
  is a one-line error naming it instead of a torch traceback after preprocessing. Files are
  read by :func:`rfmnet.lit.checkpoint_io.read_checkpoint` (``weights_only``: no code ever
  runs); a file refused as unsafe is an error, never skipped for an older checkpoint.
- ``resumed_config``: a resume continues the run it resumes. Its config is the one stored in the
  checkpoint; the freshly composed config only contributes the keys that cannot change the
  result (``RESUME_SAFE``: a longer schedule, logging, progress bars, workers...). Any other key
  the command line changes is an error naming the key and both values.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import torch

from rfmnet.errors import ConfigError
from rfmnet.lit.checkpoint_io import CheckpointError, UnsafeCheckpointError, read_checkpoint

log = logging.getLogger(__name__)

#: Keys (or key prefixes) a resume may change: none of them changes the trained weights.
RESUME_SAFE = (
    "ckpt_path",
    "test_after_fit",
    "torch_threads",
    "nonfinite_check",
    "max_skips_in_a_row",
    "trainer.max_steps",
    "trainer.max_epochs",
    "trainer.max_time",
    "trainer.enable_progress_bar",
    "trainer.log_every_n_steps",
    "trainer.default_root_dir",
    "trainer.accelerator",
    "trainer.devices",
    "trainer.num_nodes",
    "trainer.strategy",
    "callbacks.periodic",
    "logger",
    "paths.output_dir",
    "paths.cache_dir",
    "data.progress",
    "data.n_workers",
    "data.num_workers",
    "data.cache_dir",
)

_INTERPOLATION = re.compile(r"\$\{([\w.]+)\}")

#: Config groups whose options set keys all over the config (``# @package _global_``): every
#: key they change counts as changed on the command line.
GLOBAL_GROUPS = ("experiment", "debug", "sweep", "launcher")


def find_checkpoint(ckpt_path: str | None, run_dir: Path) -> tuple[Path, dict] | None:
    """The checkpoint to resume and its contents (``None`` without ``ckpt_path``).

    ``last``: ``run_dir/checkpoints/last.ckpt``; when it is unreadable, the readable checkpoint
    of the run with the highest global step (a warning says which). A path: that file.

    Raises:
        ConfigError: the file does not exist, or no readable checkpoint is left.
    """
    if ckpt_path is None:
        return None
    if ckpt_path != "last":
        path = Path(ckpt_path)
        return path, read_checkpoint(path)
    folder = run_dir / "checkpoints"
    last = folder / "last.ckpt"
    if not last.exists():
        raise ConfigError(
            f"ckpt_path=last but {last} does not exist; resume with the run's folder: "
            "python train.py hydra.run.dir=<run dir> ckpt_path=last"
        )
    try:
        return last, read_checkpoint(last)
    except UnsafeCheckpointError:
        raise  # a payload in the run's folder: the user must know, not resume around it
    except CheckpointError as exc:
        first_error = exc
    best: tuple[int, Path, dict] | None = None
    for path in sorted(folder.glob("*.ckpt")):
        if path == last:
            continue
        try:
            ckpt = read_checkpoint(path)
        except UnsafeCheckpointError:
            raise
        except CheckpointError:
            continue
        if best is None or ckpt["global_step"] > best[0]:
            best = (int(ckpt["global_step"]), path, ckpt)
    if best is None:
        raise ConfigError(f"{first_error}; no other readable checkpoint in {folder}")
    log.warning(
        "%s is unreadable; resuming from %s (step %d), the newest readable checkpoint of the run",
        last,
        best[1],
        best[0],
    )
    return best[1], best[2]


def resumed_config(
    composed: Mapping[str, Any],
    stored: Mapping[str, Any],
    overrides: Iterable[str] | None,
    global_step: int,
    unresolved: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The config a resume runs with (both configs resolved, as nested dicts).

    Args:
        composed: the config of this command (defaults + its overrides).
        unresolved: ``composed`` before interpolation, when at hand: a key that interpolates an
            overridden one (``data.cache_dir: ${paths.cache_dir}``) counts as overridden too.
        stored: the config stored in the checkpoint (the run's own).
        overrides: the command-line overrides (``key=value`` strings); ``None``: every key
            that differs counts as changed on purpose (the Python API).
        global_step: the checkpoint's step (a ``trainer.max_steps`` at or below it is an error).

    Raises:
        ConfigError: a key outside ``RESUME_SAFE`` changed on the command line.
    """
    new, old = _flatten(composed), _flatten(stored)
    explicit = None if overrides is None else _override_keys(overrides)
    if explicit is not None and unresolved is not None:
        explicit += _interpolating(_flatten(unresolved), explicit)
    out = dict(old)
    problems = []
    for key in sorted(set(new) | set(old)):
        if key not in old:  # a key newer than the checkpoint: its default, in the run's groups
            if _in_the_runs_groups(key, old, new):
                out[key] = new[key]
            continue
        if key not in new or new[key] == old[key]:
            continue
        changed = explicit is None or _matches(key, explicit)
        if not changed:
            continue  # a default of this command, not the run's value: keep the run's
        if _matches(key, RESUME_SAFE):
            out[key] = new[key]
        else:
            problems.append(f"{key}: the run has {old[key]!r}, this command {new[key]!r}")
    if problems:
        raise ConfigError(
            "a resume continues its run with the run's own config, but this command changes "
            + "; ".join(problems)
            + ". Start a new run for another config (without ckpt_path), or drop these overrides"
        )
    max_steps = out.get("trainer.max_steps")
    if max_steps is not None and 0 <= int(max_steps) <= global_step:
        raise ConfigError(
            f"trainer.max_steps={max_steps} but the checkpoint is at step {global_step}: "
            "pass a larger trainer.max_steps to train on"
        )
    return _unflatten(out)


def _in_the_runs_groups(key: str, old: Mapping[str, Any], new: Mapping[str, Any]) -> bool:
    """Does ``key``, absent from the run's flattened config ``old``, belong to the same config
    group choices as the run (so that it is an option added since, whose default the resume
    takes)? Not when a node on its path is missing from the run (``logger.tensorboard`` for a
    run with ``logger=csv``) or names another choice than the run's (``fmap.name``: the
    command's default ``wavelet``, the run's ``ot``): those keys are the command's defaults of
    another choice, and a resume is the run's own choice."""
    parts = key.split(".")
    for depth in range(1, len(parts)):
        node = ".".join(parts[:depth])
        if not any(k.startswith(node + ".") for k in old):
            return False
        for ident in ("name", "_target_"):
            ours, theirs = old.get(f"{node}.{ident}"), new.get(f"{node}.{ident}")
            if ours is not None and theirs is not None and ours != theirs:
                return False
    return True


def _override_keys(overrides: Iterable[str]) -> tuple[str, ...] | None:
    keys = []
    for item in overrides:
        key = item.split("=", 1)[0].lstrip("+~")
        if key.startswith("hydra.") or key == "hydra":
            continue
        if key in GLOBAL_GROUPS:
            return None  # e.g. debug=tiny: it may have changed anything
        keys.append(key.split("@", 1)[0])
    return tuple(keys)


def _interpolating(flat: Mapping[str, Any], keys: tuple[str, ...]) -> tuple[str, ...]:
    """The leaves whose value interpolates one of ``keys`` (or a key below one of them)."""
    out = []
    for leaf, value in flat.items():
        refs = _INTERPOLATION.findall(value) if isinstance(value, str) else []
        if any(_matches(ref, keys) for ref in refs):
            out.append(leaf)
    return tuple(out)


def _matches(key: str, prefixes: Iterable[str]) -> bool:
    return any(key == p or key.startswith(p + ".") for p in prefixes)


def _flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in tree.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping) and v:
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in flat.items():
        node = out
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return out


def load_initial_weights(model: torch.nn.Module, path: str | Path) -> int:
    """Start a new run from a checkpoint's weights (``init_from=``): fine-tuning, not a resume.

    Only the network's weights are taken; the optimizer, the schedule, the step count, the
    data order and the config are the new run's own. ``path`` may be a shipped name
    (``pretrained``, ``pretrained_scan``).

    Returns:
        The checkpoint's step (for the log).

    Raises:
        CheckpointError: unreadable file, or weights of another architecture (names the keys or
            the shapes that differ).
    """
    from rfmnet.pretrained import resolve_checkpoint

    path = Path(resolve_checkpoint(path))
    ckpt = read_checkpoint(path)
    own = model.state_dict()
    theirs = ckpt["state_dict"]
    missing = sorted(set(own) - set(theirs))
    extra = sorted(set(theirs) - set(own))
    shapes = [
        f"{k}: {tuple(theirs[k].shape)} vs {tuple(own[k].shape)}"
        for k in sorted(set(own) & set(theirs))
        if tuple(theirs[k].shape) != tuple(own[k].shape)
    ]
    if missing or extra or shapes:
        detail = "; ".join(
            part
            for part in (
                f"missing {missing[:3]}" if missing else "",
                f"unexpected {extra[:3]}" if extra else "",
                f"shapes (checkpoint vs this run) {shapes[:3]}" if shapes else "",
            )
            if part
        )
        raise CheckpointError(
            f"init_from={path}: its weights do not fit this run's network ({detail}); use the "
            "checkpoint's backbone / fmap settings (its .hydra/config.yaml) or another checkpoint"
        )
    model.load_state_dict(theirs, strict=True)
    return int(ckpt.get("global_step", -1))
