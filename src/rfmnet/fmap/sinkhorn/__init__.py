"""Sinkhorn soft maps (Eq. 3): one entry point, :func:`sinkhorn`, with the storage as ``mode``.

The Sinkhorn that training runs is :func:`sinkhorn` with ``mode="dense"`` (the default, also of
``fmap=ot`` / ``fmap=wavelet``): the stabilized kernel of :mod:`.kernel` behind the autograd nodes
of :mod:`.autograd`, ``P`` returned as a tensor. Every mode gives the values and gradients of the
reference :func:`sinkhorn_naive`.

Where things are:

- :mod:`.defaults`: ``sigma``, ``n_iter``, the collapse guard, block sizes, the modes, and
  :func:`check_args`, the one argument check of every entry point.
- :mod:`.reference`: the algorithm of the authors' code in plain autograd (the SPEC's Sinkhorn,
  ``mode="naive"``): :func:`pairwise_sq_dist`, :func:`normalized_cost`, :func:`log_sinkhorn`,
  :func:`sinkhorn_naive`.
- :mod:`.kernel`: :class:`~.kernel.StabilizedKernel`, one pair's log kernel and its Sinkhorn
  stages kept as potentials (forward iterations, exact reverse sweep, range checks, fallbacks,
  the GPU path); its docstring explains the method. :mod:`.sweep`: its backward pass (the
  reverse sweep and the contraction with the features). :mod:`.numerics`: its small vector
  helpers.
- :mod:`.autograd`: the three ``torch.autograd.Function`` nodes (potentials, ``P @ Z``, dense
  ``P``).
- :mod:`.softmap`: :class:`SoftMap`, ``P`` as a lazy operator; :func:`soft_map` builds one
  (``mode="lean"`` / ``"online"``), :func:`sinkhorn_lean` returns it dense (``mode="dense"``).
"""

from __future__ import annotations

import torch

from rfmnet.fmap.sinkhorn.defaults import (
    DEFAULT_BLOCK_ELEMS,
    DEFAULT_COLLAPSE_EPS,
    DEFAULT_N_ITER,
    DEFAULT_SIGMA,
    FMAP_MODES,
    MARGINALS,
    RANGE_LIMIT,
    STORAGES,
    TILE_ELEMS,
    check_args,
    check_marginals,
)
from rfmnet.fmap.sinkhorn.reference import (
    log_sinkhorn,
    normalized_cost,
    pairwise_sq_dist,
    sinkhorn_naive,
)
from rfmnet.fmap.sinkhorn.softmap import SoftMap, sinkhorn_lean, soft_map

__all__ = [
    "DEFAULT_BLOCK_ELEMS",
    "DEFAULT_COLLAPSE_EPS",
    "DEFAULT_N_ITER",
    "DEFAULT_SIGMA",
    "FMAP_MODES",
    "MARGINALS",
    "RANGE_LIMIT",
    "STORAGES",
    "TILE_ELEMS",
    "SoftMap",
    "check_args",
    "check_marginals",
    "log_sinkhorn",
    "normalized_cost",
    "pairwise_sq_dist",
    "sinkhorn",
    "sinkhorn_lean",
    "sinkhorn_naive",
    "soft_map",
]


def sinkhorn(
    feat_x: torch.Tensor,
    feat_y: torch.Tensor,
    sigma: float = DEFAULT_SIGMA,
    n_iter: int = DEFAULT_N_ITER,
    eps: float = DEFAULT_COLLAPSE_EPS,
    mode: str = "dense",
    block_elems: int = DEFAULT_BLOCK_ELEMS,
    mass_x: torch.Tensor | None = None,
    mass_y: torch.Tensor | None = None,
) -> torch.Tensor | SoftMap:
    """Soft pointwise map ``P`` from M to N (Eq. 3), as in the authors' code.

    Args:
        feat_x: ``[B, m, q]`` or ``[m, q]`` features of the source shape M.
        feat_y: ``[B, n, q]`` or ``[n, q]`` features of the target shape N.
        sigma: entropic temperature (0.1 in the authors' code).
        n_iter: Sinkhorn rounds (10 in the authors' code).
        eps: collapse guard (see :mod:`rfmnet.fmap.sinkhorn.reference`).
        mode: how ``P`` is computed and stored (:data:`FMAP_MODES`):

            - ``"dense"`` (default): the memory-lean custom autograd nodes (only the potentials of
              each iteration are kept; peak extra memory about ``P`` plus its gradient on CPU; on
              a GPU the kernels run in the log domain without host reads), ``P`` a tensor;
            - ``"naive"``: plain autograd through every iterate (the reference), ``P`` a tensor;
            - ``"lean"``: one ``[m, n]`` buffer per pair, ``P`` a :class:`SoftMap` operator;
            - ``"online"``: nothing ``[m, n]`` is allocated, ``P`` a :class:`SoftMap`.
        block_elems: entries of each temporary block (memory/speed trade-off; not ``naive``).
        mass_x: ``[B, m]`` or ``[m]`` positive weights of the rows' marginal, e.g. the lumped
            vertex areas of M (``fmap.marginals=area``); ``None``: uniform (the authors' code).
            Normalized to mean 1; no gradient flows into them.
        mass_y: ``[B, n]`` or ``[n]`` the same for the columns (N).

    Returns:
        ``P`` ``[B, m, n]`` (or ``[m, n]``), every row sums to 1: a tensor for ``naive`` and
        ``dense``, a :class:`SoftMap` for ``lean`` and ``online``. The same values and gradients
        in every mode.
    """
    check_args(sigma, n_iter, mode=mode, feat_x=feat_x, feat_y=feat_y)
    if mode == "naive":
        return sinkhorn_naive(feat_x, feat_y, sigma, n_iter, eps, mass_x, mass_y)
    if mode == "dense":
        return sinkhorn_lean(feat_x, feat_y, sigma, n_iter, eps, block_elems, mass_x, mass_y)
    return soft_map(
        feat_x, feat_y, sigma, n_iter, eps, mode, block_elems, mass_x=mass_x, mass_y=mass_y
    )
