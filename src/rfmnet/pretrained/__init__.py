"""The pretrained checkpoints that ship with the package (``ckpt_path=pretrained|pretrained_scan``).

``humans_default.ckpt`` (``pretrained``) is the default run (DiffusionNet on HKS + wavelet fmap +
unsupervised loss) trained on the embedded humans dataset; ``humans_scan_xyz.ckpt``
(``pretrained_scan``) the same network on xyz coordinates, trained with point-cloud twins
(``experiment=scan_humans_xyz``), for scans and partial shapes in the training bodies' frame.
``README.md`` here is their model card. They are package data: a wheel or an editable install
finds them next to this file. Should one be missing (a stripped copy), a command that needs it
says how to get one.
"""

from __future__ import annotations

import os
from pathlib import Path

from rfmnet.errors import ConfigError

PRETRAINED_DIR = Path(__file__).parent
PRETRAINED_CKPT = PRETRAINED_DIR / "humans_default.ckpt"
PRETRAINED_SCAN_CKPT = PRETRAINED_DIR / "humans_scan_xyz.ckpt"
PRETRAINED_NAME = "pretrained"
PRETRAINED_SCAN_NAME = "pretrained_scan"

__all__ = [
    "PRETRAINED_CKPT",
    "PRETRAINED_DIR",
    "PRETRAINED_NAME",
    "PRETRAINED_SCAN_CKPT",
    "PRETRAINED_SCAN_NAME",
    "pretrained_checkpoints",
    "resolve_checkpoint",
]


def pretrained_checkpoints() -> dict[str, Path]:
    """``{name: file}`` of the shipped checkpoints, the names a ``ckpt_path`` may give."""
    return {PRETRAINED_NAME: PRETRAINED_CKPT, PRETRAINED_SCAN_NAME: PRETRAINED_SCAN_CKPT}


def resolve_checkpoint(path: str | os.PathLike) -> str:
    """The checkpoint file a ``ckpt_path`` names: ``"pretrained"`` is :data:`PRETRAINED_CKPT`,
    ``"pretrained_scan"`` :data:`PRETRAINED_SCAN_CKPT`; any other value is returned as given (as
    a string).

    Raises:
        ConfigError: a shipped name whose checkpoint is missing.
    """
    named = pretrained_checkpoints()
    if str(path) not in named:
        return str(path)
    ckpt = named[str(path)]
    if not ckpt.is_file():
        raise ConfigError(
            f"ckpt_path={path}: the pretrained checkpoint {ckpt} is not installed; "
            "train one (python train.py) and pass its path "
            "(ckpt_path=outputs/train/.../checkpoints/last.ckpt), or copy a checkpoint of this "
            f"project to {ckpt}"
        )
    return str(ckpt)
