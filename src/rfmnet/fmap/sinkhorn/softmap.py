"""The soft map ``P`` as a lazy operator (:class:`SoftMap`) and the functions that build it.

Lazy soft map. :class:`SoftMap` is ``P`` as an operator: ``P @ Z`` and ``P.dense()`` are autograd
nodes on top of the potentials. Every product folds its contribution to the feature gradient into
the potentials' backward pass, so any number of products costs one backward sweep and one
contraction pass. The downstream functional-map chain only needs ``P @ Phi_N``
(Eq. 7: ``P Phi_N C_w^T = (P Phi_N) C_w^T``), which
:class:`rfmnet.fmap.modules.FmapOutput` keeps as ``P_evecs_y``.

Cost scale. :func:`soft_map` computes ``scale = 1 / (2 sigma^2 mean(d))`` from the closed form of
``mean(d)`` (plain autograd) and hands ``(x, y, scale)`` to the custom nodes (see
:mod:`rfmnet.fmap.sinkhorn.kernel`, "Cost normalization").
"""

from __future__ import annotations

import torch

from rfmnet.batching import add_batch
from rfmnet.errors import ShapeError
from rfmnet.fmap.sinkhorn.autograd import ApplyFn, DenseFn, PotentialsFn
from rfmnet.fmap.sinkhorn.defaults import (
    DEFAULT_BLOCK_ELEMS,
    DEFAULT_COLLAPSE_EPS,
    DEFAULT_N_ITER,
    DEFAULT_SIGMA,
    check_args,
    log_marginals,
)


class SoftMap:
    """The Sinkhorn soft map ``P`` from M to N as an operator, never stored as a tensor.

    Supports what the functional-map chain needs: ``P @ Z`` (``Z`` ``[n, k]`` or ``[B, n, k]``),
    :meth:`dense` (materialize ``[m, n]``), ``shape``, ``ndim`` and ``unsqueeze(0)`` /
    ``squeeze(0)`` for batching helpers. All of them are differentiable w.r.t. the features.
    Other tensor operations are deliberately missing: use ``fmap`` mode ``"dense"`` for losses
    that read entries of ``P``.

    The feature gradient of every product is handed to the potentials' backward node (which runs
    after all of them), so that all products share one backward sweep. A backward pass that
    stops at ``Z`` (``torch.autograd.grad(out, [Z])`` with ``retain_graph=True``) leaves its
    share behind for the next backward pass through the same graph; do not mix the two.
    """

    def __init__(self, f, g, kernels, bufs, batched: bool) -> None:
        self._f, self._g, self._kernels, self._bufs = f, g, kernels, bufs
        self._batched = batched

    @property
    def shape(self) -> torch.Size:
        full = torch.Size([len(self._kernels), self._kernels[0].m, self._kernels[0].n])
        return full if self._batched else full[1:]

    @property
    def ndim(self) -> int:
        return 3 if self._batched else 2

    def dim(self) -> int:
        return self.ndim

    @property
    def dtype(self) -> torch.dtype:
        return self._f.dtype

    @property
    def device(self) -> torch.device:
        return self._f.device

    def unsqueeze(self, dim: int) -> SoftMap:
        if dim != 0 or self._batched:
            raise ShapeError("a SoftMap can only gain a leading batch axis (unsqueeze(0))")
        return SoftMap(self._f, self._g, self._kernels, self._bufs, batched=True)

    def squeeze(self, dim: int) -> SoftMap:
        if dim != 0 or not self._batched or len(self._kernels) != 1:
            raise ShapeError("only a batch of one SoftMap can be squeezed (squeeze(0))")
        return SoftMap(self._f, self._g, self._kernels, self._bufs, batched=False)

    def __matmul__(self, z: torch.Tensor) -> torch.Tensor:
        """``P @ z`` for ``z`` ``[n]``, ``[n, k]`` or (batched) ``[B, n, k]``."""
        vec = z.ndim == 1
        zz = z[:, None] if vec else z
        zz = zz if self._batched else zz.unsqueeze(0)
        if zz.ndim != 3 or zz.shape[0] != len(self._kernels) or zz.shape[1] != self.shape[-1]:
            raise ShapeError(
                f"cannot multiply the soft map {tuple(self.shape)} with {tuple(z.shape)}; the "
                f"right operand must have {self.shape[-1]} rows (vertices of N)"
            )
        out = ApplyFn.apply(self._f, self._g, zz, self._kernels)
        out = out if self._batched else out.squeeze(0)
        return out.squeeze(-1) if vec else out

    def dense(self) -> torch.Tensor:
        """``P`` as a tensor ``[B, m, n]`` (or ``[m, n]``); rows sum to 1."""
        p = DenseFn.apply(self._f, self._g, self._kernels, self._bufs)
        return p if self._batched else p.squeeze(0)

    def __getattr__(self, name: str):
        raise AttributeError(
            f"SoftMap has no attribute {name!r}: in fmap modes 'lean' and 'online' P is never "
            "materialized and supports only P @ Z, .dense(), .shape; use mode='dense' for a "
            "loss that reads entries of P"
        )

    def __repr__(self) -> str:
        return f"SoftMap(shape={tuple(self.shape)}, dtype={self.dtype})"


