"""Pointwise maps from functional maps and back, ZoomOut and MWP refinement."""

from __future__ import annotations

import pytest
import torch

from rfmnet.errors import ConfigError, ShapeError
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


def test_nearest_neighbors_exact():
    pts = torch.tensor([[0.0, 0.0], [1.0, 0.0], [0.0, 5.0]])
    q = torch.tensor([[0.9, 0.2], [0.1, 4.0], [-1.0, -1.0]])
    nn = nearest_neighbors(q, pts)
    assert nn.dtype == torch.long
    assert nn.tolist() == [1, 2, 0]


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
    ev, mass = bumpy.evecs[:, :30], bumpy.mass
    n = ev.shape[0]
    C = fmap_from_p2p(torch.arange(n), ev, ev, mass)
    torch.testing.assert_close(C, torch.eye(30, dtype=torch.float64))
    p2p = p2p_from_fmap(torch.eye(20, dtype=torch.float64), bumpy.evecs, bumpy.evecs)
    assert p2p.dtype == torch.long and p2p.shape == (n,)
    assert torch.equal(p2p, torch.arange(n))
    # float32 inputs work the same.
    assert torch.equal(p2p_from_fmap(torch.eye(20), ev.float(), ev.float()), torch.arange(n))


def test_true_map_to_moved_copy_round_trip(bumpy, bumpy_moved):
    moved, gt = bumpy_moved
    C = fmap_from_p2p(gt, bumpy.evecs[:, :30], moved.evecs[:, :30], bumpy.mass)
    # An isometry's functional map is orthogonal and (distinct eigenvalues) diagonal up to sign.
    ones = torch.ones(30, dtype=torch.float64)
    torch.testing.assert_close(C.abs().diagonal(), ones, atol=1e-4, rtol=0)
    assert torch.equal(p2p_from_fmap(C, bumpy.evecs, moved.evecs), gt)


def test_batched_equals_unbatched(bumpy, bumpy_moved):
    moved, gt = bumpy_moved
    ex = torch.stack([bumpy.evecs[:, :15], moved.evecs[:, :15]])
    ey = torch.stack([moved.evecs[:, :15], bumpy.evecs[:, :15]])
    mx = torch.stack([bumpy.mass, moved.mass])
    p2p = torch.stack([gt, torch.argsort(gt)])
    C = fmap_from_p2p(p2p, ex, ey, mx)
    assert C.shape == (2, 15, 15)
    back = p2p_from_fmap(C, ex, ey)
    for b in range(2):
        torch.testing.assert_close(C[b], fmap_from_p2p(p2p[b], ex[b], ey[b], mx[b]))
        assert torch.equal(back[b], p2p_from_fmap(C[b], ex[b], ey[b]))


def test_bad_p2p_raises(bumpy):
    ev = bumpy.evecs[:, :5]
    with pytest.raises(ShapeError, match="indices"):
        fmap_from_p2p(torch.full((ev.shape[0],), ev.shape[0]), ev, ev, bumpy.mass)
    with pytest.raises(ShapeError, match="integer"):
        fmap_from_p2p(torch.zeros(ev.shape[0]), ev, ev, bumpy.mass)
    with pytest.raises(ShapeError, match="eigenvectors"):
        p2p_from_fmap(torch.eye(6), ev, ev)


def test_zoomout_from_truncated_noisy_fmap_recovers_identity(bumpy):
    n = bumpy.evecs.shape[0]
    gen = torch.Generator().manual_seed(0)
    C0 = torch.eye(8, dtype=torch.float64) + 0.2 * torch.randn(8, 8, generator=gen).double()
    assert _identity_rate(p2p_from_fmap(C0, bumpy.evecs, bumpy.evecs)) < 0.9
    p2p, C = zoomout(C0, bumpy.evecs, bumpy.evecs, bumpy.mass, k_end=40)
    assert C.shape == (40, 40)
    assert torch.equal(p2p, torch.arange(n))
    torch.testing.assert_close(C, torch.eye(40, dtype=torch.float64))


