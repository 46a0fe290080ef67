"""The optimizer registry: the ``optim.name`` choice (``conf/optim/<name>.yaml``).

Every optimizer takes the model's parameters first and the config's options (``lr``,
``weight_decay``, ...) by keyword. The non-finite guard's deferred check adds ``fused=True``
(:meth:`~rfmnet.lit.guard.NonFiniteGuard.optimizer_options`) and hands the fused kernel its
``found_inf`` flag: an optimizer added here must take both, as these do.

>>> opt = build_optimizer("adam", model.parameters(), lr=1e-3)

The learning-rate schedule (``optim.schedule``): ``null``, a constant rate (the paper's "no
scheduler"), or ``cosine``, from ``lr`` down to ``final_lr_ratio * lr`` over ``schedule_steps``
optimizer steps (the run's ``trainer.max_steps`` when ``null``), then held there.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import torch

from rfmnet.errors import ConfigError
from rfmnet.registry import Registry

__all__ = [
    "DEFAULT_FINAL_LR_RATIO",
    "OPTIMIZERS",
    "SCHEDULES",
    "build_optimizer",
    "build_schedule",
    "check_schedule",
    "lr_factor",
    "schedule_length",
]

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


#: ``optim.schedule`` choices (``None``: a constant rate)
SCHEDULES = ("cosine",)
#: ``optim.final_lr_ratio`` when a config leaves it out
DEFAULT_FINAL_LR_RATIO = 0.01


def schedule_length(schedule_steps: int | None, max_steps) -> int | None:
    """The schedule's length: ``optim.schedule_steps``, else a positive ``trainer.max_steps``,
    else ``None`` (no length: :func:`check_schedule` refuses it)."""
    if schedule_steps is not None:
        return schedule_steps
    if isinstance(max_steps, int) and not isinstance(max_steps, bool) and max_steps > 0:
        return max_steps
    return None


def lr_factor(step: int, steps: int, final_ratio: float) -> float:
    """The multiple of the base rate at optimizer step ``step`` (0-based) of the cosine
    schedule: half a cosine from 1 at step 0 to ``final_ratio`` at step ``steps``, then
    ``final_ratio``."""
    done = min(max(step, 0), steps) / steps
    return final_ratio + (1.0 - final_ratio) * 0.5 * (1.0 + math.cos(math.pi * done))


def check_schedule(schedule: str | None, steps, final_ratio) -> None:
    """Raise ``ConfigError`` for an unknown schedule, a length that is not a positive integer
    or a final ratio outside ``(0, 1]``; ``None`` (a constant rate) passes."""
    if schedule is None:
        return
    if schedule not in SCHEDULES:
        raise ConfigError(
            f"optim.schedule={schedule!r}: use null (a constant rate) or one of "
            f"{', '.join(SCHEDULES)}"
        )
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ConfigError(
            f"optim.schedule={schedule} needs a length: optim.schedule_steps={steps!r} (null: "
            "trainer.max_steps, which must then be set)"
        )
    if isinstance(final_ratio, bool) or not isinstance(final_ratio, int | float):
        raise ConfigError(f"optim.final_lr_ratio={final_ratio!r}: must be a number in (0, 1]")
    if not 0 < final_ratio <= 1:
        raise ConfigError(f"optim.final_lr_ratio={final_ratio!r}: must be in (0, 1]")


def build_schedule(
    optimizer: torch.optim.Optimizer,
    schedule: str | None,
    steps: int | None,
    final_ratio: float = DEFAULT_FINAL_LR_RATIO,
) -> torch.optim.lr_scheduler.LambdaLR | None:
    """The scheduler of ``optim.schedule`` on ``optimizer`` (stepped once per optimizer step),
    or ``None`` for a constant rate.

    Raises:
        ConfigError: see :func:`check_schedule`.
    """
    if schedule is None:
        return None
    check_schedule(schedule, steps, final_ratio)
    return torch.optim.lr_scheduler.LambdaLR(
        optimizer, lambda step: lr_factor(step, steps, final_ratio)
    )
