"""Checkpoint files: one safe reader for every command, and atomic writes.

- :func:`read_checkpoint` is the only way rfmnet reads a checkpoint (``train.py ckpt_path=`` and
  ``init_from=``, a resume through Lightning, ``eval.py``, ``match.py``, the export). It loads
  with ``torch.load(weights_only=True)``: tensors, containers and plain values only, so a
  pickle payload riding in a file never runs. Every refusal is a :class:`CheckpointError` that
  names the file and says why.
- :class:`AtomicCheckpointIO` saves to a temp file, fsyncs and renames (a kill during a save
  never leaves the only checkpoint unreadable), and loads through :func:`read_checkpoint`.
"""

from __future__ import annotations

import pickle
import re
from pathlib import Path
from typing import Any

import torch
from lightning.pytorch.plugins.io import TorchCheckpointIO

from rfmnet.atomic import atomic_open
from rfmnet.errors import ConfigError

#: how torch's weights-only unpickler names a global it refused
_GLOBAL = re.compile(r"Unsupported global: GLOBAL ([\w.]+)")

#: the keys every checkpoint of this project has (an evaluation-only export included)
REQUIRED_KEYS = ("state_dict", "global_step")


class CheckpointError(ConfigError):
    """A checkpoint cannot be read, or is refused."""


class UnsafeCheckpointError(CheckpointError):
    """A checkpoint holds objects that could run code: refused, and never a fallback's cue."""


def read_checkpoint(path: str | Path, map_location: Any = "cpu") -> dict:
    """The contents of checkpoint ``path``, loaded without running any code.

    Raises:
        UnsafeCheckpointError: the file holds objects other than tensors and plain values (a
            pickle that could run code: refused, never executed).
        CheckpointError: ``path`` is missing or a folder; the file is truncated, empty or not a
            torch file; or it is not a Lightning checkpoint.
    """
    path = Path(path)
    if path.is_dir():
        raise CheckpointError(
            f"checkpoint {path} is a folder, not a file; pass the .ckpt file itself (a run's "
            "are in its checkpoints/ folder, e.g. checkpoints/last.ckpt)"
        )
    if not path.is_file():
        raise CheckpointError(
            f"checkpoint {path} does not exist; pass a checkpoint that train.py wrote "
            "(e.g. outputs/train/.../checkpoints/last.ckpt) or ckpt_path=pretrained"
        )
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        found = _GLOBAL.search(str(exc))
        if found:  # the safe unpickler met a class or function: code it would have run
            raise UnsafeCheckpointError(
                f"checkpoint {path} holds objects other than tensors and plain values "
                f"({found.group(1)}), which could run code when unpickled: rfmnet refuses to "
                "load it. Checkpoints of train.py never hold such objects; use one of those (or "
                "re-export the weights from a source you trust)"
            ) from None
        raise _unreadable(path, exc) from exc
    except Exception as exc:  # truncated, empty, not a torch file, unreadable
        raise _unreadable(path, exc) from exc
    if not isinstance(ckpt, dict) or any(key not in ckpt for key in REQUIRED_KEYS):
        raise CheckpointError(
            f"checkpoint {path} is not a Lightning checkpoint (no state_dict/global_step); "
            "pass a checkpoint that train.py wrote"
        )
    return ckpt


def _unreadable(path: Path, exc: BaseException) -> CheckpointError:
    reason = f"{type(exc).__name__}: {str(exc).splitlines()[0][:120]}" if str(exc) else type(exc)
    return CheckpointError(
        f"checkpoint {path} is unreadable ({reason}); it is truncated or not a checkpoint: use "
        "another one (ckpt_path=PATH) or delete it"
    )


class AtomicCheckpointIO(TorchCheckpointIO):
    """Save to a temp file in the same folder, fsync, then rename over the destination
    (:func:`rfmnet.atomic.atomic_open`: the checkpoint's mode follows the umask); load through
    :func:`read_checkpoint` whatever ``weights_only`` Lightning passes."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path, storage_options=None) -> None:
        with atomic_open(path) as fh:
            torch.save(checkpoint, fh)

    def load_checkpoint(self, path, map_location=None, weights_only=None) -> dict[str, Any]:
        return read_checkpoint(path, map_location="cpu" if map_location is None else map_location)
