"""Multiscale wavelet-preservation filtering of a functional map, Eq. (6).

``C_w = sum_{s=0}^{L} diag(G_s(lam^M)) C diag(G_s(lam^N)) = W * C`` (elementwise) with
``W_ij = sum_s G_s(lam^M_i) G_s(lam^N_j)`` and ``G_s`` the Meyer filter bank of each shape
(its own ``lambda_max``). SPEC sums over the scaling function and the ``L`` wavelets (the default);
the paper's Eq. (6) writes only the wavelets ``l = 1..L``, available with
``include_scaling=False``.
"""

from __future__ import annotations

import torch

from rfmnet.batching import add_batch, drop_batch
from rfmnet.errors import ShapeError
from rfmnet.fmap.meyer import DEFAULT_N_SCALES, meyer_filters


def wavelet_weights(
    evals_x: torch.Tensor,
    evals_y: torch.Tensor,
    n_scales: int = DEFAULT_N_SCALES,
    include_scaling: bool = True,
) -> torch.Tensor:
    """Filter weights ``W_ij = sum_s G_s(lam^M_i) G_s(lam^N_j)``.

    Args:
        evals_x: ``[B, kx]`` or ``[kx]`` eigenvalues of M.
        evals_y: ``[B, ky]`` or ``[ky]`` eigenvalues of N.
        n_scales: ``L``, number of wavelets.
        include_scaling: include the scaling function ``G_0`` (SPEC default) or only wavelets.

    Returns:
        ``W`` ``[B, kx, ky]`` (or ``[kx, ky]``).
    """
    (lx, ly), batched = add_batch([evals_x, evals_y], [1, 1], ["evals_x", "evals_y"])
    gx = meyer_filters(lx, n_scales)  # [B, L+1, kx]
    gy = meyer_filters(ly, n_scales)  # [B, L+1, ky]
    if not include_scaling:
        gx, gy = gx[:, 1:], gy[:, 1:]
    return drop_batch(gx.transpose(-1, -2) @ gy, batched)


def wavelet_filter(
    C: torch.Tensor,
    evals_x: torch.Tensor,
    evals_y: torch.Tensor,
    n_scales: int = DEFAULT_N_SCALES,
    include_scaling: bool = True,
) -> torch.Tensor:
    """Wavelet-filtered functional map ``C_w = W * C`` (Eq. 6).

    Args:
        C: ``[B, kx, ky]`` or ``[kx, ky]`` functional map (e.g. from Eq. 4).
        evals_x: ``[B, kx]`` or ``[kx]`` eigenvalues of M.
        evals_y: ``[B, ky]`` or ``[ky]`` eigenvalues of N.
        n_scales: ``L``, number of wavelets.
        include_scaling: include the scaling function ``G_0`` (SPEC default) or only wavelets.

    Returns:
        ``C_w`` with the shape of ``C``.
    """
    if C.shape[-2] != evals_x.shape[-1] or C.shape[-1] != evals_y.shape[-1]:
        raise ShapeError(
            f"C {tuple(C.shape)} does not match evals_x {tuple(evals_x.shape)} and evals_y "
            f"{tuple(evals_y.shape)}; C must be [kx, ky] with the eigenvalues it was built from"
        )
    return C * wavelet_weights(evals_x, evals_y, n_scales, include_scaling)
