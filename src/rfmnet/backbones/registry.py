"""The backbone registry: ``@BACKBONES.register("name")`` on a class in any module of
:mod:`rfmnet.backbones` makes it the ``backbone=name`` choice (names are case-insensitive).

A module that registers a backbone imports :data:`BACKBONES` from here, not from the package, so
that the package may import it back without a cycle; the registry imports every module of the
package on first use.
"""

from __future__ import annotations

from torch import nn

from rfmnet.registry import Registry

__all__ = ["BACKBONES", "build_backbone"]

BACKBONES = Registry("backbone", package="rfmnet.backbones", ignore_case=True)
"""Registry of backbone names (lower case) to classes."""


def build_backbone(name: str, **kw: object) -> nn.Module:
    """Instantiate a backbone by name.

    Args:
        name: a name of :data:`BACKBONES` (case-insensitive): ``"diffusionnet"``, ``"resmlp"``,
            or one registered in another module of the package.
        **kw: constructor arguments of that backbone.

    Returns:
        The module.

    Raises:
        ConfigError: unknown name, arguments the backbone does not take, or required ones
            missing.
    """
    return BACKBONES.build(name, **kw)
