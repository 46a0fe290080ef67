"""Axiomatic MWP refinement at test time (SPEC "Pointwise map at test time").

Alternate ``T <- C`` (spectral nearest neighbour) and ``C <- W * C(T)`` (the functional map of the
pointwise map, filtered by the Meyer wavelet weights of Eq. 6), ``n_iter`` times, at a fixed size.
"""

from __future__ import annotations

import torch

from rfmnet.errors import ConfigError
from rfmnet.fmap.meyer import DEFAULT_N_SCALES
from rfmnet.fmap.p2p import fmap_from_p2p, p2p_from_fmap
from rfmnet.fmap.spectrum import Spectrum
from rfmnet.fmap.wavelet import wavelet_filter

DEFAULT_MWP_ITERS = 5


@torch.no_grad()
def mwp_refine(
    C: torch.Tensor,
    spec_x: Spectrum,
    spec_y: Spectrum,
    n_iter: int = DEFAULT_MWP_ITERS,
    n_scales: int = DEFAULT_N_SCALES,
    include_scaling: bool = True,
    workers: int = 1,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Refine a (filtered) functional map by alternating pointwise recovery and wavelet filtering.

    Only the first ``kx`` / ``ky`` eigenpairs are used, with ``[kx, ky]`` the size of ``C``.

    Args:
        C: ``[B, kx, ky]`` or ``[kx, ky]`` initial map, e.g. the network's ``C_w``.
        spec_x: spectrum of M, ``evecs [B, m, >=kx]`` or ``[m, >=kx]``.
        spec_y: spectrum of N, ``evecs [B, n, >=ky]`` or ``[n, >=ky]``.
        n_iter: refinement rounds (5 in SPEC).
        n_scales: ``L``, number of wavelets.
        include_scaling: include the scaling function in the filter (SPEC default).
        workers: threads for the KD-tree queries (-1: all cores).

    Returns:
        ``(p2p, C)``: the pointwise map ``[B, m]`` / ``[m]`` (``torch.long``) recovered from the
        final filtered map ``C`` (same shape as the input ``C``).
    """
    if n_iter < 0:
        raise ConfigError(f"mwp n_iter must be >= 0, got {n_iter}")
    kx, ky = C.shape[-2:]
    sx, sy = spec_x.truncate(kx), spec_y.truncate(ky)
    for _ in range(n_iter):
        p2p = p2p_from_fmap(C, sx.evecs, sy.evecs, workers=workers)
        C_p2p = fmap_from_p2p(p2p, sx, sy)  # [B, kx, ky]
        C = wavelet_filter(C_p2p, sx.evals, sy.evals, n_scales, include_scaling)
    return p2p_from_fmap(C, sx.evecs, sy.evecs, workers=workers), C
