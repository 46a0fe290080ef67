"""Pointwise maps from functional maps and back, ZoomOut and MWP refinement."""

from __future__ import annotations

import pytest
import torch

from rfmnet.errors import ConfigError, ShapeError
from rfmnet.fmap import Spectrum
from rfmnet.fmap.functional import (
    fmap_from_p2p,
    fmap_lstsq,
    mwp_refine,
    nearest_neighbors,
    p2p_from_fmap,
    wavelet_filter,
    zoomout,
)


def _noisy_identity(n: int, frac: float, seed: int) -> torch.Tensor:
    """Identity map with a fraction of vertices sent to random vertices."""
    gen = torch.Generator().manual_seed(seed)
    p2p = torch.arange(n)
    bad = torch.randperm(n, generator=gen)[: int(frac * n)]
    p2p[bad] = torch.randint(0, n, (bad.numel(),), generator=gen)
    return p2p


def _identity_rate(p2p: torch.Tensor) -> float:
    return float((p2p == torch.arange(p2p.numel())).double().mean())


def _stack(specs: list[Spectrum]) -> Spectrum:
    """A batch of spectra with the same sizes."""
    fields = ("evecs", "evals", "mass")
    return Spectrum(*(torch.stack([getattr(s, f) for s in specs]) for f in fields))


def test_nearest_neighbors_exact():
    pts = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 5.0]])
    q = torch.tensor([[0.9, 0.2], [0.1, 4.0], [-1.0, -1.0]])
    nn = nearest_neighbors(q, pts)
    assert nn.dtype == torch.long
    assert nn.tolist() == [1, 2, 0]


def test_brute_force_is_exact_where_a_float32_search_is_not():
    """Neighbours a float32 GEMM cannot tell apart (gaps of 1e-5 on coordinates of size 30) and
    exact ties: the float32 screen with its float64 decision finds the float64 answer, the
    first point on a tie."""
    from rfmnet.fmap.p2p import _brute_force_nn

    gen = torch.Generator().manual_seed(0)
    base = torch.randn(40, 64, generator=gen, dtype=torch.float64) * 30.0
    pts = torch.cat(
        [base + 1e-5 * torch.randn(40, 64, generator=gen, dtype=torch.float64) for _ in range(6)]
    )  # six near-copies of every point
    q = base + 1e-5 * torch.randn(40, 64, generator=gen, dtype=torch.float64)
    exact = ((q[:, None, :] - pts[None]) ** 2).sum(-1).argmin(-1)  # float64, no GEMM
    screen = torch.addmm(pts.float().square().sum(1)[None], q.float(), pts.float().T, alpha=-2)
    assert not torch.equal(screen.argmin(-1), exact)  # float32 alone gets some wrong
    assert torch.equal(_brute_force_nn(q, pts), exact)
    twins = torch.cat([pts, pts])  # every point twice: the first copy wins
    assert torch.equal(_brute_force_nn(q, twins), exact)


@pytest.mark.parametrize("d", [3, 40])
def test_brute_force_and_kdtree_agree_in_blocks_and_batches(d, monkeypatch):
    import rfmnet.fmap.p2p as p2p_mod

    gen = torch.Generator().manual_seed(d)
    pts = torch.randn(2, 300, d, generator=gen, dtype=torch.float64) + 100.0  # a far offset
    q = torch.randn(2, 250, d, generator=gen, dtype=torch.float64) + 100.0
    kd = nearest_neighbors(q, pts, method="kdtree")
    monkeypatch.setattr(p2p_mod, "_BLOCK_ELEMS", 300 * 7)  # 7 rows per block, a ragged last one
    brute = nearest_neighbors(q, pts, method="brute")
    assert torch.equal(kd, brute)
    assert torch.equal(nearest_neighbors(q[0], pts[0]), kd[0])  # auto, unbatched
    exact = torch.cdist(q, pts).argmin(-1)
    assert torch.equal(brute, exact)
    with pytest.raises(ConfigError, match="method"):
        nearest_neighbors(q, pts, method="ball")


def test_identity_map_round_trip(bumpy):
    spec = bumpy.spectrum.truncate(30)
    ev, n = spec.evecs, spec.n_verts
    C = fmap_from_p2p(torch.arange(n), spec, spec)
    torch.testing.assert_close(C, torch.eye(30, dtype=torch.float64))
    p2p = p2p_from_fmap(torch.eye(20, dtype=torch.float64), bumpy.evecs, bumpy.evecs)
    assert p2p.dtype == torch.long and p2p.shape == (n,)
    assert torch.equal(p2p, torch.arange(n))
    # float32 inputs work the same.
    assert torch.equal(p2p_from_fmap(torch.eye(20), ev.float(), ev.float()), torch.arange(n))


def test_true_map_to_moved_copy_round_trip(bumpy, bumpy_moved):
    moved, gt = bumpy_moved
    C = fmap_from_p2p(gt, bumpy.spectrum.truncate(30), moved.spectrum.truncate(30))
    # An isometry's functional map is orthogonal and (distinct eigenvalues) diagonal up to sign.
    ones = torch.ones(30, dtype=torch.float64)
    torch.testing.assert_close(C.abs().diagonal(), ones, atol=1e-4, rtol=0)
    assert torch.equal(p2p_from_fmap(C, bumpy.evecs, moved.evecs), gt)


