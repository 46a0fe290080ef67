"""Supervised losses: GeomFMNet's spectral loss and FMNet's soft geodesic error.

Ground truth comes as rows ``r``: vertex ``corres_x[r]`` of M corresponds to ``corres_y[r]`` of N
(0-based; ``-1`` marks a row missing on one of the shapes, which every function here ignores).

- :func:`gt_fmap` builds the ground-truth functional map ``C_gt [k_M, k_N]`` from those rows.
- :func:`fmap_sup_loss` is ``||C - C_gt||^2`` (GeomFMNet; the loss of the paper's Table 6).
- :func:`fmnet_soft_geodesic_loss` is FMNet's probability-weighted geodesic error of a soft map;
  :func:`fmnet_soft_rows` gives FMNet's soft map rows from a functional map when there is no
  Sinkhorn ``P`` (``fmap=lstsq``).
"""

from __future__ import annotations

import logging

import torch

from rfmnet.errors import ShapeError
from rfmnet.fmap.spectrum import Spectrum
from rfmnet.losses._common import check_index, check_reduction, gather_rows, lift, reduce_pairs

log = logging.getLogger(__name__)


def gt_fmap(
    corres_x: torch.Tensor, corres_y: torch.Tensor, spec_x: Spectrum, spec_y: Spectrum
) -> torch.Tensor:
    """Ground-truth functional map from corresponding rows, by area-weighted least squares.

    ``C_gt = Phi_M^T A_M Pi Phi_N`` needs the full pointwise map ``Pi``; the ground truth only
    gives rows. We therefore restrict ``pinv(Phi_M)`` to those rows: ``C_gt`` solves

    ``min_C  sum_r a_M[corres_x[r]] * || Phi_M[corres_x[r]] C - Phi_N[corres_y[r]] ||^2``,

    i.e. ``C_gt = pinv(W^1/2 Phi_M[cx]) W^1/2 Phi_N[cy]`` with ``W = diag(a_M[cx])`` (solved by
    QR; when the rows are rank-deficient, e.g. fewer valid rows than ``k_M``, by
    ``torch.linalg.pinv``, which returns the minimum-norm solution). When the rows cover every
    vertex of M exactly once this equals ``Phi_M^T A_M Pi Phi_N`` for mass-orthonormal ``Phi_M``
    (SPEC), and an identity pair gives ``I`` for any full-rank basis. Unlike ``Phi_M^T A_M``
    restricted to the rows, it stays correct when the rows are a subset of M's vertices or repeat
    a vertex (remeshed shapes whose ``.vts`` indexes a finer template).

    Args:
        corres_x: ``[B, R]`` or ``[R]`` long, vertex of M of each ground-truth row (``-1``:
            missing).
        corres_y: ``[B, R]`` or ``[R]`` long, vertex of N of each row (``-1``: missing).
        spec_x: spectrum of M, ``evecs [B, m, k_M]`` or ``[m, k_M]`` (all its eigenvectors are
            used; its vertex areas are the row weights).
        spec_y: spectrum of N, ``evecs [B, n, k_N]`` or ``[n, k_N]`` (all its eigenvectors).

    Returns:
        ``C_gt`` ``[B, k_M, k_N]`` (or ``[k_M, k_N]``).

    Raises:
        ShapeError: inconsistent shapes or non-integer indices.
        CorrespondenceError: indices out of range.
    """
    batched = spec_x.batched
    cx, cy, ex, ey, mx = lift(
        [corres_x, corres_y, spec_x.evecs, spec_y.evecs, spec_x.mass],
        [1, 1, 2, 2, 1],
        ["corres_x", "corres_y", "spec_x.evecs", "spec_y.evecs", "spec_x.mass"],
    )
    if cx.shape != cy.shape:
        raise ShapeError(
            f"corres_x {tuple(corres_x.shape)} and corres_y {tuple(corres_y.shape)} must have the "
            "same number of rows (row r of every .vts is the same template point)"
        )
    check_index(cx, ex.shape[-2], "corres_x", "M")
    check_index(cy, ey.shape[-2], "corres_y", "N")
    kx = ex.shape[-1]
    valid = (cx >= 0) & (cy >= 0)  # [B, R]
    n_valid = int(valid.sum(dim=1).min()) if valid.numel() else 0
    if n_valid < kx:
        log.warning(
            "gt_fmap: only %d valid ground-truth rows for k_M = %d eigenvectors; C_gt is "
            "underdetermined (minimum-norm solution). Use fewer eigenvectors or more rows.",
            n_valid,
            kx,
        )
    rows_x = gather_rows(ex, cx)  # [B, R, kx]
    rows_y = gather_rows(ey, cy)  # [B, R, ky]
    weight = gather_rows(mx, cx) * valid.to(mx.dtype)  # [B, R]
    sw = weight.clamp_min(0).sqrt().unsqueeze(-1)  # [B, R, 1]
    C = _weighted_lstsq(sw * rows_x, sw * rows_y)  # [B, kx, ky]
    return C if batched else C.squeeze(0)


