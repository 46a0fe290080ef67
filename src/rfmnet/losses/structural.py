"""SURFMNet-style structural penalties on a functional map ``C [k_M, k_N]``.

``C`` maps spectral coefficients on N to coefficients on M (SPEC). Each penalty is a squared
Frobenius norm, reduced by ``"sum"`` (default, as SURFMNet) or ``"mean"`` over the entries of a
pair, then averaged over the pairs of a batch:

- orthogonality (area preservation): ``||C^T C - I||^2``; for a rectangular ``C`` the Gram
  matrix of the smaller side is used (``C C^T`` when ``k_M < k_N``, the partial-shape case where
  only the rows of the "slanted diagonal" map can be orthonormal). For square ``C`` both Gram
  matrices give the same value (their eigenvalues are ``sigma_i^2 - 1`` alike).
- bijectivity: ``||C_xy C_yx - I||^2`` with ``C_xy`` the map of the pair (M, N) and ``C_yx`` that
  of (N, M); optionally also ``||C_yx C_xy - I||^2``.
- Laplacian commutativity (isometry): ``||C Lam_N - Lam_M C||^2 = sum_ij C_ij^2 (lam^N_j -
  lam^M_i)^2``, evaluated elementwise. The eigenvalues of both shapes are divided by their common
  maximum ``max(lam^M_kM, lam^N_kN)`` (one scale per pair, so ``lam^M = lam^N`` stays
  ``lam^M = lam^N`` and a partial shape's shorter spectrum keeps its place), which makes the term
  independent of the shapes' scale and of ``k`` and its weight transferable between datasets.
- descriptor preservation: ``||C D_hat_N - D_hat_M||^2`` with ``D_hat = Phi^T A D`` the spectral
  coefficients of the (learned) descriptors (:meth:`rfmnet.fmap.spectrum.Spectrum.project`).
"""

from __future__ import annotations

import torch

from rfmnet.errors import ShapeError
from rfmnet.losses._common import check_reduction, lift, reduce_pairs


def _eye_like(c: torch.Tensor, k: int) -> torch.Tensor:
    return torch.eye(k, dtype=c.dtype, device=c.device)


def orthogonality_penalty(C: torch.Tensor, reduction: str = "sum") -> torch.Tensor:
    """Orthogonality ``||C^T C - I||^2`` (``C C^T`` when ``C`` has fewer rows than columns).

    Args:
        C: ``[B, k_M, k_N]`` or ``[k_M, k_N]`` functional map.
        reduction: ``"sum"`` or ``"mean"`` over the ``min(k_M, k_N)^2`` entries of a pair.

    Returns:
        Scalar penalty.
    """
    check_reduction(reduction)
    (c,) = lift([C], [2], ["C"])
    kx, ky = c.shape[-2:]
    gram = c.transpose(-1, -2) @ c if kx >= ky else c @ c.transpose(-1, -2)  # [B, k, k]
    return reduce_pairs((gram - _eye_like(c, min(kx, ky))).square(), reduction)


def bijectivity_penalty(
    C_xy: torch.Tensor, C_yx: torch.Tensor, symmetric: bool = False, reduction: str = "sum"
) -> torch.Tensor:
    """Bijectivity ``||C_xy C_yx - I||^2`` (plus ``||C_yx C_xy - I||^2`` if ``symmetric``).

    Args:
        C_xy: ``[B, k_M, k_N]`` or ``[k_M, k_N]`` map of the pair (M, N).
        C_yx: ``[B, k_N, k_M]`` or ``[k_N, k_M]`` map of the reversed pair (N, M).
        symmetric: add the other composition, as SURFMNet's code does.
        reduction: ``"sum"`` or ``"mean"`` over the entries of each composition.

    Returns:
        Scalar penalty.
    """
    check_reduction(reduction)
    a, b = lift([C_xy, C_yx], [2, 2], ["C_xy", "C_yx"])
    kx, ky = a.shape[-2:]
    if b.shape[-2:] != (ky, kx):
        raise ShapeError(
            f"C_yx {tuple(C_yx.shape)} must be [{ky}, {kx}], the transpose shape of C_xy "
            f"{tuple(C_xy.shape)}: the map of the reversed pair (N, M)"
        )
    value = reduce_pairs((a @ b - _eye_like(a, kx)).square(), reduction)
    if symmetric:
        value = value + reduce_pairs((b @ a - _eye_like(a, ky)).square(), reduction)
    return value


