"""RFMNet's unsupervised loss, Eq. (7): ``||Phi_M - P Phi_N C_w^T||_F^2``.

Row ``i`` of ``Phi_M`` holds the spectral coefficients of the delta function at vertex ``i`` of M.
A soft map ``P [m, n]`` and a functional map ``C_w [k_M, k_N]`` (coefficients on N to
coefficients on M) that agree send it to the same place, ``Phi_M = P Phi_N C_w^T``. The authors'
code takes the mean of the squared residual (MSE), our default; ``reduction="sum"`` gives the
squared Frobenius norm of the paper.

Memory: the product is evaluated as ``P @ (Phi_N @ C_w^T)``, so the largest intermediate is
``[n, k_M]`` and nothing bigger than ``P`` itself is formed.
"""

from __future__ import annotations

import torch

from rfmnet.errors import ShapeError
from rfmnet.losses._common import check_reduction, lift, reduce_pairs


def rfm_unsup_loss(
    P: torch.Tensor,
    evecs_x: torch.Tensor,
    evecs_y: torch.Tensor,
    C_w: torch.Tensor,
    reduction: str = "mean",
    p_evecs_y: torch.Tensor | None = None,
) -> torch.Tensor:
    """Eq. (7): ``||Phi_M - P Phi_N C_w^T||^2``, mean (default) or sum of the squared residual.

    Only the first ``k_M`` (``k_N``) eigenvectors are used when more are given, so the
    precomputed basis of a shape can be passed whole.

    Args:
        P: ``[B, m, n]`` or ``[m, n]`` soft map from M to N (rows sum to 1).
        evecs_x: ``[B, m, >=k_M]`` or ``[m, >=k_M]`` eigenvectors ``Phi_M`` of M.
        evecs_y: ``[B, n, >=k_N]`` or ``[n, >=k_N]`` eigenvectors ``Phi_N`` of N.
        C_w: ``[B, k_M, k_N]`` or ``[k_M, k_N]`` functional map (the wavelet-filtered one in
            RFMNet), coefficients on N to coefficients on M.
        reduction: ``"mean"`` over the ``m * k_M`` residual entries (authors' code) or ``"sum"``
            (the squared Frobenius norm). Batches are averaged over their pairs either way.
        p_evecs_y: optional ``[B, m, k_N]`` (or ``[m, k_N]``) ``P Phi_N`` already computed for
            Eq. (4) (:attr:`FmapOutput.P_evecs_y`); then ``P`` is not multiplied again and the
            residual is ``Phi_M - (P Phi_N) C_w^T``, the same value.

    Returns:
        Scalar loss.

    Raises:
        ShapeError: inconsistent shapes.
        ConfigError: unknown ``reduction``.
    """
    check_reduction(reduction)
    p, ex, ey, c, q = lift(
        [P, evecs_x, evecs_y, C_w, p_evecs_y],
        [2, 2, 2, 2, 2],
        ["P", "evecs_x", "evecs_y", "C_w", "p_evecs_y"],
    )
    kx, ky = c.shape[-2:]
    m, n = p.shape[-2:]
    if ex.shape[-2] != m or ey.shape[-2] != n:
        raise ShapeError(
            f"P {tuple(P.shape)} must be [m, n] with m = rows of evecs_x {tuple(evecs_x.shape)} "
            f"and n = rows of evecs_y {tuple(evecs_y.shape)}; P maps M (x) to N (y)"
        )
    if ex.shape[-1] < kx or ey.shape[-1] < ky:
        raise ShapeError(
            f"C_w {tuple(C_w.shape)} needs at least {kx} eigenvectors on M and {ky} on N, got "
            f"evecs_x {tuple(evecs_x.shape)} and evecs_y {tuple(evecs_y.shape)}"
        )
    if q is not None and q.shape[-2:] != (m, ky):
        raise ShapeError(
            f"p_evecs_y {tuple(p_evecs_y.shape)} must be P @ evecs_y[..., :{ky}], [m={m}, {ky}]"
        )
    if q is not None:  # (P Phi_N) C_w^T: no second product with P
        residual = ex[..., :kx] - q @ c.transpose(-1, -2)  # [B, m, kx]
    else:
        residual = ex[..., :kx] - p @ (ey[..., :ky] @ c.transpose(-1, -2))  # [B, m, kx]
    return reduce_pairs(residual.square(), reduction)
