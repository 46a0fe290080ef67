"""The fused Eq. 3 -> 4 -> 6 -> 7 chain, a test oracle for the functional-map module + loss route.

It touches ``P`` once, through ``Q = P Phi_N``; the tests check that the module + loss route of
training (:mod:`rfmnet.fmap.modules`, :mod:`rfmnet.losses`) gives the same maps, loss and
gradients in every fmap mode. Imported by the tests of this folder as a top-level module (pytest
puts the folder of each test file on ``sys.path``).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from rfmnet.batching import drop_batch
from rfmnet.errors import ConfigError
from rfmnet.fmap.meyer import DEFAULT_N_SCALES
from rfmnet.fmap.sinkhorn import (
    DEFAULT_BLOCK_ELEMS,
    DEFAULT_N_ITER,
    DEFAULT_SIGMA,
    SoftMap,
    sinkhorn,
)
from rfmnet.fmap.spectral import spectral_project
from rfmnet.fmap.spectrum import Spectrum
from rfmnet.fmap.wavelet import wavelet_filter


@dataclass
class ChainOutput:
    """Result of :func:`soft_fmap_chain`.

    Attributes:
        C: ``[B, kx, ky]`` (or ``[kx, ky]``) filtered map (Eq. 6), or ``C_raw`` without wavelets.
        C_raw: Eq. (4) map ``Phi_M^T A_M P Phi_N``.
        loss: scalar Eq. (7) loss ``||Phi_M - P Phi_N C^T||^2`` (mean or sum, averaged over pairs).
        P: the soft map (a :class:`SoftMap`, or a tensor for ``mode="naive"``/``"dense"``).
    """

    C: torch.Tensor
    C_raw: torch.Tensor
    loss: torch.Tensor
    P: torch.Tensor | SoftMap


def soft_fmap_chain(
    feat_x: torch.Tensor,
    feat_y: torch.Tensor,
    spec_x: Spectrum,
    spec_y: Spectrum,
    sigma: float = DEFAULT_SIGMA,
    n_iter: int = DEFAULT_N_ITER,
    n_scales: int | None = DEFAULT_N_SCALES,
    include_scaling: bool = True,
    mode: str = "lean",
    reduction: str = "mean",
    block_elems: int = DEFAULT_BLOCK_ELEMS,
) -> ChainOutput:
    """Fused Eq. 3 -> 4 -> 6 -> 7 that touches ``P`` once, through ``Q = P Phi_N``.

    ``C_raw = Phi_M^T A_M Q``, ``C = W * C_raw``, and Eq. (7) uses ``P Phi_N C^T = Q C^T``, so one
    product with ``P`` serves the whole chain (the module + loss route needs two).

    Args:
        feat_x: ``[B, m, q]`` or ``[m, q]`` features of M.
        feat_y: ``[B, n, q]`` or ``[n, q]`` features of N.
        spec_x: spectrum of M, ``evecs [B, m, kx]`` or ``[m, kx]`` (all eigenpairs are used).
        spec_y: spectrum of N, ``evecs [B, n, ky]`` or ``[n, ky]``.
        sigma: entropic temperature.
        n_iter: Sinkhorn rounds.
        n_scales: Meyer wavelets ``L``; ``None`` skips Eq. (6) (``fmap=ot``).
        include_scaling: include the scaling function in the filter bank.
        mode: an fmap mode (see :func:`rfmnet.fmap.sinkhorn.sinkhorn`).
        reduction: ``"mean"`` (authors' code) or ``"sum"`` of the squared residual per pair.
        block_elems: entries of each temporary block.

    Returns:
        :class:`ChainOutput`.
    """
    if reduction not in ("mean", "sum"):
        raise ConfigError(f"unknown loss reduction {reduction!r}; valid choices: mean, sum")
    P = sinkhorn(feat_x, feat_y, sigma, n_iter, mode=mode, block_elems=block_elems)
    batched = spec_x.batched
    sx, sy = spec_x.lift(batched, "spec_x"), spec_y.lift(batched, "spec_y")
    p = P if batched else P.unsqueeze(0)
    q = p @ sy.evecs  # [B, m, ky]
    C_raw = spectral_project(q, sx.evecs, sx.mass)  # [B, kx, ky]
    if n_scales is None:
        C = C_raw
    else:
        C = wavelet_filter(C_raw, sx.evals, sy.evals, n_scales, include_scaling)
    residual = (sx.evecs - q @ C.transpose(-1, -2)).square().flatten(1)  # [B, m * kx]
    per_pair = residual.mean(1) if reduction == "mean" else residual.sum(1)
    return ChainOutput(
        C=drop_batch(C, batched),
        C_raw=drop_batch(C_raw, batched),
        loss=per_pair.mean(),
        P=P,
    )
