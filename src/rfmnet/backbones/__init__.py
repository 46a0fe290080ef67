"""Per-vertex feature extractors ("backbones") and their registry.

Every backbone is called as ``backbone(x, **fields)`` with ``x [V, C]`` or ``[B, V, C]`` (the
input descriptor, a shape's ``feat``) and returns ``[V, C_out]`` / ``[B, V, C_out]``; its
``required_fields`` attribute names the other shape fields it reads, and ``RFMNetModule`` passes
exactly those, by name (other fields are accepted and ignored).

Example::

    net = build_backbone("diffusionnet", in_channels=16)
    feats = net(hks, mass=mass, evals=evals, evecs=evecs, gradX=gx, gradY=gy)
"""

from __future__ import annotations

import inspect

from torch import nn

from rfmnet.backbones.diffusionnet import DiffusionNet
from rfmnet.backbones.resmlp import ResMLP
from rfmnet.errors import ConfigError

__all__ = ["BACKBONES", "DiffusionNet", "ResMLP", "build_backbone"]

BACKBONES: dict[str, type[nn.Module]] = {
    "diffusionnet": DiffusionNet,
    "resmlp": ResMLP,
}
"""Registry of backbone names (lower case) to classes."""


def build_backbone(name: str, **kw: object) -> nn.Module:
    """Instantiate a backbone by name.

    Args:
        name: a key of :data:`BACKBONES` (case-insensitive): ``"diffusionnet"`` or ``"resmlp"``.
        **kw: constructor arguments of that backbone.

    Returns:
        The module.

    Raises:
        ConfigError: unknown name, or arguments the backbone does not take.
    """
    key = str(name).lower()
    if key not in BACKBONES:
        raise ConfigError(f"unknown backbone {name!r}; valid names: {sorted(BACKBONES)}")
    cls = BACKBONES[key]
    params = inspect.signature(cls.__init__).parameters
    valid = [p for p in params if p != "self"]
    unknown = sorted(set(kw) - set(valid))
    if unknown:
        raise ConfigError(f"backbone {key!r} does not take {unknown}; its arguments are {valid}")
    missing = [
        p
        for p, v in params.items()
        if p != "self" and v.default is inspect.Parameter.empty and p not in kw
    ]
    if missing:
        raise ConfigError(f"backbone {key!r} needs {missing}; its arguments are {valid}")
    return cls(**kw)
