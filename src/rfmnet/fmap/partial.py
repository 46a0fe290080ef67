"""Spectral size of a partial shape (SPEC "Partial shapes").

A part M of a full shape N has a sparser spectrum. The full shape keeps ``k_N`` eigenpairs and the
part keeps those below the same frequency, ``k_M = max{ i : lam^M_i <= lam^N_{k_N} }`` (1-based,
at least 1), so ``C [k_M, k_N]`` is rectangular with a "slanted diagonal".
"""

from __future__ import annotations

import numpy as np
import torch

from rfmnet.errors import ConfigError, ShapeError


def partial_k(
    evals_partial: torch.Tensor | np.ndarray,
    evals_full: torch.Tensor | np.ndarray,
    k_full: int,
) -> int | torch.Tensor:
    """Number of eigenpairs to keep on a partial shape.

    Args:
        evals_partial: ``[kp]`` (or ``[B, kp]``) eigenvalues of the partial shape M, ascending.
        evals_full: ``[kf]`` (or ``[B, kf]``) eigenvalues of the full shape N, ascending.
        k_full: ``k_N``, eigenpairs kept on the full shape (``1 <= k_full <= kf``).

    Returns:
        ``k_M`` as an ``int`` for unbatched inputs, a ``[B]`` ``torch.long`` tensor for batched
        ones. ``k_M <= kp``: when every computed eigenvalue of M is below the threshold the answer
        is ``kp`` and more eigenpairs of M would be needed to know the true ``k_M``.

    Raises:
        ConfigError: ``k_full`` outside ``[1, kf]``.
    """
    lp = torch.as_tensor(evals_partial)
    lf = torch.as_tensor(evals_full)
    if lp.ndim not in (1, 2) or lf.ndim != lp.ndim:
        raise ShapeError(
            f"evals_partial {tuple(lp.shape)} and evals_full {tuple(lf.shape)} must both be [k] "
            "or both [B, k]"
        )
    if not 1 <= k_full <= lf.shape[-1]:
        raise ConfigError(
            f"k_full = {k_full} but the full shape has {lf.shape[-1]} eigenvalues; "
            f"use 1 <= k_full <= {lf.shape[-1]} or compute more eigenpairs"
        )
    threshold = lf[..., k_full - 1 : k_full].to(lp.dtype)  # [..., 1]
    idx = torch.arange(1, lp.shape[-1] + 1, device=lp.device)  # 1-based indices
    below = lp <= threshold  # [..., kp]
    k = torch.where(below, idx, torch.zeros_like(idx)).max(dim=-1).values.clamp_min(1)
    return int(k) if lp.ndim == 1 else k.long()
