"""The autograd nodes of the lean Sinkhorn, on top of :class:`StabilizedKernel`.

- :class:`PotentialsFn`: features ``(xc, yc, scale)`` to the final potentials ``(f_*, g_T)``;
  the forward pass runs :meth:`StabilizedKernel.forward` per pair, the backward pass its reverse
  sweep and the contraction with the features.
- :class:`ApplyFn`: ``P @ Z`` from the potentials; the feature part of its gradient is deposited
  in the kernel for the potentials' backward pass (one sweep for any number of products).
- :class:`DenseFn`: ``P`` as a tensor (the lean buffer itself when it holds ``P``).
"""

from __future__ import annotations

import torch
from torch.autograd.function import once_differentiable

from rfmnet.fmap.sinkhorn.kernel import StabilizedKernel, kernel_mode


def _stamp(kernels: list[StabilizedKernel]) -> None:
    """Record the buffers' version after the last write of the forward pass.

    The buffers of a batch are views of one tensor and share its version counter, so each
    kernel's own record is stale once the next pair's kernel has written its buffer.
    """
    for k in kernels:
        if k.buf is not None:
            k.version = k.buf._version


class PotentialsFn(torch.autograd.Function):
    """``(xc, yc, scale) -> (f_*, g_T)``; the kernels are handed out through ``sink``.

    ``log_a [B, m]`` / ``log_b [B, n]``: log marginals (constants, ``None``: uniform).
    """

    @staticmethod
    @kernel_mode
    def forward(ctx, xc, yc, scale, n_iter, storage, block_elems, sink, log_a=None, log_b=None):
        bsz, m, n = xc.shape[0], xc.shape[1], yc.shape[1]
        lean = storage == "lean"
        bufs = torch.empty(bsz, m, n, dtype=xc.dtype, device=xc.device) if lean else None
        kernels = []
        for b in range(bsz):
            kern = StabilizedKernel(
                xc[b],
                yc[b],
                scale[b],
                None if bufs is None else bufs[b],
                block_elems,
                None if log_a is None else log_a[b],
                None if log_b is None else log_b[b],
            )
            kern.forward(n_iter)
            kernels.append(kern)
        _stamp(kernels)
        ctx.kernels = kernels
        sink.append((kernels, bufs))
        f = torch.stack([k.f_star for k in kernels])
        g = torch.stack([k.g_last for k in kernels])
        return f, g

    @staticmethod
    @once_differentiable
    @kernel_mode
    def backward(ctx, fbar, gbar):
        grads = [k.backward(fbar[b], gbar[b]) for b, k in enumerate(ctx.kernels)]
        gx = torch.stack([gr[0] for gr in grads])
        gy = torch.stack([gr[1] for gr in grads])
        gs = torch.stack([gr[2] for gr in grads])
        return gx, gy, gs, None, None, None, None, None, None


class ApplyFn(torch.autograd.Function):
    """``(f_*, g_T, Z) -> P @ Z``; the feature part of its gradient goes to the potentials."""

    @staticmethod
    @kernel_mode
    def forward(ctx, f, g, z, kernels):
        q = torch.stack([k.mv(k.f_star, k.g_last, z[b]) for b, k in enumerate(kernels)])
        ctx.kernels = kernels
        ctx.save_for_backward(z, q)
        return q

    @staticmethod
    @once_differentiable
    @kernel_mode
    def backward(ctx, u):
        z, q = ctx.saved_tensors
        gf, gg, gz = [], [], []
        for b, k in enumerate(ctx.kernels):
            ptu = k.rmv(k.f_star, k.g_last, u[b])  # [n, k]: P^T U
            gf.append((u[b] * q[b]).sum(-1))
            gg.append((z[b] * ptu).sum(-1))
            gz.append(ptu)
            if ctx.needs_input_grad[0] or ctx.needs_input_grad[1]:
                k.pending.append((k.f_star, k.g_last, u[b], z[b], None))
        return torch.stack(gf), torch.stack(gg), torch.stack(gz), None


class DenseFn(torch.autograd.Function):
    """``(f_*, g_T) -> P [B, m, n]`` (the lean buffer itself when it holds ``P``)."""

    @staticmethod
    @kernel_mode
    def forward(ctx, f, g, kernels, bufs):
        ctx.kernels = kernels
        if bufs is not None:
            final = all([k.make_final() for k in kernels])
            _stamp(kernels)
            if final:
                return bufs.view_as(bufs)
        out = f.new_empty(len(kernels), kernels[0].m, kernels[0].n)
        for b, k in enumerate(kernels):
            for i0, i1 in k._row_spans():
                out[b, i0:i1] = k.stage_block(k.f_star, k.g_last, i0, i1)
        return out

    @staticmethod
    @once_differentiable
    @kernel_mode
    def backward(ctx, grad_p):
        gf, gg = [], []
        for b, k in enumerate(ctx.kernels):
            rows, cols = grad_p.new_empty(k.m), grad_p.new_zeros(k.n)
            for i0, i1 in k._row_spans():
                p_blk = k.stage_block(k.f_star, k.g_last, i0, i1)
                for t0, t1 in k._tiles(i0, i1):  # P * grad in a cache-sized scratch tile
                    pg = torch.mul(p_blk[t0 - i0 : t1 - i0], grad_p[b, t0:t1],
                                   out=k.block("tile", t0, t1))  # fmt: skip
                    torch.sum(pg, dim=1, out=rows[t0:t1])
                    cols += pg.sum(dim=0)
            gf.append(rows)
            gg.append(cols)
            k.pending.append((k.f_star, k.g_last, None, None, grad_p[b]))
        return torch.stack(gf), torch.stack(gg), None, None