def _weighted_lstsq(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Least-squares solution of ``a X = b`` for ``a [B, R, k]``, ``b [B, R, k']``.

    Householder QR (no squared condition number, any device, ~6x faster than an SVD) when ``a``
    has full column rank; ``torch.linalg.pinv`` (minimum-norm solution) otherwise.
    """
    n_rows, k = a.shape[-2:]
    if n_rows >= k:
        q, r = torch.linalg.qr(a)  # [B, R, k], [B, k, k]
        diag = torch.diagonal(r, dim1=-2, dim2=-1).abs()  # [B, k]
        rtol = torch.finfo(a.dtype).eps * max(n_rows, k)
        if bool((diag.amin(dim=-1) > rtol * diag.amax(dim=-1)).all()):
            return torch.linalg.solve_triangular(r, q.transpose(-1, -2) @ b, upper=True)
    return torch.linalg.pinv(a) @ b


def fmap_sup_loss(C: torch.Tensor, C_gt: torch.Tensor, reduction: str = "sum") -> torch.Tensor:
    """GeomFMNet's supervised spectral loss ``||C - C_gt||^2``.

    Args:
        C: ``[B, k_M, k_N]`` or ``[k_M, k_N]`` predicted functional map.
        C_gt: same shape, ground truth (e.g. from :func:`gt_fmap`).
        reduction: ``"sum"`` (squared Frobenius norm, as GeomFMNet and the paper's Table 6) or
            ``"mean"`` over the ``k_M * k_N`` entries. Batches are averaged over their pairs.

    Returns:
        Scalar loss.
    """
    check_reduction(reduction)
    if C.shape != C_gt.shape:
        raise ShapeError(
            f"C {tuple(C.shape)} and C_gt {tuple(C_gt.shape)} must have the same shape; build "
            "C_gt with the same numbers of eigenvectors as the predicted map"
        )
    c, g = lift([C, C_gt], [2, 2], ["C", "C_gt"])
    return reduce_pairs((c - g).square(), reduction)


def fmnet_soft_rows(
    C: torch.Tensor,
    evecs_x: torch.Tensor,
    evecs_y: torch.Tensor,
    corres_x: torch.Tensor,
    eps: float = 1e-12,
) -> torch.Tensor:
    """FMNet's soft map rows from a functional map, only at the ground-truth rows.

    With ``Phi_M ~ Pi Phi_N C^T``, ``Q = Phi_M C Phi_N^T`` approximates ``Pi`` (up to the mass of
    N). FMNet takes ``|Q|`` normalized in L2 and squares it; we do the same per row of M, so row
    ``r`` is the distribution ``Q[cx_r, j]^2 / sum_j Q[cx_r, j]^2`` over the vertices of N.
    Only the ``R`` needed rows are formed (``[R, n]``, never ``[m, n]``).

    Args:
        C: ``[B, k_M, k_N]`` or ``[k_M, k_N]`` functional map.
        evecs_x: ``[B, m, >=k_M]`` or ``[m, >=k_M]`` eigenvectors of M.
        evecs_y: ``[B, n, >=k_N]`` or ``[n, >=k_N]`` eigenvectors of N.
        corres_x: ``[B, R]`` or ``[R]`` long, vertices of M (``-1`` rows give row 0's values).
        eps: guard against an all-zero row.

    Returns:
        ``[B, R, n]`` (or ``[R, n]``) soft map rows, each summing to 1.
    """
    batched = C.ndim == 3
    c, ex, ey, cx = lift(
        [C, evecs_x, evecs_y, corres_x], [2, 2, 2, 1], ["C", "evecs_x", "evecs_y", "corres_x"]
    )
    kx, ky = c.shape[-2:]
    if ex.shape[-1] < kx or ey.shape[-1] < ky:
        raise ShapeError(
            f"C {tuple(C.shape)} needs at least {kx} eigenvectors on M and {ky} on N, got "
            f"evecs_x {tuple(evecs_x.shape)} and evecs_y {tuple(evecs_y.shape)}"
        )
    check_index(cx, ex.shape[-2], "corres_x", "M")
    rows = gather_rows(ex[..., :kx], cx) @ c  # [B, R, ky]
    q2 = (rows @ ey[..., :ky].transpose(-1, -2)).square()  # [B, R, n]
    soft = q2 / q2.sum(dim=-1, keepdim=True).clamp_min(eps)
    return soft if batched else soft.squeeze(0)


def fmnet_soft_geodesic_loss(
    P: torch.Tensor,
    geo_y_rows: torch.Tensor,
    corres_x: torch.Tensor,
    corres_y: torch.Tensor,
    rows_given: bool = False,
) -> torch.Tensor:
    """FMNet's soft geodesic error: ``mean_r sum_j P[corres_x[r], j] * d_N(j, corres_y[r])``.

    The caller provides the geodesic distances on N only for the rows needed:
    ``geo_y_rows[r, j] = d_N(corres_y[r], j)`` (row ``r`` holds the distances from the
    ground-truth target vertex ``corres_y[r]`` to every vertex of N, e.g. ``dist[corres_y]`` of a
    ``dist/*.mat`` matrix, or geodesic rows computed for those sources), never the full ``n x n``
    matrix. Rows with ``-1`` in either index are left out of the mean (their distances may be
    anything, NaN included).

    Args:
        P: ``[B, m, n]`` or ``[m, n]`` soft map from M to N (rows sum to 1); with
            ``rows_given=True`` instead the rows ``P[corres_x]`` themselves, ``[B, R, n]``.
        geo_y_rows: ``[B, R, n]`` or ``[R, n]`` distances on N from ``corres_y[r]``.
        corres_x: ``[B, R]`` or ``[R]`` long, vertex of M of each row (``-1``: missing).
        corres_y: ``[B, R]`` or ``[R]`` long, vertex of N of each row (``-1``: missing); it
            identifies the source of each distance row and marks missing rows.
        rows_given: ``P`` already holds the ground-truth rows (see :func:`fmnet_soft_rows`).

    Returns:
        Scalar loss: mean over the valid rows of each pair, then over the batch (a pair without
        valid rows contributes 0).
    """
    p, g, cx, cy = lift(
        [P, geo_y_rows, corres_x, corres_y],
        [2, 2, 1, 1],
        ["P", "geo_y_rows", "corres_x", "corres_y"],
    )
    n = p.shape[-1]
    R = cx.shape[-1]
    if cy.shape != cx.shape or g.shape[-2:] != (R, n):
        raise ShapeError(
            f"geo_y_rows {tuple(geo_y_rows.shape)} must be [R, n] with R = {R} ground-truth rows "
            f"(corres_x {tuple(corres_x.shape)}, corres_y {tuple(corres_y.shape)}) and n = {n} "
            "vertices of N (columns of P); row r holds the distances from corres_y[r]"
        )
    if rows_given and p.shape[-2] != R:
        raise ShapeError(f"with rows_given=True P must be [R, n] = [{R}, {n}], got {P.shape}")
    if not rows_given:
        check_index(cx, p.shape[-2], "corres_x", "M")
    check_index(cy, n, "corres_y", "N")
    valid = (cx >= 0) & (cy >= 0)  # [B, R]
    rows = p if rows_given else gather_rows(p, cx)  # [B, R, n]
    dist = torch.where(valid.unsqueeze(-1), g, torch.zeros((), dtype=g.dtype, device=g.device))
    per_row = (rows * dist).sum(dim=-1) * valid.to(rows.dtype)  # [B, R]
    count = valid.sum(dim=-1).clamp_min(1).to(rows.dtype)  # [B]
    return (per_row.sum(dim=-1) / count).mean()