def test_zoomout_from_noisy_p2p_recovers_identity(bumpy):
    n = bumpy.evecs.shape[0]
    init = _noisy_identity(n, 0.3, seed=1)
    p2p, C = zoomout(init, bumpy.evecs, bumpy.evecs, bumpy.mass, k_start=10, k_end=40, step=4)
    assert C.shape == (40, 40)
    assert torch.equal(p2p, torch.arange(n))


def test_rotated_shuffled_copy_spectral_pipeline(bumpy, bumpy_moved, hks):
    moved, gt = bumpy_moved
    # Intrinsic descriptors -> regularized Eq. (2) at k = 20 -> ZoomOut to 60.
    fx, fy = hks(bumpy.evals, bumpy.evecs), hks(moved.evals, moved.evecs)
    k = 20
    C = fmap_lstsq(
        fx, fy, bumpy.evecs[:, :k], moved.evecs[:, :k], bumpy.mass, moved.mass,
        bumpy.evals[:k], moved.evals[:k], lambda_reg=1e-3,
    )  # fmt: skip
    p2p, C = zoomout(C, bumpy.evecs, moved.evecs, bumpy.mass, k_end=60)
    acc = float((p2p == gt).float().mean())
    assert acc > 0.99, acc
    dist = torch.linalg.norm(
        torch.from_numpy(moved.verts)[p2p] - torch.from_numpy(moved.verts)[gt], dim=-1
    )
    assert float(dist.mean()) < 1e-3


def test_zoomout_rectangular_and_batched(bumpy, bumpy_moved):
    moved, gt = bumpy_moved
    C0 = fmap_from_p2p(gt, bumpy.evecs[:, :10], moved.evecs[:, :12], bumpy.mass)
    p2p, C = zoomout(C0, bumpy.evecs, moved.evecs, bumpy.mass, k_end=(30, 40), step=3)
    assert C.shape == (30, 40)
    assert torch.equal(p2p, gt)
    ex, ey = torch.stack([bumpy.evecs] * 2), torch.stack([moved.evecs] * 2)
    pb, Cb = zoomout(torch.stack([gt, gt]), ex, ey, torch.stack([bumpy.mass] * 2), 10, 30)
    assert pb.shape == (2, gt.numel()) and Cb.shape == (2, 30, 30)
    single = zoomout(gt, bumpy.evecs, moved.evecs, bumpy.mass, 10, 30)
    assert torch.equal(pb[0], single[0])
    torch.testing.assert_close(Cb[1], single[1])


def test_zoomout_config_errors(bumpy):
    ev, mass = bumpy.evecs, bumpy.mass
    with pytest.raises(ConfigError, match="step"):
        zoomout(torch.eye(5), ev, ev, mass, step=0)
    with pytest.raises(ShapeError, match="k_end"):
        zoomout(torch.eye(5), ev, ev, mass, k_end=999)
    with pytest.raises(ConfigError, match="k_start"):
        zoomout(torch.eye(5), ev, ev, mass, k_start=8)


def test_mwp_refine_recovers_identity_and_keeps_size(bumpy):
    n = bumpy.evecs.shape[0]
    lam = bumpy.evals
    ev = bumpy.evecs[:, :40]
    init = fmap_from_p2p(_noisy_identity(n, 0.8, seed=2), ev, ev, bumpy.mass)
    assert _identity_rate(p2p_from_fmap(init, ev, ev)) < 0.6
    C0 = wavelet_filter(init, lam[:40], lam[:40])
    assert _identity_rate(p2p_from_fmap(C0, ev, ev)) < 0.99
    p2p, C = mwp_refine(C0, bumpy.evecs, bumpy.evecs, bumpy.mass, lam, lam)
    assert C.shape == (40, 40)
    assert torch.equal(p2p, torch.arange(n))
    # Zero iterations: just the nearest-neighbour map of the input.
    p0, Cz = mwp_refine(C0, bumpy.evecs, bumpy.evecs, bumpy.mass, lam, lam, n_iter=0)
    assert torch.equal(p0, p2p_from_fmap(C0, bumpy.evecs, bumpy.evecs)) and Cz is C0
