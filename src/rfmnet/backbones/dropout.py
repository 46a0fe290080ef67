"""Inverted dropout with a cheaper mask than ``torch.nn.Dropout`` on CPU.

``nn.Dropout`` draws its mask with ``bernoulli_``, which on CPU costs about 15 ms for a
``[5000, 128]`` activation (2 cores): with DiffusionNet's 8 dropout layers on both shapes of a
pair, a quarter of the backbone's forward + backward time. The same distribution is drawn here
from cheaper generators:

- ``p = 0.5`` (DiffusionNet's default): every bit of a uniform 32-bit integer is an independent
  fair coin, so one ``randint`` per 32 entries gives the mask (about 10x faster);
- any other ``p``: ``rand >= p`` (about 2.5x faster).

Kept entries are scaled by ``1 / (1 - p)`` as in ``nn.Dropout``, so evaluation needs no rescaling;
in eval mode (or with ``p = 0``) the module is the identity. Masks come from torch's global
generator, so ``torch.manual_seed`` makes them reproducible (not bit-identical to ``nn.Dropout``).
"""

from __future__ import annotations

import torch
from torch import nn

from rfmnet.errors import ConfigError

_BITS = 32


def _keep(like: torch.Tensor, p: float) -> torch.Tensor:
    """1 where an entry is kept (probability ``1 - p``), 0 where dropped: int64 or bool."""
    if p == 0.5:
        n = like.numel()
        words = torch.randint(0, 1 << _BITS, (-(-n // _BITS), 1), device=like.device)
        shifts = torch.arange(_BITS, device=like.device)
        bits = ((words >> shifts) & 1).flatten()[:n]
        return bits.view(like.shape)
    return torch.rand(like.shape, device=like.device) >= p


def dropout_mask(like: torch.Tensor, p: float) -> torch.Tensor:
    """A boolean keep-mask shaped like ``like``; each entry is kept with probability ``1 - p``.

    Args:
        like: the activation the mask is for (shape, device).
        p: drop probability in ``[0, 1)``.

    Returns:
        ``bool`` tensor, same shape and device as ``like``.
    """
    return _keep(like, p).bool()


def fast_dropout(x: torch.Tensor, p: float, training: bool = True) -> torch.Tensor:
    """Inverted dropout: ``x * mask / (1 - p)`` while training, ``x`` otherwise.

    The mask is made in ``x``'s dtype with the scale folded in, so the forward pass is one
    product and the backward pass reuses it (no bool-to-float conversion in either).
    """
    if not training or p == 0.0:
        return x
    return x * _keep(x, p).to(x.dtype).mul_(1.0 / (1.0 - p))


class FastDropout(nn.Module):
    """Drop-in replacement for ``nn.Dropout`` (same semantics, cheaper mask; see the module).

    Args:
        p: drop probability in ``[0, 1)``.
    """

    def __init__(self, p: float = 0.5) -> None:
        super().__init__()
        if not 0.0 <= float(p) < 1.0:
            raise ConfigError(f"dropout must be in [0, 1), got {p}")
        self.p = float(p)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return fast_dropout(x, self.p, self.training)

    def extra_repr(self) -> str:
        return f"p={self.p}"
