"""Per-vertex feature extractors ("backbones") and their registry.

Every backbone is called as ``backbone(x, **fields)`` with ``x [V, C]`` or ``[B, V, C]`` (the
input descriptor, a shape's ``feat``) and returns ``[V, C_out]`` / ``[B, V, C_out]``; its
``required_fields`` attribute names the other shape fields it reads, and ``RFMNetModule`` passes
exactly those, by name (other fields are accepted and ignored). A class in any module of this
package registers itself with ``@BACKBONES.register("name")`` (:mod:`rfmnet.backbones.registry`).

Example::

    net = build_backbone("diffusionnet", in_channels=16)
    feats = net(hks, mass=mass, evals=evals, evecs=evecs, gradX=gx, gradY=gy)
"""

from __future__ import annotations

from rfmnet.backbones.diffusionnet import DiffusionNet
from rfmnet.backbones.registry import BACKBONES, build_backbone
from rfmnet.backbones.resmlp import ResMLP

__all__ = ["BACKBONES", "DiffusionNet", "ResMLP", "build_backbone"]
