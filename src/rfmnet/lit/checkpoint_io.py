"""Atomic checkpoint writes: a kill during a save never leaves the only checkpoint unreadable."""

from __future__ import annotations

from typing import Any

import torch
from lightning.pytorch.plugins.io import TorchCheckpointIO

from rfmnet.atomic import atomic_open


class AtomicCheckpointIO(TorchCheckpointIO):
    """Save to a temp file in the same folder, fsync, then rename over the destination
    (:func:`rfmnet.atomic.atomic_open`: the checkpoint's mode follows the umask)."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path, storage_options=None) -> None:
        with atomic_open(path) as fh:
            torch.save(checkpoint, fh)