def soft_map(
    feat_x: torch.Tensor,
    feat_y: torch.Tensor,
    sigma: float = DEFAULT_SIGMA,
    n_iter: int = DEFAULT_N_ITER,
    eps: float = DEFAULT_COLLAPSE_EPS,
    storage: str = "lean",
    block_elems: int = DEFAULT_BLOCK_ELEMS,
    mass_x: torch.Tensor | None = None,
    mass_y: torch.Tensor | None = None,
) -> SoftMap:
    """Sinkhorn soft map (Eq. 3) as a lazy :class:`SoftMap`, with exact unrolled gradients.

    Args:
        feat_x: ``[B, m, q]`` or ``[m, q]`` features of the source shape M.
        feat_y: ``[B, n, q]`` or ``[n, q]`` features of the target shape N.
        sigma: entropic temperature (0.1 in the authors' code).
        n_iter: Sinkhorn rounds (10 in the authors' code).
        eps: collapse guard (see :mod:`rfmnet.fmap.sinkhorn.reference`).
        storage: ``"lean"`` (one ``[m, n]`` buffer per pair) or ``"online"`` (none).
        block_elems: entries of each temporary block (memory/speed trade-off).
        mass_x: ``[B, m]`` or ``[m]`` row marginal weights (``None``: uniform, the authors').
        mass_y: ``[B, n]`` or ``[n]`` column marginal weights (``None``: uniform).

    Returns:
        ``P`` as an operator of shape ``[B, m, n]`` (or ``[m, n]``).
    """
    check_args(sigma, n_iter, storage=storage, feat_x=feat_x, feat_y=feat_y)
    (fx, fy), batched = add_batch([feat_x, feat_y], [2, 2], ["feat_x", "feat_y"])
    if fx.shape[0] != fy.shape[0]:
        raise ShapeError(f"batch sizes differ: feat_x {tuple(fx.shape)}, feat_y {tuple(fy.shape)}")
    mu = torch.cat([fx, fy], dim=1).mean(dim=1, keepdim=True).detach()  # [B, 1, q]
    xc, yc = fx - mu, fy - mu
    log_a = log_marginals(mass_x, fx, "mass_x")
    log_b = log_marginals(mass_y, fy, "mass_y")
    mean_d = _mean_cost(xc, yc, log_a, log_b)  # [B]
    safe = torch.where(mean_d > eps, mean_d, torch.ones_like(mean_d))
    scale = 1.0 / (2.0 * sigma**2 * safe)  # [B]
    sink: list = []
    f, g = PotentialsFn.apply(
        xc.contiguous(),
        yc.contiguous(),
        scale,
        int(n_iter),
        storage,
        int(block_elems),
        sink,
        log_a,
        log_b,
    )
    kernels, bufs = sink[0]
    return SoftMap(f, g, kernels, bufs, batched)


def _mean_cost(
    xc: torch.Tensor, yc: torch.Tensor, log_a: torch.Tensor | None, log_b: torch.Tensor | None
) -> torch.Tensor:
    """``E |x_i - y_j|^2`` over all pairs (weighted by the marginals), without the matrix:
    ``var(x) + var(y) + |mean(x) - mean(y)|^2``.

    Args:
        xc: ``[B, m, q]``; yc: ``[B, n, q]``; log_a: ``[B, m]`` or ``None``; log_b: ``[B, n]``
            or ``None`` (mean-1 weights in the log).

    Returns:
        ``[B]``.
    """

    def moments(z, log_w):
        w = None if log_w is None else torch.exp(log_w) / z.shape[1]  # [B, V], sums to 1
        zm = z.mean(dim=1) if w is None else (w[..., None] * z).sum(dim=1)  # [B, q]
        sq = (z - zm[:, None]).square().sum(-1)  # [B, V]
        return zm, sq.mean(-1) if w is None else (w * sq).sum(-1)

    xm, var_x = moments(xc, log_a)
    ym, var_y = moments(yc, log_b)
    return var_x + var_y + (xm - ym).square().sum(-1)


def sinkhorn_lean(
    feat_x: torch.Tensor,
    feat_y: torch.Tensor,
    sigma: float = DEFAULT_SIGMA,
    n_iter: int = DEFAULT_N_ITER,
    eps: float = DEFAULT_COLLAPSE_EPS,
    block_elems: int = DEFAULT_BLOCK_ELEMS,
    mass_x: torch.Tensor | None = None,
    mass_y: torch.Tensor | None = None,
) -> torch.Tensor:
    """Dense ``P`` with the memory-lean forward/backward: ``sinkhorn(mode="dense")``, the default.

    Peak extra memory for forward + backward is ``P`` plus its incoming gradient plus blocks.

    Args:
        feat_x: ``[B, m, q]`` or ``[m, q]``.
        feat_y: ``[B, n, q]`` or ``[n, q]``.
        sigma: entropic temperature.
        n_iter: Sinkhorn rounds.
        eps: collapse guard.
        block_elems: entries of each temporary block.
        mass_x: ``[B, m]`` or ``[m]`` row marginal weights (``None``: uniform).
        mass_y: ``[B, n]`` or ``[n]`` column marginal weights (``None``: uniform).

    Returns:
        ``P`` ``[B, m, n]`` (or ``[m, n]``), every row sums to 1.
    """
    return soft_map(feat_x, feat_y, sigma, n_iter, eps, "lean", block_elems, mass_x, mass_y).dense()
