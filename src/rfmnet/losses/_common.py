"""Private helpers shared by the losses: batching, reductions, index checks.

Every loss works on a batch internally: :func:`lift` gives unbatched arguments a batch axis of one.
A loss is reduced within each pair (``"mean"`` over its entries or ``"sum"`` of them) and then
averaged over the pairs of a batch, so its value does not depend on the batch size and a batch of
one equals the unbatched call.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from rfmnet.batching import add_batch
from rfmnet.errors import ConfigError, CorrespondenceError, ShapeError

REDUCTIONS = ("mean", "sum")


def lift(
    tensors: Sequence[torch.Tensor | None], base_ndims: Sequence[int], names: Sequence[str]
) -> list[torch.Tensor | None]:
    """Give every tensor a leading batch axis if the first one has none.

    Args:
        tensors: the arguments, ``None`` allowed (passed through).
        base_ndims: number of dimensions of each argument without a batch axis.
        names: argument names, for error messages.

    Returns:
        The tensors, each with a batch axis ``[B, ...]``.

    Raises:
        ShapeError: when the arguments mix batched and unbatched tensors or have the wrong rank,
            or when their batch sizes differ.
    """
    out, _ = add_batch(tensors, base_ndims, names)
    sizes = {t.shape[0] for t in out if t is not None}
    if len(sizes) > 1:
        shapes = ", ".join(
            f"{n} {tuple(t.shape)}" for n, t in zip(names, tensors, strict=True) if t is not None
        )
        raise ShapeError(f"the arguments have different batch sizes: {shapes}")
    return out


def check_reduction(reduction: str) -> None:
    """Raise :class:`ConfigError` unless ``reduction`` is ``"mean"`` or ``"sum"``."""
    if reduction not in REDUCTIONS:
        raise ConfigError(
            f"unknown loss reduction {reduction!r}; valid choices: {', '.join(REDUCTIONS)}"
        )


def reduce_pairs(values: torch.Tensor, reduction: str) -> torch.Tensor:
    """Reduce ``[B, ...]`` per-entry values within each pair, then average over the batch.

    Args:
        values: ``[B, ...]`` non-negative per-entry terms (e.g. squared residuals).
        reduction: ``"mean"`` (over a pair's entries) or ``"sum"``.

    Returns:
        A scalar tensor.
    """
    check_reduction(reduction)
    flat = values.reshape(values.shape[0], -1)  # [B, entries]
    per_pair = flat.mean(dim=1) if reduction == "mean" else flat.sum(dim=1)  # [B]
    return per_pair.mean()


def check_index(idx: torch.Tensor, n: int, name: str, what: str) -> None:
    """Check a ground-truth index tensor: integer dtype, values in ``[0, n)`` or ``-1`` (missing).

    Args:
        idx: ``[B, R]`` indices.
        n: number of vertices of the shape they index.
        name: argument name, for error messages.
        what: the shape they index (``"M"`` / ``"N"``), for error messages.

    Raises:
        ShapeError: non-integer dtype.
        CorrespondenceError: an index below ``-1`` or ``>= n``.
    """
    if idx.is_floating_point() or idx.is_complex() or idx.dtype == torch.bool:
        raise ShapeError(f"{name} must hold integer vertex indices, got dtype {idx.dtype}")
    if idx.numel() == 0:
        return
    lo, hi = int(idx.min()), int(idx.max())
    if lo < -1 or hi >= n:
        raise CorrespondenceError(
            f"{name} holds indices in [{lo}, {hi}] but {what} has {n} vertices; indices must be "
            "0-based (subtract 1 from .vts files) and -1 only for missing rows"
        )


def gather_rows(values: torch.Tensor, idx: torch.Tensor) -> torch.Tensor:
    """Rows ``values[b, idx[b, r]]`` of a batch; ``-1`` (missing) indices read row 0.

    Args:
        values: ``[B, V, ...]`` per-vertex values.
        idx: ``[B, R]`` row indices (``-1`` allowed; mask those rows yourself).

    Returns:
        ``[B, R, ...]``.
    """
    safe = idx.long().clamp_min(0)
    index = safe.reshape(*safe.shape, *([1] * (values.ndim - 2))).expand(-1, -1, *values.shape[2:])
    return torch.gather(values, 1, index)
