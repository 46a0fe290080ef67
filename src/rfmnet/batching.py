"""Helpers that let a function accept batched ``[B, ...]`` and unbatched tensors alike.

The public functions of :mod:`rfmnet.fmap` and :mod:`rfmnet.losses` work on a batch
internally: ``add_batch`` lifts unbatched arguments to a batch of one and ``drop_batch`` undoes
it on the results, so each function returns the same kind (batched or not) it was given.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from rfmnet.errors import ShapeError


def add_batch(
    tensors: Sequence[torch.Tensor | None], base_ndims: Sequence[int], names: Sequence[str]
) -> tuple[list[torch.Tensor | None], bool]:
    """Give every tensor a leading batch axis if the first one has none.

    Args:
        tensors: the arguments, ``None`` allowed (passed through).
        base_ndims: number of dimensions of each argument without a batch axis.
        names: argument names, for error messages.

    Returns:
        The tensors, each with a batch axis, and whether the input was batched.

    Raises:
        ShapeError: when the arguments mix batched and unbatched tensors or have the wrong rank.
    """
    first = next(i for i, t in enumerate(tensors) if t is not None)
    batched = tensors[first].ndim == base_ndims[first] + 1
    out: list[torch.Tensor | None] = []
    for t, nd, name in zip(tensors, base_ndims, names, strict=True):
        if t is None:
            out.append(None)
            continue
        want = nd + 1 if batched else nd
        if t.ndim != want:
            kind = "batched" if batched else "unbatched"
            raise ShapeError(
                f"{name} has {t.ndim} dimensions {tuple(t.shape)}, expected {want} because the "
                f"inputs are {kind} ({names[first]} has shape {tuple(tensors[first].shape)}); "
                "pass all arguments with a leading batch axis or none of them"
            )
        out.append(t if batched else t.unsqueeze(0))
    return out, batched


def drop_batch(t: torch.Tensor, batched: bool) -> torch.Tensor:
    """Remove the batch axis added by :func:`add_batch` (no-op if the input was batched)."""
    return t if batched else t.squeeze(0)
