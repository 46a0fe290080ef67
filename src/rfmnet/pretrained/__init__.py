"""The pretrained checkpoint that ships with the package (``ckpt_path=pretrained``).

``humans_default.ckpt`` is the default run (DiffusionNet + wavelet fmap + unsupervised loss)
trained on the embedded humans dataset; ``README.md`` here is its model card. It is package
data: a wheel or an editable install finds it next to this file. Should it be missing (a
stripped copy), a command that needs it says how to get one.
"""

from __future__ import annotations

import os
from pathlib import Path

from rfmnet.errors import ConfigError

PRETRAINED_DIR = Path(__file__).parent
PRETRAINED_CKPT = PRETRAINED_DIR / "humans_default.ckpt"
PRETRAINED_NAME = "pretrained"

__all__ = ["PRETRAINED_CKPT", "PRETRAINED_DIR", "PRETRAINED_NAME", "resolve_checkpoint"]


def resolve_checkpoint(path: str | os.PathLike) -> str:
    """The checkpoint file a ``ckpt_path`` names: ``"pretrained"`` is :data:`PRETRAINED_CKPT`,
    any other value is returned as given (as a string).

    Raises:
        ConfigError: ``"pretrained"`` and the packaged checkpoint is missing.
    """
    if str(path) != PRETRAINED_NAME:
        return str(path)
    if not PRETRAINED_CKPT.is_file():
        raise ConfigError(
            f"ckpt_path=pretrained: the pretrained checkpoint {PRETRAINED_CKPT} is not installed; "
            "train one (python train.py) and pass its path "
            "(ckpt_path=outputs/train/.../checkpoints/last.ckpt), or copy a checkpoint of this "
            f"project to {PRETRAINED_CKPT}"
        )
    return str(PRETRAINED_CKPT)
