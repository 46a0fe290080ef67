"""Pointwise maps from functional maps (spectral nearest neighbour) and back.

A pointwise map ``p2p [m]`` sends vertex ``i`` of M to vertex ``p2p[i]`` of N; its matrix is
``Pi[i, p2p[i]] = 1``. With ``C [kx, ky]`` mapping coefficients on N to coefficients on M,
``Phi_M ~ Pi Phi_N C^T``, so (SPEC "Pointwise map at test time")
``T(i) = argmin_j || Phi_M[i] - (Phi_N C^T)[j] ||``, found with a KD-tree (scipy ``cKDTree``)
in low dimensions and an exact blocked GEMM search above (see :func:`nearest_neighbors`); never
with a dense ``m x n`` distance matrix.
"""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import cKDTree

from rfmnet.batching import add_batch, drop_batch
from rfmnet.errors import ConfigError, ShapeError
from rfmnet.fmap.spectrum import Spectrum

KDTREE_MAX_DIM = 8  # above this, a KD-tree visits most leaves: blocked brute force is faster
_BLOCK_ELEMS = 1 << 22  # distance entries per block of the brute-force search (16 MiB, float32)


def nearest_neighbors(
    query: torch.Tensor, points: torch.Tensor, workers: int = 1, method: str = "auto"
) -> torch.Tensor:
    """Index of the nearest row of ``points`` for every row of ``query``.

    Args:
        query: ``[B, m, d]`` or ``[m, d]``.
        points: ``[B, n, d]`` or ``[n, d]``.
        workers: threads for the KD-tree queries (-1: all cores).
        method: ``kdtree`` (scipy ``cKDTree``), ``brute`` (exact blocked search with one GEMM per
            block of rows, a float32 screen and a float64 decision, never an ``m x n`` matrix),
            or ``auto``: the KD-tree up to ``KDTREE_MAX_DIM`` dimensions, brute force above
            (spectral embeddings have 30-200 dimensions, where a KD-tree query of 5K points
            takes seconds and the GEMM 50 ms).

    Returns:
        ``[B, m]`` (or ``[m]``) ``torch.long`` indices into ``points``, on the device of ``query``.
    """
    if method not in ("auto", "kdtree", "brute"):
        raise ConfigError(f"unknown nearest-neighbour method {method!r}; use auto, kdtree or brute")
    (qs, ps), batched = add_batch([query, points], [2, 2], ["query", "points"])
    if method == "auto":
        method = "kdtree" if qs.shape[-1] <= KDTREE_MAX_DIM else "brute"
    out = []
    for qb, pb in zip(qs, ps, strict=True):
        if method == "brute":
            out.append(_brute_force_nn(qb.detach(), pb.detach()))
            continue
        tree = cKDTree(pb.detach().cpu().double().numpy())
        _, idx = tree.query(qb.detach().cpu().double().numpy(), k=1, workers=workers)
        out.append(torch.from_numpy(np.asarray(idx, dtype=np.int64)))
    return drop_batch(torch.stack(out).to(query.device), batched)


