"""The reference Sinkhorn: the soft pointwise map of Eq. (3) with plain autograd.

Follows the authors' code (SPEC "Sinkhorn as in the authors' code"):

1. cost ``d_ij = ||D_M[i] - D_N[j]||^2`` on the raw features, divided by its mean over the pair;
2. ``log K = -d / (2 sigma^2)``;
3. ``n_iter`` rounds of log-domain row then column normalization, then a final row
   normalization, so every row of ``P`` sums to 1 (``P[i]`` is a distribution over the vertices
   of N for vertex ``i`` of M). No convergence check, no dustbin.

Uniform marginals: every normalization makes rows (or columns) sum to 1. Using ``1/m`` and ``1/n``
instead only shifts ``log P`` by a constant that the next normalization removes, so the result is
the same.

Weighted marginals (``mass_x``, ``mass_y``; beyond the authors' code): the kernel is that of the
weighted measure, ``K diag(b)``, and the rows of the plan are normalized to ``a_i`` and the
columns to ``b_j``, the vertex weights divided by their mean
(``log_a``, ``log_b``, from :func:`~rfmnet.fmap.sinkhorn.defaults.log_marginals`); the final
row normalization still makes every row of ``P`` sum to 1. With the lumped vertex areas the
plan transports the surface's measure rather than its vertex count, so a region meshed 16 times
finer does not draw 16 times more of the source's mass. The mean that normalizes the cost is
then the weighted one, ``E_{i~a, j~b} d_ij``, so splitting a vertex into two coincident halves
changes nothing at all.

Collapse guard: when the features of the two shapes are (numerically) identical everywhere, the
mean cost is ~0. If it is ``<= eps`` the cost is *not* divided by it (dividing would amplify
rounding noise into an arbitrary map, or give NaN); the raw costs, all ~0, are used instead, so
``P`` is close to uniform (``1/n`` per entry) and gradients stay finite.

``sinkhorn_naive`` keeps every iterate for autograd (memory ``O(n_iter * m * n)``); it is the
reference (fmap mode ``naive``). :func:`rfmnet.fmap.sinkhorn.sinkhorn`, the entry point the rest of
the code calls, gives the same values and gradients with the memory-lean stabilized kernel of
:mod:`rfmnet.fmap.sinkhorn.kernel`.
"""

from __future__ import annotations

import torch

from rfmnet.batching import add_batch, drop_batch
from rfmnet.fmap.sinkhorn.defaults import (
    DEFAULT_COLLAPSE_EPS,
    DEFAULT_N_ITER,
    DEFAULT_SIGMA,
    log_marginals,
)


def pairwise_sq_dist(feat_x: torch.Tensor, feat_y: torch.Tensor) -> torch.Tensor:
    """Squared Euclidean distances between two feature sets.

    The features are centred on their joint mean first (distances do not change) so that a large
    common offset does not cost precision in ``|x|^2 + |y|^2 - 2 x.y``.

    Args:
        feat_x: ``[B, m, q]`` or ``[m, q]``.
        feat_y: ``[B, n, q]`` or ``[n, q]``.

    Returns:
        ``[B, m, n]`` (or ``[m, n]``) non-negative distances.
    """
    (fx, fy), batched = add_batch([feat_x, feat_y], [2, 2], ["feat_x", "feat_y"])
    mu = torch.cat([fx, fy], dim=1).mean(dim=1, keepdim=True).detach()  # [B, 1, q]
    fx, fy = fx - mu, fy - mu
    d = (
        fx.square().sum(-1).unsqueeze(-1)  # [B, m, 1]
        + fy.square().sum(-1).unsqueeze(-2)  # [B, 1, n]
        - 2.0 * fx @ fy.transpose(-1, -2)  # [B, m, n]
    )
    return drop_batch(d.clamp_min(0.0), batched)


