"""The backward pass of the stabilized kernel: the exact reverse sweep through the Sinkhorn
iterations and the contraction of the resulting ``Lbar`` with the features.

Reverse mode through the potential recursion of :mod:`rfmnet.fmap.sinkhorn.kernel` (see its
docstring): each normalization's Jacobian is its normalized stage matrix, so the sweep costs one
matrix-vector product per stage and leaves ``Lbar`` as a sum of stage matrices times rank-one
(or, from products with ``P``, dense) factors; :func:`contract` forms ``Lbar @ y``,
``Lbar^T @ x`` and the row/column sums in one blocked pass, and turns them into the gradients
w.r.t. the centred features and the cost scale.
"""

from __future__ import annotations

import torch

from rfmnet.fmap.sinkhorn.numerics import exp_, vexp


def reverse_sweep(kern, fbar: torch.Tensor, gbar: torch.Tensor):
    """Gradients w.r.t. ``(xc, yc, scale)`` of ``kern`` (a
    :class:`~rfmnet.fmap.sinkhorn.kernel.StabilizedKernel` after its forward pass), from those
    of ``(f_*, g_T)`` and the terms deposited by products with ``P``."""
    if kern.buf is not None and kern.buf._version != kern.version:
        raise RuntimeError(
            "the soft map P (or its storage) was modified in place after the Sinkhorn "
            "forward pass; clone P before editing it"
        )
    terms = kern.pending
    kern.pending = []
    ones_m = torch.ones(kern.m, 1, dtype=fbar.dtype, device=kern.device)
    ones_n = torch.ones(kern.n, 1, dtype=fbar.dtype, device=kern.device)
    terms.append((kern.f_star, kern.g_last, -fbar[:, None], ones_n, None))
    if kern.fs:
        gbar = gbar - kern.rmv(kern.f_star, kern.g_last, fbar)
        for t in range(len(kern.fs), 0, -1):  # through B_t, then A_t (normalized stages)
            f, gh, fh, g_prev = kern.fs[t - 1], kern.ghs[t], kern.fhs[t - 1], kern.gs[t - 1]
            fbar_t = -kern.mv(f, gh, gbar)
            terms.append((f, gh, ones_m, -gbar[:, None], None))
            terms.append((fh, g_prev, -fbar_t[:, None], ones_n, None))
            if t > 1:
                gbar = -kern.rmv(fh, g_prev, fbar_t)
    return contract(kern, terms)


def contract(kern, terms):
    """Contract ``Lbar = sum_terms exp(L0 + f + g) * (R S^T or G)`` with the features."""
    x1 = torch.cat([kern.xc, kern.xc.new_ones(kern.m, 1)], dim=1)  # [m, q + 1]
    y1 = torch.cat([kern.yc, kern.yc.new_ones(kern.n, 1)], dim=1)  # [n, q + 1]
    ly = torch.empty_like(x1)  # [Lbar @ y, rowsum Lbar]
    ltx = torch.zeros_like(y1)  # [Lbar^T @ x, colsum Lbar]
    ref = kern.contract_ref
    if ref is not None:
        lows, dense = [], []
        for f, g, rr, ss, gg in terms:
            a = torch.ones_like(f) if f is ref[0] else vexp(f - ref[0])
            b = torch.ones_like(g) if g is ref[1] else vexp(g - ref[1])
            if gg is None:
                lows.append((a[:, None] * rr, b[:, None] * ss))
            else:
                dense.append((f is ref[0] and g is ref[1], a, b, gg))
        r_all = torch.cat([lo[0] for lo in lows], dim=1)  # [m, rank]
        s_all = torch.cat([lo[1] for lo in lows], dim=1)  # [n, rank]
    else:
        groups: dict[tuple[int, int], list] = {}
        for term in terms:
            groups.setdefault((id(term[0]), id(term[1])), []).append(term)
    for i0, i1 in kern._row_spans():
        if ref is not None:
            stage = kern.stage_block(ref[0], ref[1], i0, i1)
            # the low-rank part in one GEMM per block (per tile, the [n, rank] factor would
            # be read again for every tile), then the dense terms and the scaling per tile
            w = torch.mm(r_all[i0:i1], s_all.T, out=kern.block("acc", i0, i1))
            for t0, t1 in kern._tiles(i0, i1):
                wt = w[t0 - i0 : t1 - i0]
                for is_ref, a, b, gg in dense:
                    if is_ref:  # scalings of 1
                        wt.add_(gg[t0:t1])
                    else:
                        wt.addcmul_(gg[t0:t1] * b[None, :], a[t0:t1, None])
                wt.mul_(stage[t0 - i0 : t1 - i0])
        else:
            w = kern.block("acc", i0, i1).zero_()
            log_blk = kern.log_block(i0, i1)
            for group in groups.values():
                f, g = group[0][0], group[0][1]
                e = exp_((log_blk + f[i0:i1, None]).add_(g[None, :]))
                inner = torch.zeros_like(w)
                for _, _, rr, ss, gg in group:
                    inner += rr[i0:i1] @ ss.T if gg is None else gg[i0:i1]
                w.addcmul_(e, inner)
        torch.mm(w, y1, out=ly[i0:i1])
        ltx.addmm_(w.T, x1[i0:i1])
    r, c = ly[:, -1], ltx[:, -1]
    ly, ltx = ly[:, :-1], ltx[:, :-1]
    s = kern.scale
    grad_x = (-2.0 * s) * (kern.xc * r[:, None] - ly)
    grad_y = (-2.0 * s) * (kern.yc * c[:, None] - ltx)
    lbar_d = (r * kern.xsq).sum() + (c * kern.ysq).sum() - 2.0 * (kern.xc * ly).sum()
    return grad_x, grad_y, -lbar_d