def _brute_force_nn(query: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
    """Exact nearest neighbours ``[m]``, in blocks of rows: a float32 GEMM screens
    ``|p_j|^2 - 2 q.p_j``, and float64 decides among the candidates.

    The float32 screen is off by at most ``err`` per row (a bound on the rounding of a
    ``d``-term dot product and of the squared norms), so the true nearest point is among the
    ``j`` whose screened value is within ``2 err`` of the row's screened minimum. Those
    candidates (one or a few per row) get their float64 distances and the nearest wins (the
    first on a tie): the result is that of a float64 search, at the cost of a float32 one.
    """
    q, p = query.double(), points.double()
    centre = p.mean(dim=0, keepdim=True)  # distances do not change; precision does
    q, p = q - centre, p - centre
    q32, p32 = q.float(), p.float()
    p_sq = p32.square().sum(dim=1)  # [n]
    d = q.shape[1]
    unit = float(torch.finfo(torch.float32).eps)
    p_max = float(p.norm(dim=1).max()) if p.shape[0] else 0.0
    q_norm = q.norm(dim=1)
    rows = max(1, _BLOCK_ELEMS // max(p.shape[0], 1))
    out = torch.empty(q.shape[0], dtype=torch.long, device=q.device)
    for i0 in range(0, q.shape[0], rows):
        i1 = min(i0 + rows, q.shape[0])
        d2 = torch.addmm(p_sq[None, :], q32[i0:i1], p32.T, alpha=-2.0)
        err = (d + 4) * unit * (q_norm[i0:i1] + p_max).square()  # [r], float64
        low = d2.amin(dim=1).double()
        # 2.5 err: 2 err, and room for the rounding of the threshold itself
        rr, cc = torch.nonzero(d2 <= (low + 2.5 * err).to(d2.dtype)[:, None], as_tuple=True)
        exact = (q[i0:i1][rr] - p[cc]).square().sum(dim=1)  # float64 distances of the candidates
        best = torch.full((i1 - i0,), float("inf"), dtype=torch.float64, device=q.device)
        best.scatter_reduce_(0, rr, exact, reduce="amin")
        win = exact == best[rr]
        pick = torch.full((i1 - i0,), p.shape[0], dtype=torch.long, device=q.device)
        pick.scatter_reduce_(0, rr[win], cc[win], reduce="amin")
        out[i0:i1] = pick
    return out


def p2p_from_fmap(
    C: torch.Tensor, evecs_x: torch.Tensor, evecs_y: torch.Tensor, workers: int = 1
) -> torch.Tensor:
    """Pointwise map M -> N from a functional map by nearest neighbours in the spectral embedding.

    Only the first ``kx`` (``ky``) eigenvectors are used when more are given.

    Args:
        C: ``[B, kx, ky]`` or ``[kx, ky]`` functional map (coefficients on N to M).
        evecs_x: ``[B, m, >=kx]`` or ``[m, >=kx]`` eigenvectors of M.
        evecs_y: ``[B, n, >=ky]`` or ``[n, >=ky]`` eigenvectors of N.
        workers: threads for the KD-tree queries (-1: all cores).

    Returns:
        ``p2p`` ``[B, m]`` (or ``[m]``) ``torch.long``, ``p2p[i]`` a vertex of N.
    """
    (c, ex, ey), batched = add_batch([C, evecs_x, evecs_y], [2, 2, 2], ["C", "evecs_x", "evecs_y"])
    kx, ky = c.shape[-2:]
    if ex.shape[-1] < kx or ey.shape[-1] < ky:
        raise ShapeError(
            f"C {tuple(C.shape)} needs at least {kx} eigenvectors on M and {ky} on N, got "
            f"evecs_x {tuple(evecs_x.shape)} and evecs_y {tuple(evecs_y.shape)}"
        )
    emb_y = ey[..., :ky] @ c.transpose(-1, -2)  # [B, n, kx]
    p2p = nearest_neighbors(ex[..., :kx], emb_y, workers=workers)  # [B, m]
    return drop_batch(p2p, batched)


def fmap_from_p2p(p2p: torch.Tensor, spec_x: Spectrum, spec_y: Spectrum) -> torch.Tensor:
    """Functional map of a pointwise map: ``C = Phi_M^T A_M Pi Phi_N = Phi_M^T A_M Phi_N[p2p]``.

    Args:
        p2p: ``[B, m]`` or ``[m]`` integer map M -> N.
        spec_x: spectrum of M, ``evecs [B, m, kx]`` or ``[m, kx]`` (its eigenvectors and mass).
        spec_y: spectrum of N, ``evecs [B, n, ky]`` or ``[n, ky]`` (its eigenvectors).

    Returns:
        ``C`` ``[B, kx, ky]`` (or ``[kx, ky]``).
    """
    (pm,), batched = add_batch([p2p], [1], ["p2p"])
    sx, sy = spec_x.lift(batched, "spec_x"), spec_y.lift(batched, "spec_y")
    if pm.is_floating_point() or pm.is_complex():
        raise ShapeError(f"p2p must hold integer vertex indices, got dtype {p2p.dtype}")
    ey = sy.evecs
    n = ey.shape[-2]
    if pm.numel() and (int(pm.min()) < 0 or int(pm.max()) >= n):
        raise ShapeError(
            f"p2p has indices in [{int(pm.min())}, {int(pm.max())}] but N has {n} vertices; "
            "p2p must map vertices of M (spec_x) to vertices of N (spec_y)"
        )
    idx = pm.long().to(ey.device).unsqueeze(-1).expand(-1, -1, ey.shape[-1])  # [B, m, ky]
    pulled = torch.gather(ey, 1, idx)  # [B, m, ky] = Pi Phi_N
    return drop_batch(sx.project(pulled), batched)