def laplacian_penalty(
    C: torch.Tensor,
    evals_x: torch.Tensor,
    evals_y: torch.Tensor,
    normalize: bool = True,
    reduction: str = "sum",
    eps: float = 1e-12,
) -> torch.Tensor:
    """Laplacian commutativity ``||C Lam_N - Lam_M C||^2``, eigenvalues scaled by their max.

    Only the first ``k_M`` (``k_N``) eigenvalues are used when more are given.

    Args:
        C: ``[B, k_M, k_N]`` or ``[k_M, k_N]`` functional map.
        evals_x: ``[B, >=k_M]`` or ``[>=k_M]`` eigenvalues of M (ascending).
        evals_y: ``[B, >=k_N]`` or ``[>=k_N]`` eigenvalues of N (ascending).
        normalize: divide both spectra by ``max(max lam^M, max lam^N)`` of the pair (default);
            ``False`` uses the raw eigenvalues.
        reduction: ``"sum"`` or ``"mean"`` over the ``k_M * k_N`` entries.
        eps: guard for an all-zero spectrum.

    Returns:
        Scalar penalty.
    """
    check_reduction(reduction)
    c, lx, ly = lift([C, evals_x, evals_y], [2, 1, 1], ["C", "evals_x", "evals_y"])
    kx, ky = c.shape[-2:]
    if lx.shape[-1] < kx or ly.shape[-1] < ky:
        raise ShapeError(
            f"C {tuple(C.shape)} needs at least {kx} eigenvalues of M and {ky} of N, got "
            f"evals_x {tuple(evals_x.shape)} and evals_y {tuple(evals_y.shape)}"
        )
    lx, ly = lx[..., :kx], ly[..., :ky]
    if normalize:
        scale = torch.maximum(lx.amax(dim=-1), ly.amax(dim=-1)).clamp_min(eps)  # [B]
        lx, ly = lx / scale.unsqueeze(-1), ly / scale.unsqueeze(-1)
    gap = (ly.unsqueeze(-2) - lx.unsqueeze(-1)).square()  # [B, kx, ky]
    return reduce_pairs(c.square() * gap, reduction)


def descriptor_penalty(
    C: torch.Tensor, coef_x: torch.Tensor, coef_y: torch.Tensor, reduction: str = "sum"
) -> torch.Tensor:
    """Descriptor preservation ``||C D_hat_N - D_hat_M||^2`` on spectral coefficients.

    Only the first ``k_M`` (``k_N``) coefficient rows are used when more are given.

    Args:
        C: ``[B, k_M, k_N]`` or ``[k_M, k_N]`` functional map.
        coef_x: ``[B, >=k_M, q]`` or ``[>=k_M, q]`` coefficients ``D_hat_M = Phi_M^T A_M D_M``.
        coef_y: ``[B, >=k_N, q]`` or ``[>=k_N, q]`` coefficients ``D_hat_N``.
        reduction: ``"sum"`` or ``"mean"`` over the ``k_M * q`` entries.

    Returns:
        Scalar penalty.
    """
    check_reduction(reduction)
    c, a, b = lift([C, coef_x, coef_y], [2, 2, 2], ["C", "coef_x", "coef_y"])
    kx, ky = c.shape[-2:]
    if a.shape[-2] < kx or b.shape[-2] < ky or a.shape[-1] != b.shape[-1]:
        raise ShapeError(
            f"coef_x {tuple(coef_x.shape)} / coef_y {tuple(coef_y.shape)} must be [>= {kx}, q] "
            f"/ [>= {ky}, q] with the same q for C {tuple(C.shape)}; pass the spectral "
            "coefficients of the same descriptors on both shapes"
        )
    residual = c @ b[..., :ky, :] - a[..., :kx, :]  # [B, kx, q]
    return reduce_pairs(residual.square(), reduction)
