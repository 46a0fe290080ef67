"""Residual per-vertex MLP on SHOT descriptors: the backbone for partial shapes.

Architecture (FMNet-style, as used by RFMNet for SHREC'16 cuts/holes)::

    x [V, 352] -> Linear(in, width)
               -> n_blocks x ResBlock:  h -> Linear -> BN -> ReLU -> (Dropout) -> Linear -> BN
                                         -> + h -> ReLU
               -> Linear(width, out)

Every vertex is a sample for BatchNorm: a ``[B, V, C]`` input is normalized over all ``B * V``
vertices (in training mode, batch statistics mix the shapes of a batch; in eval mode the running
statistics are used, so batched and unbatched calls agree). Padded vertices would enter the
training statistics, so do not pad batches for this backbone.

The call signature matches :class:`rfmnet.backbones.diffusionnet.DiffusionNet`:
``forward(x, **fields)`` accepts and ignores the spectral fields (``mass``, ``evals``, ``evecs``,
``gradX``, ``gradY``), so a training loop can call every backbone as ``backbone(x, **fields)``.
The input ``x`` is the SHOT descriptor (the ``shot`` field).
"""

from __future__ import annotations

import torch
from torch import nn

from rfmnet.backbones.dropout import FastDropout
from rfmnet.backbones.registry import BACKBONES
from rfmnet.errors import ConfigError, ShapeError

__all__ = ["ResMLP", "ResMLPBlock"]


class ResMLPBlock(nn.Module):
    """``ReLU(h + BN(Linear(Dropout(ReLU(BN(Linear(h)))))))`` on ``[N, C]`` rows.

    Args:
        width: channels ``C``.
        dropout: dropout probability between the two linear layers (``0`` disables it).
    """

    def __init__(self, width: int, dropout: float = 0.0) -> None:
        super().__init__()
        self.lin1 = nn.Linear(width, width)
        self.bn1 = nn.BatchNorm1d(width)
        self.lin2 = nn.Linear(width, width)
        self.bn2 = nn.BatchNorm1d(width)
        self.dropout = FastDropout(p=float(dropout)) if dropout else nn.Identity()

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        """Apply the block.

        Args:
            h: ``[N, C]`` (vertices of all shapes stacked).

        Returns:
            ``[N, C]``.
        """
        y = self.dropout(torch.relu(self.bn1(self.lin1(h))))
        return torch.relu(h + self.bn2(self.lin2(y)))


@BACKBONES.register("resmlp")
class ResMLP(nn.Module):
    """Residual MLP backbone for SHOT features.

    Args:
        in_channels: input channels (352 for SHOT).
        out_channels: output feature channels.
        width: hidden channels of the residual blocks.
        n_blocks: number of residual blocks (7 in RFMNet / FMNet).
        dropout: dropout probability inside the blocks.

    Attributes:
        required_fields: shape fields the backbone reads besides ``x`` (the input descriptor,
            SHOT with ``input_features: shot``): none.
    """

    required_fields: tuple[str, ...] = ()

    def __init__(
        self,
        in_channels: int = 352,
        out_channels: int = 352,
        width: int = 352,
        n_blocks: int = 7,
        dropout: float = 0.0,
    ) -> None:
        super().__init__()
        if int(in_channels) < 1 or int(out_channels) < 1 or int(width) < 1:
            raise ConfigError(
                "in_channels, out_channels and width must be >= 1, got "
                f"{in_channels}, {out_channels}, {width}"
            )
        if int(n_blocks) < 0:
            raise ConfigError(f"n_blocks must be >= 0, got {n_blocks}")
        if not 0.0 <= float(dropout) < 1.0:
            raise ConfigError(f"dropout must be in [0, 1), got {dropout}")
        self.in_channels = int(in_channels)
        self.out_channels = int(out_channels)
        self.first_linear = nn.Linear(self.in_channels, int(width))
        self.blocks = nn.ModuleList(
            ResMLPBlock(int(width), float(dropout)) for _ in range(int(n_blocks))
        )
        self.last_linear = nn.Linear(int(width), self.out_channels)

    def forward(self, x: torch.Tensor, **ignored: object) -> torch.Tensor:
        """Per-vertex features.

        Args:
            x: ``[V, C_in]`` or ``[B, V, C_in]`` SHOT descriptors.
            **ignored: spectral shape fields (``mass``, ``evals``, ``evecs``, ``gradX``,
                ``gradY``, ...), accepted for a uniform backbone call and not used.

        Returns:
            ``[V, C_out]`` or ``[B, V, C_out]``.
        """
        if x.dim() not in (2, 3) or x.shape[-1] != self.in_channels:
            raise ShapeError(
                f"x must be [V, {self.in_channels}] or [B, V, {self.in_channels}] (SHOT "
                f"descriptors), got {tuple(x.shape)}"
            )
        lead = x.shape[:-1]
        h = self.first_linear(x.reshape(-1, self.in_channels))  # [B*V, W]
        for block in self.blocks:
            h = block(h)
        return self.last_linear(h).reshape(*lead, self.out_channels)