def test_batched_equals_unbatched(bumpy, bumpy_moved):
    moved, gt = bumpy_moved
    singles_x = [bumpy.spectrum.truncate(15), moved.spectrum.truncate(15)]
    singles_y = singles_x[::-1]

    spec_x, spec_y = _stack(singles_x), _stack(singles_y)
    p2p = torch.stack([gt, torch.argsort(gt)])
    C = fmap_from_p2p(p2p, spec_x, spec_y)
    assert C.shape == (2, 15, 15)
    back = p2p_from_fmap(C, spec_x.evecs, spec_y.evecs)
    for b in range(2):
        torch.testing.assert_close(C[b], fmap_from_p2p(p2p[b], singles_x[b], singles_y[b]))
        assert torch.equal(back[b], p2p_from_fmap(C[b], singles_x[b].evecs, singles_y[b].evecs))
    with pytest.raises(ShapeError, match="spec_x has a batch axis"):
        fmap_from_p2p(gt, spec_x, spec_y)


def test_bad_p2p_raises(bumpy):
    spec = bumpy.spectrum.truncate(5)
    ev, n = spec.evecs, spec.n_verts
    with pytest.raises(ShapeError, match="indices"):
        fmap_from_p2p(torch.full((n,), n), spec, spec)
    with pytest.raises(ShapeError, match="integer"):
        fmap_from_p2p(torch.zeros(n), spec, spec)
    with pytest.raises(ShapeError, match="eigenvectors"):
        p2p_from_fmap(torch.eye(6), ev, ev)


def test_zoomout_from_truncated_noisy_fmap_recovers_identity(bumpy):
    n = bumpy.evecs.shape[0]
    gen = torch.Generator().manual_seed(0)
    C0 = torch.eye(8, dtype=torch.float64) + 0.2 * torch.randn(8, 8, generator=gen).double()
    assert _identity_rate(p2p_from_fmap(C0, bumpy.evecs, bumpy.evecs)) < 0.9
    p2p, C = zoomout(C0, bumpy.spectrum, bumpy.spectrum, k_end=40)
    assert C.shape == (40, 40)
    assert torch.equal(p2p, torch.arange(n))
    torch.testing.assert_close(C, torch.eye(40, dtype=torch.float64))


def test_zoomout_from_noisy_p2p_recovers_identity(bumpy):
    n = bumpy.evecs.shape[0]
    init = _noisy_identity(n, 0.3, seed=1)
    p2p, C = zoomout(init, bumpy.spectrum, bumpy.spectrum, k_start=10, k_end=40, step=4)
    assert C.shape == (40, 40)
    assert torch.equal(p2p, torch.arange(n))


def test_rotated_shuffled_copy_spectral_pipeline(bumpy, bumpy_moved, hks):
    moved, gt = bumpy_moved
    # Intrinsic descriptors -> regularized Eq. (2) at k = 20 -> ZoomOut to 60.
    fx, fy = hks(bumpy.evals, bumpy.evecs), hks(moved.evals, moved.evecs)
    k = 20
    C = fmap_lstsq(fx, fy, bumpy.spectrum.truncate(k), moved.spectrum.truncate(k), lambda_reg=1e-3)
    p2p, C = zoomout(C, bumpy.spectrum, moved.spectrum, k_end=60)
    acc = float((p2p == gt).float().mean())
    assert acc > 0.99, acc
    dist = torch.linalg.norm(
        torch.from_numpy(moved.verts)[p2p] - torch.from_numpy(moved.verts)[gt], dim=-1
    )
    assert float(dist.mean()) < 1e-3


def test_zoomout_rectangular_and_batched(bumpy, bumpy_moved):
    moved, gt = bumpy_moved
    sx, sy = bumpy.spectrum, moved.spectrum
    C0 = fmap_from_p2p(gt, sx.truncate(10), sy.truncate(12))
    p2p, C = zoomout(C0, sx, sy, k_end=(30, 40), step=3)
    assert C.shape == (30, 40)
    assert torch.equal(p2p, gt)
    pb, Cb = zoomout(torch.stack([gt, gt]), _stack([sx] * 2), _stack([sy] * 2), 10, 30)
    assert pb.shape == (2, gt.numel()) and Cb.shape == (2, 30, 30)
    single = zoomout(gt, sx, sy, 10, 30)
    assert torch.equal(pb[0], single[0])
    torch.testing.assert_close(Cb[1], single[1])


def test_zoomout_config_errors(bumpy):
    spec = bumpy.spectrum
    with pytest.raises(ConfigError, match="step"):
        zoomout(torch.eye(5), spec, spec, step=0)
    with pytest.raises(ShapeError, match="k_end"):
        zoomout(torch.eye(5), spec, spec, k_end=999)
    with pytest.raises(ConfigError, match="k_start"):
        zoomout(torch.eye(5), spec, spec, k_start=8)


def test_mwp_refine_recovers_identity_and_keeps_size(bumpy):
    n = bumpy.evecs.shape[0]
    spec = bumpy.spectrum
    s40 = spec.truncate(40)
    ev, lam = s40.evecs, s40.evals
    init = fmap_from_p2p(_noisy_identity(n, 0.8, seed=2), s40, s40)
    assert _identity_rate(p2p_from_fmap(init, ev, ev)) < 0.6
    C0 = wavelet_filter(init, lam, lam)
    assert _identity_rate(p2p_from_fmap(C0, ev, ev)) < 0.99
    p2p, C = mwp_refine(C0, spec, spec)
    assert C.shape == (40, 40)
    assert torch.equal(p2p, torch.arange(n))
    # Zero iterations: just the nearest-neighbour map of the input.
    p0, Cz = mwp_refine(C0, spec, spec, n_iter=0)
    assert torch.equal(p0, p2p_from_fmap(C0, bumpy.evecs, bumpy.evecs)) and Cz is C0
