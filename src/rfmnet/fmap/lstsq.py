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
from rfmnet.fmap.spectrum import Spectrum


def fmap_lstsq(
    feat_x: torch.Tensor,
    feat_y: torch.Tensor,
    spec_x: Spectrum,
    spec_y: Spectrum,
    lambda_reg: float = 0.0,
) -> torch.Tensor:
    """Functional map ``C`` from features by least squares (Eq. 2).

    Args:
        feat_x: ``[B, m, q]`` or ``[m, q]`` features on M.
        feat_y: ``[B, n, q]`` or ``[n, q]`` features on N.
        spec_x: spectrum of M, ``evecs [B, m, kx]`` or ``[m, kx]`` (batched like the features);
            its eigenvalues enter only when ``lambda_reg > 0``.
        spec_y: spectrum of N, ``evecs [B, n, ky]`` or ``[n, ky]``.
        lambda_reg: weight ``mu`` of the Laplacian-commutativity term; 0 for plain Eq. (2).

    Returns:
        ``C`` ``[B, kx, ky]`` (or ``[kx, ky]``).

    Raises:
        ConfigError: ``lambda_reg < 0``; ``q < ky`` without regularization (the system is
            underdetermined).
    """
    if lambda_reg < 0:
        raise ConfigError(f"lambda_reg must be >= 0, got {lambda_reg}")
    (fx, fy), batched = add_batch([feat_x, feat_y], [2, 2], ["feat_x", "feat_y"])
    sx, sy = spec_x.lift(batched, "spec_x"), spec_y.lift(batched, "spec_y")
    q, ky = fx.shape[-1], sy.k
    if fy.shape[-1] != q:
        raise ShapeError(
            f"feat_x {tuple(feat_x.shape)} and feat_y {tuple(feat_y.shape)} have different "
            "feature dimensions; both shapes must go through the same feature extractor"
        )
    a = sx.project(fx)  # [B, kx, q]  D_hat_M
    b = sy.project(fy)  # [B, ky, q]  D_hat_N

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

    gram = b @ b.transpose(-1, -2)  # [B, ky, ky]
    rhs = a @ b.transpose(-1, -2)  # [B, kx, ky]; row i is D_hat_N d_hat_M,i
    penalty = (sy.evals.unsqueeze(-2) - sx.evals.unsqueeze(-1)).square()  # [B, kx, ky]
    system = gram.unsqueeze(1) + lambda_reg * torch.diag_embed(penalty)  # [B, kx, ky, ky]
    c = torch.linalg.solve(system, rhs.unsqueeze(-1)).squeeze(-1)  # [B, kx, ky]
    return drop_batch(c, batched)
