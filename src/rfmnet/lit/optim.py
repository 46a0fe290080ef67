"""The optimizer registry: the ``optim.name`` choice (``conf/optim/<name>.yaml``).

Every optimizer takes the model's parameters first and the config's options (``lr``,
``weight_decay``, ...) by keyword. The non-finite guard's deferred check adds ``fused=True``
(:meth:`~rfmnet.lit.guard.NonFiniteGuard.optimizer_options`) and hands the fused kernel its
``found_inf`` flag: an optimizer added here must take both, as these do.

>>> opt = build_optimizer("adam", model.parameters(), lr=1e-3)
"""

from __future__ import annotations

from collections.abc import Iterable

import torch

from rfmnet.registry import Registry

__all__ = ["OPTIMIZERS", "build_optimizer"]

OPTIMIZERS = Registry("optimizer")
"""Registry of ``optim.name`` choices to ``torch.optim`` classes."""
OPTIMIZERS.add("adam", torch.optim.Adam)
OPTIMIZERS.add("adamw", torch.optim.AdamW)
OPTIMIZERS.add("sgd", torch.optim.SGD)


def build_optimizer(
    name: str, params: Iterable[torch.nn.Parameter], **options: object
) -> torch.optim.Optimizer:
    """Build the optimizer of an ``optim`` config.

    Args:
        name: a name of :data:`OPTIMIZERS` (``adam``, ``adamw``, ``sgd``).
        params: the parameters to optimize.
        **options: the optimizer's keyword arguments (``lr``, ``weight_decay``, ...).

    Raises:
        ConfigError: unknown name, or options the optimizer does not take.
    """
    return OPTIMIZERS.build(name, params, **options)
