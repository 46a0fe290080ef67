"""ZoomOut (Melzi et al. 2019): spectral upsampling refinement of a map.

Alternate ``p2p <- C_k`` (spectral nearest neighbour) and ``C_{k+step} <- p2p`` (projection of
the pointwise map on one more block of eigenvectors), growing ``k`` from ``k_start`` to ``k_end``.
Rectangular maps (partial shapes) grow both sizes by ``step``, each clipped at its own end.
"""

from __future__ import annotations

import torch

from rfmnet.errors import ConfigError, ShapeError
from rfmnet.fmap.p2p import fmap_from_p2p, p2p_from_fmap
from rfmnet.fmap.spectrum import Spectrum

DEFAULT_K_START = 32


def _pair(k: int | tuple[int, int]) -> tuple[int, int]:
    if isinstance(k, int):
        return k, k
    kx, ky = k
    return int(kx), int(ky)


@torch.no_grad()
def zoomout(
    init: torch.Tensor,
    spec_x: Spectrum,
    spec_y: Spectrum,
    k_start: int | tuple[int, int] | None = None,
    k_end: int | tuple[int, int] | None = None,
    step: int = 1,
    workers: int = 1,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Refine a map with ZoomOut.

    Args:
        init: either a functional map ``[B, kx0, ky0]`` / ``[kx0, ky0]`` (floating point) or a
            pointwise map ``[B, m]`` / ``[m]`` (integer dtype) from M to N.
        spec_x: spectrum of M, ``evecs [B, m, Kx]`` or ``[m, Kx]``, ``Kx >= k_end`` (its
            eigenvectors and mass).
        spec_y: spectrum of N, ``evecs [B, n, Ky]`` or ``[n, Ky]``, ``Ky >= k_end`` (its
            eigenvectors).
        k_start: starting size, an int (square) or ``(kx, ky)``. Default: the size of ``init``
            for a functional map (a smaller ``k_start`` truncates it), 32 for a pointwise map.
        k_end: final size, an int or ``(kx, ky)``; default: all the eigenpairs given.
        step: eigenvectors added per iteration (1 or 4 in the paper's experiments).
        workers: threads for the KD-tree queries (-1: all cores).

    Returns:
        ``(p2p, C)``: the refined pointwise map ``[B, m]`` / ``[m]`` (``torch.long``) and the
        final functional map ``[B, kx_end, ky_end]`` / ``[kx_end, ky_end]`` it was computed from.

    Raises:
        ConfigError: ``step < 1`` or ``k_start`` larger than ``k_end`` or than ``init``.
        ShapeError: ``k_end`` beyond the eigenvectors given.
    """
    if step < 1:
        raise ConfigError(f"zoomout step must be >= 1, got {step}")
    kx_end, ky_end = _end_sizes(spec_x, spec_y, k_end)
    is_p2p = not (init.is_floating_point() or init.is_complex())
    kx, ky = _start_sizes(init, is_p2p, k_start, kx_end, ky_end)
    if is_p2p:
        C = fmap_from_p2p(init, spec_x.truncate(kx), spec_y.truncate(ky))
    else:
        C = init[..., :kx, :ky]
    while True:
        p2p = p2p_from_fmap(C, spec_x.evecs, spec_y.evecs, workers=workers)
        if kx == kx_end and ky == ky_end:
            return p2p, C
        kx, ky = min(kx + step, kx_end), min(ky + step, ky_end)
        C = fmap_from_p2p(p2p, spec_x.truncate(kx), spec_y.truncate(ky))


def _end_sizes(
    spec_x: Spectrum, spec_y: Spectrum, k_end: int | tuple[int, int] | None
) -> tuple[int, int]:
    """``(kx_end, ky_end)``: ``k_end``, by default all the eigenvectors given; checked."""
    kx_max, ky_max = spec_x.k, spec_y.k
    kx_end, ky_end = (kx_max, ky_max) if k_end is None else _pair(k_end)
    if kx_end > kx_max or ky_end > ky_max:
        raise ShapeError(
            f"zoomout k_end = {(kx_end, ky_end)} but only {kx_max} eigenvectors on M and {ky_max} "
            "on N were given; compute more eigenpairs or lower k_end"
        )
    return kx_end, ky_end


def _start_sizes(
    init: torch.Tensor,
    is_p2p: bool,
    k_start: int | tuple[int, int] | None,
    kx_end: int,
    ky_end: int,
) -> tuple[int, int]:
    """``(kx, ky)`` to start from: ``k_start``, by default the size of a functional map ``init``
    (32, clipped at the end sizes, for a pointwise map); checked against ``init`` and the end."""
    if is_p2p:
        if k_start is None:
            kx, ky = min(DEFAULT_K_START, kx_end), min(DEFAULT_K_START, ky_end)
        else:
            kx, ky = _pair(k_start)
    else:
        kx, ky = init.shape[-2:] if k_start is None else _pair(k_start)
        if kx > init.shape[-2] or ky > init.shape[-1]:
            raise ConfigError(
                f"zoomout k_start = {(kx, ky)} is larger than the initial map {tuple(init.shape)}; "
                "leave k_start unset to start from the size of the map"
            )
    if kx > kx_end or ky > ky_end or kx < 1 or ky < 1:
        raise ConfigError(
            f"zoomout needs 1 <= k_start <= k_end, got {(kx, ky)} -> {(kx_end, ky_end)}"
        )
    return kx, ky
