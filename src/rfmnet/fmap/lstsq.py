"""Functional map from descriptor preservation, Eq. (2), optionally with Laplacian commutativity.

``D_hat = pinv(Phi) D`` are the spectral coefficients of the features; ``C [kx, ky]`` solves
``C D_hat_N = D_hat_M`` in the least-squares sense, ``C = D_hat_M pinv(D_hat_N)``. That needs at
least ``ky`` linearly independent features (``q >= ky``).

With ``lambda_reg = mu > 0`` (GeomFmaps) the energy gains the Laplacian-commutativity term
``mu * sum_ij C_ij^2 (lam^N_j - lam^M_i)^2``. Its normal equations decouple by rows; row ``i``
solves ``(D_hat_N D_hat_N^T + mu diag((lam^N_j - lam^M_i)^2)) c_i = D_hat_N d_hat_M,i``, all rows
at once as one ``[B, kx, ky, ky]`` batched ``torch.linalg.solve``.
"""

from __future__ import annotations

import torch

from rfmnet.batching import add_batch, drop_batch
from rfmnet.errors import ConfigError, ShapeError
from rfmnet.fmap.spectral import spectral_project


def fmap_lstsq(
    feat_x: torch.Tensor,
    feat_y: torch.Tensor,
    evecs_x: torch.Tensor,
    evecs_y: torch.Tensor,
    mass_x: torch.Tensor,
    mass_y: torch.Tensor,
    evals_x: torch.Tensor | None = None,
    evals_y: torch.Tensor | None = None,
    lambda_reg: float = 0.0,
) -> torch.Tensor:
    """Functional map ``C`` from features by least squares (Eq. 2).

    Args:
        feat_x: ``[B, m, q]`` or ``[m, q]`` features on M.
        feat_y: ``[B, n, q]`` or ``[n, q]`` features on N.
        evecs_x: ``[B, m, kx]`` or ``[m, kx]`` eigenvectors of M.
        evecs_y: ``[B, n, ky]`` or ``[n, ky]`` eigenvectors of N.
        mass_x: ``[B, m]`` or ``[m]`` vertex areas of M.
        mass_y: ``[B, n]`` or ``[n]`` vertex areas of N.
        evals_x: ``[B, kx]`` or ``[kx]`` eigenvalues of M, needed when ``lambda_reg > 0``.
        evals_y: ``[B, ky]`` or ``[ky]`` eigenvalues of N, needed when ``lambda_reg > 0``.
        lambda_reg: weight ``mu`` of the Laplacian-commutativity term; 0 for plain Eq. (2).

    Returns:
        ``C`` ``[B, kx, ky]`` (or ``[kx, ky]``).

    Raises:
        ConfigError: ``lambda_reg < 0``; ``lambda_reg > 0`` without eigenvalues; ``q < ky``
            without regularization (the system is underdetermined).
    """
    if lambda_reg < 0:
        raise ConfigError(f"lambda_reg must be >= 0, got {lambda_reg}")
    (fx, fy, ex, ey, mx, my, lx, ly), batched = add_batch(
        [feat_x, feat_y, evecs_x, evecs_y, mass_x, mass_y, evals_x, evals_y],
        [2, 2, 2, 2, 1, 1, 1, 1],
        ["feat_x", "feat_y", "evecs_x", "evecs_y", "mass_x", "mass_y", "evals_x", "evals_y"],
    )
    q, kx, ky = fx.shape[-1], ex.shape[-1], ey.shape[-1]
    if fy.shape[-1] != q:
        raise ShapeError(
            f"feat_x {tuple(feat_x.shape)} and feat_y {tuple(feat_y.shape)} have different "
            "feature dimensions; both shapes must go through the same feature extractor"
        )
    a = spectral_project(fx, ex, mx)  # [B, kx, q]  D_hat_M
    b = spectral_project(fy, ey, my)  # [B, ky, q]  D_hat_N

    if lambda_reg == 0:
        if q < ky:
            raise ConfigError(
                f"fmap_lstsq with q = {q} features and ky = {ky} eigenvectors is underdetermined "
                f"(Eq. 2 needs at least ky independent features); use >= {ky} output features, "
                f"fewer eigenvectors (k <= {q}), lambda_reg > 0, or the 'ot' / 'wavelet' fmap"
            )
        # C b = a  <=>  b^T C^T = a^T: least squares with the [B, q, ky] design matrix.
        c_t = torch.linalg.lstsq(b.transpose(-1, -2), a.transpose(-1, -2)).solution  # [B, ky, kx]
        return drop_batch(c_t.transpose(-1, -2), batched)

    if lx is None or ly is None:
        raise ConfigError(
            "fmap_lstsq with lambda_reg > 0 needs evals_x and evals_y (the Laplacian "
            "commutativity term); pass them or set lambda_reg = 0"
        )
    if lx.shape[-1] != kx or ly.shape[-1] != ky:
        raise ShapeError(
            f"evals_x {tuple(evals_x.shape)} / evals_y {tuple(evals_y.shape)} do not match the "
            f"number of eigenvectors kx = {kx}, ky = {ky}"
        )
    gram = b @ b.transpose(-1, -2)  # [B, ky, ky]
    rhs = a @ b.transpose(-1, -2)  # [B, kx, ky]; row i is D_hat_N d_hat_M,i
    penalty = (ly.unsqueeze(-2) - lx.unsqueeze(-1)).square()  # [B, kx, ky]
    system = gram.unsqueeze(1) + lambda_reg * torch.diag_embed(penalty)  # [B, kx, ky, ky]
    c = torch.linalg.solve(system, rhs.unsqueeze(-1)).squeeze(-1)  # [B, kx, ky]
    return drop_batch(c, batched)