def normalized_cost(
    feat_x: torch.Tensor,
    feat_y: torch.Tensor,
    eps: float = DEFAULT_COLLAPSE_EPS,
    log_a: torch.Tensor | None = None,
    log_b: torch.Tensor | None = None,
) -> torch.Tensor:
    """The Sinkhorn cost: squared distances divided by their mean over each pair.

    Args:
        feat_x: ``[B, m, q]`` or ``[m, q]``.
        feat_y: ``[B, n, q]`` or ``[n, q]``.
        eps: collapse guard; a pair whose mean cost is ``<= eps`` is left unnormalized.
        log_a: ``[B, m]`` (or ``[m]``) log of mean-1 vertex weights of M: the mean is then
            weighted by them (``None``: uniform).
        log_b: ``[B, n]`` (or ``[n]``) the same for N.

    Returns:
        ``[B, m, n]`` (or ``[m, n]``) cost with (weighted) mean 1 (or ~0 for collapsed
        features).
    """
    d = pairwise_sq_dist(feat_x, feat_y)
    if log_a is None and log_b is None:
        mean = d.mean(dim=(-2, -1), keepdim=True)
    else:  # E_{i ~ a, j ~ b} d_ij
        wa = d.new_ones(d.shape[:-1]) if log_a is None else torch.exp(log_a)  # [..., m]
        wb = d.new_ones(d.shape[:-2] + d.shape[-1:]) if log_b is None else torch.exp(log_b)
        mean = ((wa.unsqueeze(-1) * d).sum(-2) * wb).sum(-1) / (d.shape[-2] * d.shape[-1])
        mean = mean[..., None, None]
    # Replace the divisor (not the quotient) so no 0/0 appears, not even in the backward pass.
    safe = torch.where(mean > eps, mean, torch.ones_like(mean))
    return d / safe


def log_sinkhorn(
    log_k: torch.Tensor,
    n_iter: int = DEFAULT_N_ITER,
    log_a: torch.Tensor | None = None,
    log_b: torch.Tensor | None = None,
) -> torch.Tensor:
    """Log-domain Sinkhorn normalization of a kernel.

    Args:
        log_k: ``[..., m, n]`` log kernel.
        n_iter: rounds of (row, column) normalization before the final row normalization.
        log_a: ``[..., m]`` log row marginal (``None``: uniform).
        log_b: ``[..., n]`` log column marginal (``None``: uniform).

    Returns:
        ``[..., m, n]`` ``log P``; ``P`` has rows summing to 1.
    """
    log_p = log_k if log_b is None else log_k + log_b[..., None, :]  # the kernel K diag(b)
    for _ in range(n_iter):
        log_p = log_p - torch.logsumexp(log_p, dim=-1, keepdim=True)  # rows
        if log_a is not None:
            log_p = log_p + log_a[..., :, None]
        log_p = log_p - torch.logsumexp(log_p, dim=-2, keepdim=True)  # columns
        if log_b is not None:
            log_p = log_p + log_b[..., None, :]
    return log_p - torch.logsumexp(log_p, dim=-1, keepdim=True)


def sinkhorn_naive(
    feat_x: torch.Tensor,
    feat_y: torch.Tensor,
    sigma: float = DEFAULT_SIGMA,
    n_iter: int = DEFAULT_N_ITER,
    eps: float = DEFAULT_COLLAPSE_EPS,
    mass_x: torch.Tensor | None = None,
    mass_y: torch.Tensor | None = None,
) -> torch.Tensor:
    """Soft map from features with plain autograd (reference implementation).

    Args:
        feat_x: ``[B, m, q]`` or ``[m, q]`` features of the source shape M.
        feat_y: ``[B, n, q]`` or ``[n, q]`` features of the target shape N.
        sigma: entropic temperature; ``log K = -d / (2 sigma^2)`` on the mean-normalized cost.
        n_iter: Sinkhorn rounds.
        eps: collapse guard (see the module docstring).
        mass_x: ``[B, m]`` or ``[m]`` row marginal weights (``None``: uniform, the authors').
        mass_y: ``[B, n]`` or ``[n]`` column marginal weights (``None``: uniform).

    Returns:
        ``P`` ``[B, m, n]`` (or ``[m, n]``), every row sums to 1.
    """
    log_a = log_marginals(mass_x, feat_x, "mass_x")
    log_b = log_marginals(mass_y, feat_y, "mass_y")
    if feat_x.ndim == 2:
        log_a = None if log_a is None else log_a[0]
        log_b = None if log_b is None else log_b[0]
    cost = normalized_cost(feat_x, feat_y, eps, log_a, log_b)
    log_p = log_sinkhorn(-cost / (2.0 * sigma**2), n_iter=n_iter, log_a=log_a, log_b=log_b)
    return torch.exp(log_p)
