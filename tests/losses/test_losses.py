"""Losses: Eq. (7), supervised losses, structural penalties and the composite ``FmapLoss``."""

from __future__ import annotations

import pytest
import torch

from rfmnet.errors import ConfigError, CorrespondenceError, ShapeError
from rfmnet.fmap.functional import fmap_from_p2p, fmap_from_soft_map, spectral_project
from rfmnet.fmap.modules import FmapOutput
from rfmnet.fmap.spectrum import Spectrum
from rfmnet.losses import (
    GEO_ROWS,
    LOSS_NAMES,
    REVERSE_MAP,
    FmapLoss,
    bijectivity_penalty,
    build_loss,
    descriptor_penalty,
    fmap_sup_loss,
    fmnet_soft_geodesic_loss,
    fmnet_soft_rows,
    gt_fmap,
    laplacian_penalty,
    orthogonality_penalty,
    rfm_unsup_loss,
)

F64 = torch.float64


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _randn(*shape: int, seed: int) -> torch.Tensor:
    return torch.randn(*shape, generator=_gen(seed), dtype=F64)


def _basis(n_verts: int, k: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Random ``Phi [V, k]`` and ``mass [V]`` with ``Phi^T diag(mass) Phi = I``."""
    g = _gen(seed)
    mass = torch.rand(n_verts, generator=g, dtype=F64) + 0.5
    q, _ = torch.linalg.qr(torch.randn(n_verts, k, generator=g, dtype=F64))
    return q / mass.sqrt()[:, None], mass


def _spectrum(evecs: torch.Tensor, mass: torch.Tensor, seed: int = 0) -> Spectrum:
    """A spectrum of a basis ``[V, k]`` or ``[B, V, k]``, with random eigenvalues (for the
    functions that read none)."""
    k = evecs.shape[-1]
    if evecs.ndim == 2:
        return Spectrum(evecs, _evals(k, 10.0, seed), mass)
    evals = torch.stack([_evals(k, 10.0, seed + b) for b in range(evecs.shape[0])])
    return Spectrum(evecs, evals, mass)


def _soft_map(m: int, n: int, seed: int) -> torch.Tensor:
    return torch.softmax(_randn(m, n, seed=seed) * 3, dim=-1)


def _evals(k: int, scale: float, seed: int) -> torch.Tensor:
    ev = torch.sort(torch.rand(k, generator=_gen(seed), dtype=F64)).values * scale
    ev[0] = 0.0
    return ev


def _naive_eq7(P, ex, ey, C):
    """Eq. (7) the obvious way: form ``P Phi_N`` first, then multiply by ``C^T``."""
    kx, ky = C.shape
    return ((ex[:, :kx] - (P @ ey[:, :ky]) @ C.T) ** 2).sum()


# ---------------------------------------------------------------- Eq. (7)


def test_eq7_is_zero_for_the_identity_pair_and_positive_otherwise():
    ex, _ = _basis(40, 10, seed=0)
    eye_p, eye_c = torch.eye(40, dtype=F64), torch.eye(10, dtype=F64)
    assert float(rfm_unsup_loss(eye_p, ex, ex, eye_c)) < 1e-28
    assert float(rfm_unsup_loss(eye_p, ex, ex, eye_c, reduction="sum")) < 1e-26
    assert float(rfm_unsup_loss(_soft_map(40, 40, 1), ex, ex, eye_c)) > 1e-3
    assert float(rfm_unsup_loss(eye_p, ex, ex, eye_c + 0.1 * _randn(10, 10, seed=2))) > 1e-4


def test_eq7_is_zero_for_a_permuted_copy_with_its_permutation_matrix():
    ex, _ = _basis(30, 8, seed=3)
    perm = torch.randperm(30, generator=_gen(4))  # vertex i of M is vertex perm[i] of N
    ey = torch.empty_like(ex)
    ey[perm] = ex
    P = torch.zeros(30, 30, dtype=F64)
    P[torch.arange(30), perm] = 1.0
    assert float(rfm_unsup_loss(P, ex, ey, torch.eye(8, dtype=F64))) < 1e-28


def test_eq7_mean_is_sum_over_m_times_kx_and_lean_equals_naive():
    m, n, kx, ky = 25, 31, 6, 9
    ex, ey = _randn(m, kx + 3, seed=5), _randn(n, ky + 2, seed=6)  # extra columns are ignored
    P, C = _soft_map(m, n, seed=7), _randn(kx, ky, seed=8)
    total = rfm_unsup_loss(P, ex, ey, C, reduction="sum")
    mean = rfm_unsup_loss(P, ex, ey, C, reduction="mean")
    torch.testing.assert_close(total, _naive_eq7(P, ex, ey, C))
    torch.testing.assert_close(mean * (m * kx), total)


def test_eq7_batched_equals_unbatched_mean():
    P = torch.stack([_soft_map(12, 14, s) for s in range(3)])
    ex, ey, C = _randn(3, 12, 5, seed=10), _randn(3, 14, 4, seed=11), _randn(3, 5, 4, seed=12)
    for red in ("mean", "sum"):
        single = [rfm_unsup_loss(P[b], ex[b], ey[b], C[b], red) for b in range(3)]
        torch.testing.assert_close(rfm_unsup_loss(P, ex, ey, C, red), torch.stack(single).mean())


def test_eq7_gradcheck():
    P = _soft_map(7, 6, seed=13).requires_grad_()
    ex = _randn(7, 4, seed=14).requires_grad_()
    ey = _randn(6, 3, seed=15).requires_grad_()
    C = _randn(4, 3, seed=16).requires_grad_()
    assert torch.autograd.gradcheck(lambda *a: rfm_unsup_loss(*a), (P, ex, ey, C))
    assert torch.autograd.gradcheck(lambda *a: rfm_unsup_loss(*a, reduction="sum"), (P, ex, ey, C))


def test_eq7_reuses_p_phi_n_from_the_fmap_module_with_the_same_value_and_gradient():
    from rfmnet.fmap.modules import WaveletFmap

    m, n, k = 30, 26, 8
    (ex, mx), (ey, my) = _basis(m, k + 2, seed=40), _basis(n, k + 2, seed=41)
    lx, ly = _evals(k + 2, 40.0, seed=42), _evals(k + 2, 40.0, seed=43)
    fx, fy = _randn(m, 5, seed=44).requires_grad_(), _randn(n, 5, seed=45).requires_grad_()
    out = WaveletFmap(k=k)(fx, fy, Spectrum(ex, lx, mx), Spectrum(ey, ly, my))
    torch.testing.assert_close(out.P_evecs_y, out.P @ ey[:, :k])
    grads = []
    for q in (None, out.P_evecs_y):
        loss = rfm_unsup_loss(out.P, ex, ey, out.C, p_evecs_y=q)
        grads.append((loss, *torch.autograd.grad(loss, [fx, fy], retain_graph=True)))
    for a, b in zip(*grads, strict=True):
        torch.testing.assert_close(a, b)
    with pytest.raises(ShapeError, match="p_evecs_y"):
        rfm_unsup_loss(out.P, ex, ey, out.C, p_evecs_y=out.P_evecs_y[:, :3])


def test_eq7_shape_errors():
    ex, ey = _randn(5, 3, seed=0), _randn(6, 3, seed=1)
    with pytest.raises(ShapeError, match="P"):
        rfm_unsup_loss(_soft_map(6, 5, 0), ex, ey, torch.eye(3, dtype=F64))
    with pytest.raises(ShapeError, match="eigenvectors"):
        rfm_unsup_loss(_soft_map(5, 6, 0), ex, ey, torch.eye(4, dtype=F64))
    with pytest.raises(ShapeError, match="batch"):
        rfm_unsup_loss(_soft_map(5, 6, 0)[None], ex, ey, torch.eye(3, dtype=F64))
    with pytest.raises(ConfigError, match="reduction"):
        rfm_unsup_loss(_soft_map(5, 6, 0), ex, ey, torch.eye(3, dtype=F64), reduction="max")


# ---------------------------------------------------------------- supervised


def test_gt_fmap_of_the_identity_pair_is_identity_and_fmap_sup_is_zero():
    ex, mass = _basis(50, 12, seed=20)
    rows = torch.arange(50)
    spec = _spectrum(ex, mass)
    C_gt = gt_fmap(rows, rows, spec, spec)
    torch.testing.assert_close(C_gt, torch.eye(12, dtype=F64))
    assert float(fmap_sup_loss(C_gt, torch.eye(12, dtype=F64))) < 1e-24
    # Any full-rank basis (not mass-orthonormal) and a subset of rows still give I.
    raw = _randn(50, 12, seed=21)
    sub = torch.randperm(50, generator=_gen(22))[:30]
    raw_spec = _spectrum(raw, mass)
    torch.testing.assert_close(gt_fmap(sub, sub, raw_spec, raw_spec), torch.eye(12, dtype=F64))


def test_gt_fmap_with_all_rows_equals_phi_t_a_pi_phi():
    spec_x, spec_y = _spectrum(*_basis(40, 8, seed=23)), _spectrum(*_basis(35, 6, seed=24))
    p2p = torch.randint(0, 35, (40,), generator=_gen(25))
    order = torch.randperm(40, generator=_gen(26))  # rows in any order
    C_gt = gt_fmap(order, p2p[order], spec_x, spec_y)
    torch.testing.assert_close(C_gt, fmap_from_p2p(p2p, spec_x, spec_y))


def test_gt_fmap_recovers_an_exact_map_from_rows_and_ignores_missing_rows():
    ex, mass = _basis(60, 7, seed=27)
    C0 = _randn(7, 5, seed=28)
    cx = torch.randperm(60, generator=_gen(29))[:20]
    cy = torch.arange(20)
    ey = torch.zeros(20, 5, dtype=F64)
    ey[cy] = ex[cx] @ C0  # rows consistent with Phi_M[cx] C0 = Phi_N[cy]
    spec_x, spec_y = _spectrum(ex, mass), _spectrum(ey, torch.ones(20, dtype=F64))
    torch.testing.assert_close(gt_fmap(cx, cy, spec_x, spec_y), C0)
    # Rows marked -1 (missing on one shape) carry garbage and must not matter.
    cx2 = torch.cat([cx, torch.tensor([-1, 3, -1])])
    cy2 = torch.cat([cy, torch.tensor([4, -1, -1])])
    torch.testing.assert_close(gt_fmap(cx2, cy2, spec_x, spec_y), C0)


def test_gt_fmap_batched_and_errors():
    ex = torch.stack([_basis(20, 5, seed=s)[0] for s in range(2)])
    ey = torch.stack([_basis(22, 4, seed=10 + s)[0] for s in range(2)])
    mass = torch.rand(2, 20, generator=_gen(3), dtype=F64) + 0.5
    spec_x, spec_y = _spectrum(ex, mass), _spectrum(ey, torch.ones(2, 22, dtype=F64))
    cx = torch.stack([torch.randperm(20, generator=_gen(s))[:15] for s in range(2)])
    cy = torch.randint(0, 22, (2, 15), generator=_gen(4))
    batched = gt_fmap(cx, cy, spec_x, spec_y)
    singles = [
        (Spectrum(spec_x.evecs[b], spec_x.evals[b], spec_x.mass[b]),
         Spectrum(spec_y.evecs[b], spec_y.evals[b], spec_y.mass[b]))
        for b in range(2)
    ]  # fmt: skip
    for b, (one_x, one_y) in enumerate(singles):
        torch.testing.assert_close(batched[b], gt_fmap(cx[b], cy[b], one_x, one_y))
    one_x, one_y = singles[0]
    with pytest.raises(CorrespondenceError, match="0-based"):
        gt_fmap(torch.tensor([0, 20]), torch.tensor([0, 1]), one_x, one_y)
    with pytest.raises(ShapeError, match="same number of rows"):
        gt_fmap(torch.tensor([0, 1]), torch.tensor([0]), one_x, one_y)
    with pytest.raises(ShapeError, match="integer"):
        gt_fmap(torch.tensor([0.0, 1.0]), torch.tensor([0, 1]), one_x, one_y)
    with pytest.raises(ShapeError, match="different batch sizes"):
        gt_fmap(cx[:1], cy[:1], spec_x, spec_y)


def test_fmap_sup_values_batching_and_gradcheck():
    C, G = _randn(6, 4, seed=30), _randn(6, 4, seed=31)
    torch.testing.assert_close(fmap_sup_loss(C, G), ((C - G) ** 2).sum())
    torch.testing.assert_close(fmap_sup_loss(C, G, reduction="mean"), ((C - G) ** 2).mean())
    Cb, Gb = _randn(3, 6, 4, seed=32), _randn(3, 6, 4, seed=33)
    single = torch.stack([fmap_sup_loss(Cb[b], Gb[b]) for b in range(3)])
    torch.testing.assert_close(fmap_sup_loss(Cb, Gb), single.mean())
    with pytest.raises(ShapeError, match="same shape"):
        fmap_sup_loss(C, G[:5])
    assert torch.autograd.gradcheck(fmap_sup_loss, (C.requires_grad_(), G))


def _line_example():
    """N: three vertices on a line at 0, 1, 3; M: three vertices, ground truth a permutation."""
    d = torch.tensor([[0.0, 1.0, 3.0], [1.0, 0.0, 2.0], [3.0, 2.0, 0.0]], dtype=F64)
    cx = torch.tensor([0, 1, 2])
    cy = torch.tensor([2, 0, 1])
    return d, cx, cy, d[cy]  # geo rows: distances from corres_y[r]


def test_fmnet_soft_error_hand_computed():
    d, cx, cy, geo = _line_example()
    P_gt = torch.zeros(3, 3, dtype=F64)
    P_gt[cx, cy] = 1.0
    assert float(fmnet_soft_geodesic_loss(P_gt, geo, cx, cy)) == 0.0
    uniform = torch.full((3, 3), 1.0 / 3.0, dtype=F64)
    # rows from vertices 2, 0, 1: mean distances 5/3, 4/3, 3/3, averaged: 4/3
    torch.testing.assert_close(
        fmnet_soft_geodesic_loss(uniform, geo, cx, cy), torch.tensor(4.0 / 3.0, dtype=F64)
    )
    # P mapping vertex 0 of M to vertex 0 of N (truth: 2): error d(0, 2) / 3 rows = 1
    P_one = P_gt.clone()
    P_one[0] = torch.tensor([1.0, 0.0, 0.0], dtype=F64)
    torch.testing.assert_close(
        fmnet_soft_geodesic_loss(P_one, geo, cx, cy), torch.tensor(1.0, dtype=F64)
    )


def test_fmnet_soft_error_skips_missing_rows_batches_and_gradchecks():
    d, cx, cy, geo = _line_example()
    uniform = torch.full((3, 3), 1.0 / 3.0, dtype=F64)
    cx2, cy2 = torch.cat([cx, torch.tensor([-1])]), torch.cat([cy, torch.tensor([1])])
    geo2 = torch.cat([geo, torch.full((1, 3), float("nan"), dtype=F64)])
    torch.testing.assert_close(
        fmnet_soft_geodesic_loss(uniform, geo2, cx2, cy2), torch.tensor(4.0 / 3.0, dtype=F64)
    )
    P = torch.stack([_soft_map(3, 3, s) for s in range(2)])
    batched = fmnet_soft_geodesic_loss(P, geo.expand(2, 3, 3), cx.expand(2, 3), cy.expand(2, 3))
    single = [fmnet_soft_geodesic_loss(P[b], geo, cx, cy) for b in range(2)]
    torch.testing.assert_close(batched, torch.stack(single).mean())
    Pg = _soft_map(3, 3, 5).requires_grad_()
    assert torch.autograd.gradcheck(lambda p: fmnet_soft_geodesic_loss(p, geo2, cx2, cy2), (Pg,))
    with pytest.raises(ShapeError, match="geo_y_rows"):
        fmnet_soft_geodesic_loss(uniform, geo[:2], cx, cy)


def test_fmnet_soft_rows_are_distributions_and_exact_for_a_full_basis():
    ex, mass = _basis(9, 9, seed=40)  # full basis: Phi Phi^T = A^-1 is diagonal
    rows = torch.tensor([4, 0, 7])
    soft = fmnet_soft_rows(torch.eye(9, dtype=F64), ex, ex, rows)
    expected = torch.zeros(3, 9, dtype=F64)
    expected[torch.arange(3), rows] = 1.0
    torch.testing.assert_close(soft, expected)
    C = _randn(4, 5, seed=41)
    soft = fmnet_soft_rows(C, _randn(8, 6, seed=42), _randn(10, 5, seed=43), rows)
    torch.testing.assert_close(soft.sum(-1), torch.ones(3, dtype=F64))
    assert soft.shape == (3, 10)
    Cg = C.clone().requires_grad_()
    exg, eyg = _randn(8, 4, seed=44), _randn(10, 5, seed=45)
    assert torch.autograd.gradcheck(lambda c: fmnet_soft_rows(c, exg, eyg, rows), (Cg,))


# ---------------------------------------------------------------- structural


def _random_orthogonal(k: int, seed: int) -> torch.Tensor:
    return torch.linalg.qr(_randn(k, k, seed=seed))[0]


def test_structural_penalties_vanish_at_identity_with_equal_spectra():
    k = 10
    eye = torch.eye(k, dtype=F64)
    lam = _evals(k, 50.0, seed=50)
    coef = _randn(k, 7, seed=51)
    assert float(orthogonality_penalty(eye)) == 0.0
    assert float(bijectivity_penalty(eye, eye, symmetric=True)) == 0.0
    assert float(laplacian_penalty(eye, lam, lam)) == 0.0
    assert float(descriptor_penalty(eye, coef, coef)) == 0.0
    # An orthogonal map is area-preserving; a map and its inverse are bijective.
    Q = _random_orthogonal(k, seed=52)
    assert float(orthogonality_penalty(Q)) < 1e-24
    assert float(bijectivity_penalty(Q, Q.T, symmetric=True)) < 1e-24


def test_structural_penalties_are_positive_for_a_random_map():
    C = _randn(8, 8, seed=53)
    lx, ly = _evals(8, 30.0, seed=54), _evals(8, 30.0, seed=55)
    assert float(orthogonality_penalty(C)) > 1.0
    assert float(bijectivity_penalty(C, _randn(8, 8, seed=56))) > 1.0
    assert float(laplacian_penalty(C, lx, lx)) > 1e-2
    assert float(laplacian_penalty(torch.eye(8, dtype=F64), lx, ly)) > 1e-4  # unequal spectra
    assert float(descriptor_penalty(C, _randn(8, 3, seed=57), _randn(8, 3, seed=58))) > 1.0


def test_laplacian_penalty_matches_matrix_form_and_is_scale_free():
    C = _randn(6, 9, seed=60)
    lx, ly = _evals(6, 20.0, seed=61), _evals(9, 25.0, seed=62)
    scale = torch.maximum(lx.max(), ly.max())
    ref = ((C @ torch.diag(ly) - torch.diag(lx) @ C) ** 2).sum()
    torch.testing.assert_close(laplacian_penalty(C, lx, ly, normalize=False), ref)
    torch.testing.assert_close(laplacian_penalty(C, lx, ly), ref / scale**2)
    torch.testing.assert_close(laplacian_penalty(C, 7.0 * lx, 7.0 * ly), ref / scale**2)
    torch.testing.assert_close(laplacian_penalty(C, lx, ly, reduction="mean"), ref / scale**2 / 54)
    # Extra eigenvalues are ignored: only the first kx / ky are used.
    ext_x = torch.cat([lx, torch.tensor([100.0], dtype=F64)])
    torch.testing.assert_close(laplacian_penalty(C, ext_x, ly, normalize=False), ref)


def test_orthogonality_of_rectangular_maps_uses_the_smaller_gram():
    slanted = torch.zeros(4, 7, dtype=F64)
    slanted[torch.arange(4), torch.arange(4) + 2] = 1.0  # partial shape: k_M < k_N
    assert float(orthogonality_penalty(slanted)) == 0.0
    assert float(orthogonality_penalty(slanted.T)) == 0.0
    C = _randn(5, 5, seed=63)
    ref_t = ((C.T @ C - torch.eye(5, dtype=F64)) ** 2).sum()
    ref = ((C @ C.T - torch.eye(5, dtype=F64)) ** 2).sum()
    torch.testing.assert_close(orthogonality_penalty(C), ref_t)
    torch.testing.assert_close(ref, ref_t)  # square: both Gram matrices agree


def test_bijectivity_and_descriptor_values():
    A, B = _randn(4, 6, seed=64), _randn(6, 4, seed=65)
    one = ((A @ B - torch.eye(4, dtype=F64)) ** 2).sum()
    two = one + ((B @ A - torch.eye(6, dtype=F64)) ** 2).sum()
    torch.testing.assert_close(bijectivity_penalty(A, B), one)
    torch.testing.assert_close(bijectivity_penalty(A, B, symmetric=True), two)
    with pytest.raises(ShapeError, match="reversed pair"):
        bijectivity_penalty(A, A)
    cx, cy = _randn(4, 3, seed=66), _randn(6, 3, seed=67)
    torch.testing.assert_close(descriptor_penalty(A, cx, cy), ((A @ cy - cx) ** 2).sum())
    with pytest.raises(ShapeError, match="coef_x"):
        descriptor_penalty(A, cx, cy[:, :2])


def test_structural_batched_equals_unbatched():
    C, D = _randn(3, 5, 6, seed=70), _randn(3, 6, 5, seed=71)
    lx = torch.stack([_evals(5, 10.0 * (b + 1), seed=72 + b) for b in range(3)])
    ly = torch.stack([_evals(6, 12.0 * (b + 1), seed=75 + b) for b in range(3)])
    ax, ay = _randn(3, 5, 4, seed=78), _randn(3, 6, 4, seed=79)
    cases = [
        (orthogonality_penalty, (C,)),
        (lambda a, b: bijectivity_penalty(a, b, symmetric=True), (C, D)),
        (laplacian_penalty, (C, lx, ly)),
        (descriptor_penalty, (C, ax, ay)),
    ]
    for fn, args in cases:
        single = torch.stack([fn(*(a[b] for a in args)) for b in range(3)])
        torch.testing.assert_close(fn(*args), single.mean())


def test_structural_gradcheck():
    C = _randn(4, 5, seed=80).requires_grad_()
    D = _randn(5, 4, seed=81).requires_grad_()
    lx, ly = _evals(4, 9.0, seed=82), _evals(5, 11.0, seed=83)
    ax = _randn(4, 3, seed=84).requires_grad_()
    ay = _randn(5, 3, seed=85).requires_grad_()
    assert torch.autograd.gradcheck(orthogonality_penalty, (C,))
    assert torch.autograd.gradcheck(orthogonality_penalty, (C.detach().T.clone().requires_grad_(),))
    assert torch.autograd.gradcheck(lambda a, b: bijectivity_penalty(a, b, True), (C, D))
    assert torch.autograd.gradcheck(lambda c: laplacian_penalty(c, lx, ly), (C,))
    assert torch.autograd.gradcheck(descriptor_penalty, (C, ax, ay))


# ---------------------------------------------------------------- composite


def _pair(m: int = 30, n: int = 26, k: int = 8, seed: int = 90, R: int = 20) -> dict:
    ex, mx = _basis(m, k + 2, seed)
    ey, my = _basis(n, k + 2, seed + 1)
    cx = torch.randperm(m, generator=_gen(seed + 2))[:R]
    cy = torch.randint(0, n, (R,), generator=_gen(seed + 3))
    geo = torch.rand(R, n, generator=_gen(seed + 4), dtype=F64)
    geo[torch.arange(R), cy] = 0.0
    x = {"evecs": ex, "mass": mx, "evals": _evals(k + 2, 40.0, seed + 5), "corres": cx}
    y = {"evecs": ey, "mass": my, "evals": _evals(k + 2, 45.0, seed + 6), "corres": cy}
    y["geo_rows"] = geo
    return {"x": x, "y": y}


def _spectra(batch: dict) -> tuple[Spectrum, Spectrum]:
    return Spectrum.from_shape_tensors(batch["x"]), Spectrum.from_shape_tensors(batch["y"])


def _output(batch: dict, k: int = 8, seed: int = 0) -> FmapOutput:
    spec_x, spec_y = _spectra(batch)
    P = _soft_map(spec_x.n_verts, spec_y.n_verts, seed)
    C_raw = fmap_from_soft_map(P, spec_x.truncate(k), spec_y.truncate(k))
    return FmapOutput(C=0.9 * C_raw, C_raw=C_raw, P=P)


def test_composite_unsup_matches_the_functional_form_with_weights():
    batch = _pair()
    out = _output(batch)
    rev = FmapOutput(C=_randn(8, 8, seed=1), C_raw=_randn(8, 8, seed=1), P=None)
    fx, fy = _randn(30, 5, seed=2), _randn(26, 5, seed=3)
    loss_fn = build_loss("unsup", w_orth=0.5, w_bij=2.0, w_lap=3.0, w_desc=0.25)
    loss, parts = loss_fn(out, *_spectra(batch), out_yx=rev, feat_x=fx, feat_y=fy)
    x, y = batch["x"], batch["y"]
    expected = {
        "unsup": rfm_unsup_loss(out.P, x["evecs"], y["evecs"], out.C),
        "orth": orthogonality_penalty(out.C),
        "bij": bijectivity_penalty(out.C, rev.C),
        "lap": laplacian_penalty(out.C, x["evals"], y["evals"]),
        "desc": descriptor_penalty(
            out.C,
            spectral_project(fx, x["evecs"][:, :8], x["mass"]),
            spectral_project(fy, y["evecs"][:, :8], y["mass"]),
        ),
    }
    assert set(parts) == set(expected)
    for key, value in expected.items():
        torch.testing.assert_close(parts[key], value)
        assert not parts[key].requires_grad
    weighted = expected["unsup"] + 0.5 * expected["orth"] + 2.0 * expected["bij"]
    weighted = weighted + 3.0 * expected["lap"] + 0.25 * expected["desc"]
    torch.testing.assert_close(loss, weighted)
    # only the main term by default
    loss, parts = build_loss("unsup")(out, *_spectra(batch), batch)
    assert set(parts) == {"unsup"}
    torch.testing.assert_close(loss, expected["unsup"])


def test_composite_fmap_sup_is_zero_for_the_identity_pair_and_differentiable():
    ex, mass = _basis(30, 8, seed=95)
    side = {"evecs": ex, "mass": mass, "evals": _evals(8, 10.0, 96), "corres": torch.arange(30)}
    batch = {"x": side, "y": dict(side)}
    spectra = _spectra(batch)
    eye = torch.eye(8, dtype=F64)
    loss, parts = build_loss("fmap_sup")(FmapOutput(C=eye, C_raw=eye), *spectra, batch)
    assert float(loss) < 1e-24 and set(parts) == {"fmap_sup"}
    C = (eye + 0.1 * _randn(8, 8, seed=97)).requires_grad_()
    loss, _ = build_loss("fmap_sup")(FmapOutput(C=C, C_raw=C), *spectra, batch)
    loss.backward()
    torch.testing.assert_close(C.grad, 2 * (C - eye).detach())  # d/dC ||C - I||^2


def test_composite_fmnet_sup_uses_p_or_the_soft_map_of_c():
    batch = _pair()
    out = _output(batch)
    x, y = batch["x"], batch["y"]
    spectra = _spectra(batch)
    loss, _ = build_loss("fmnet_sup")(out, *spectra, batch)
    ref = fmnet_soft_geodesic_loss(out.P, y["geo_rows"], x["corres"], y["corres"])
    torch.testing.assert_close(loss, ref)
    no_p = FmapOutput(C=out.C, C_raw=out.C)
    loss_c, _ = build_loss("fmnet_sup")(no_p, *spectra, batch)
    rows = fmnet_soft_rows(out.C, x["evecs"], y["evecs"], x["corres"])
    ref_c = fmnet_soft_geodesic_loss(rows, y["geo_rows"], x["corres"], y["corres"], True)
    torch.testing.assert_close(loss_c, ref_c)
    loss_forced, _ = build_loss("fmnet_sup", fmnet_soft="C")(out, *spectra, batch)
    torch.testing.assert_close(loss_forced, ref_c)


def test_composite_batched_equals_unbatched():
    pairs = [_pair(seed=100 + 10 * b) for b in range(2)]
    outs = [_output(p, seed=b) for b, p in enumerate(pairs)]
    batch = {s: {key: torch.stack([p[s][key] for p in pairs]) for key in pairs[0][s]} for s in "xy"}
    out = FmapOutput(*(torch.stack([getattr(o, f) for o in outs]) for f in ("C", "C_raw", "P")))
    for name in LOSS_NAMES:
        loss_fn = build_loss(name, w_orth=1.0, w_lap=1.0)
        single = [loss_fn(o, *_spectra(p), p)[0] for o, p in zip(outs, pairs, strict=True)]
        batched = loss_fn(out, *_spectra(batch), batch)[0]
        torch.testing.assert_close(batched, torch.stack(single).mean())


def test_config_errors_name_what_is_missing():
    assert isinstance(build_loss("fmap_sup", w_orth=1.0), FmapLoss)
    with pytest.raises(ConfigError, match="valid choices: unsup, fmap_sup, fmnet_sup"):
        build_loss("surfmnet")
    with pytest.raises(ConfigError, match="does not take w_foo"):
        build_loss("unsup", w_foo=1.0)
    with pytest.raises(ConfigError, match="w_orth must be >= 0"):
        build_loss("unsup", w_orth=-1.0)
    with pytest.raises(ConfigError, match="no active term"):
        build_loss("unsup", w_main=0.0)
    with pytest.raises(ConfigError, match="reduction"):
        build_loss("unsup", reduction="median")
    with pytest.raises(ConfigError, match="takes no reduction"):
        build_loss("fmnet_sup", reduction="sum")
    with pytest.raises(ConfigError, match="fmnet_soft"):
        build_loss("fmnet_sup", fmnet_soft="Q")

    batch = _pair()
    out = _output(batch)
    sx, sy = _spectra(batch)
    no_gt = {s: {k: v for k, v in batch[s].items() if k != "corres"} for s in "xy"}
    with pytest.raises(ConfigError, match=r"loss=fmap_sup needs ground-truth correspondences"):
        build_loss("fmap_sup")(out, sx, sy, no_gt)
    with pytest.raises(ConfigError, match=r"loss=fmnet_sup needs ground-truth correspondences"):
        build_loss("fmnet_sup")(out, sx, sy, no_gt)
    with pytest.raises(ConfigError, match=r"batch\['x'\]\['corres'\] and batch\['y'\]"):
        build_loss("fmap_sup")(out, sx, sy)  # no batch: no ground truth
    with pytest.raises(ConfigError, match=r": batch\['y'\]\['corres'\] is missing"):
        build_loss("fmap_sup")(out, sx, sy, {"x": batch["x"]})
    with pytest.raises(ConfigError, match=r"reads batch\['y'\] as a dict"):
        build_loss("fmap_sup")(out, sx, sy, {"x": batch["x"], "y": 3})
    no_geo = {"x": batch["x"], "y": {k: v for k, v in batch["y"].items() if k != "geo_rows"}}
    with pytest.raises(ConfigError, match=r"loss=fmnet_sup needs geodesic distance rows"):
        build_loss("fmnet_sup")(out, sx, sy, no_geo)
    with pytest.raises(ConfigError, match=r"loss=unsup \(Eq. 7\) needs the Sinkhorn soft map"):
        build_loss("unsup")(FmapOutput(C=out.C, C_raw=out.C), sx, sy)
    with pytest.raises(ConfigError, match="fmnet_soft=P needs"):
        build_loss("fmnet_sup", fmnet_soft="P")(FmapOutput(C=out.C, C_raw=out.C), sx, sy, batch)
    with pytest.raises(ConfigError, match="out_yx"):
        build_loss("unsup", w_bij=1.0)(out, sx, sy)
    with pytest.raises(ConfigError, match="feat_x and feat_y"):
        build_loss("unsup", w_desc=1.0)(out, sx, sy)


def test_check_setup_fails_early():
    build_loss("unsup").check_setup(fmap="wavelet", has_corres=False)
    with pytest.raises(ConfigError, match="fmap=lstsq does not produce"):
        build_loss("unsup").check_setup(fmap="lstsq")
    build_loss("fmnet_sup").check_setup(fmap="lstsq", has_corres=True, has_geo_rows=True)
    with pytest.raises(ConfigError, match="fmnet_soft=P"):
        build_loss("fmnet_sup", fmnet_soft="P").check_setup(fmap="lstsq")
    with pytest.raises(ConfigError, match=r"loss=fmap_sup needs ground-truth correspondences"):
        build_loss("fmap_sup").check_setup(has_corres=False)
    with pytest.raises(ConfigError, match="geodesic distance rows"):
        build_loss("fmnet_sup").check_setup(has_corres=True, has_geo_rows=False)


def test_losses_declare_the_inputs_they_need():
    """``needs``: what the training step must add beyond the map and the shapes' tensors."""
    assert build_loss("unsup").needs == frozenset()
    assert build_loss("fmap_sup", w_orth=1.0, w_desc=1.0).needs == frozenset()
    assert build_loss("unsup", w_bij=0.5).needs == {REVERSE_MAP}
    assert build_loss("fmnet_sup").needs == {GEO_ROWS}
    assert build_loss("fmnet_sup", w_bij=1.0).needs == {GEO_ROWS, REVERSE_MAP}
    assert build_loss("fmnet_sup", w_main=0.0, w_orth=1.0).needs == frozenset()  # no main term


def test_w_sup_adds_fmap_sup_to_eq7_and_tells_a_map_from_its_mirror_image():
    """``w_sup`` adds nothing at the ground truth and ``||C - C_gt||^2`` at a map that flips
    the antisymmetric modes, as a left-right mirror image does (Eq. 7 alone cannot tell a
    consistently mirrored map from the true one)."""
    ex, mass = _basis(30, 8, seed=95)
    sign = torch.tensor([1.0, -1.0, 1.0, -1.0, 1.0, 1.0, -1.0, 1.0], dtype=F64)
    side = {"evecs": ex, "mass": mass, "evals": _evals(8, 10.0, 96), "corres": torch.arange(30)}
    batch = {"x": side, "y": dict(side)}
    spectra = _spectra(batch)
    eye, P = torch.eye(8, dtype=F64), torch.eye(30, dtype=F64)
    truth = FmapOutput(C=eye, C_raw=eye, P=P)
    mirror = FmapOutput(C=torch.diag(sign), C_raw=torch.diag(sign), P=P)  # antisymmetric modes
    plain, with_sup = build_loss("unsup"), build_loss("unsup", w_sup=0.5)
    loss, parts = with_sup(truth, *spectra, batch)
    assert set(parts) == {"unsup", "sup"} and float(parts["sup"]) < 1e-24
    torch.testing.assert_close(loss, plain(truth, *spectra, batch)[0])
    loss, parts = with_sup(mirror, *spectra, batch)
    torch.testing.assert_close(parts["sup"], torch.tensor(3 * 2.0**2, dtype=F64))  # 3 flips
    torch.testing.assert_close(loss, parts["unsup"] + 0.5 * parts["sup"])
    C = torch.diag(sign).requires_grad_()
    with_sup(FmapOutput(C=C, C_raw=C, P=P), *spectra, batch)[0].backward()
    assert C.grad is not None and float(C.grad.abs().sum()) > 0
    no_gt = {s: {k: v for k, v in batch[s].items() if k != "corres"} for s in "xy"}
    with pytest.raises(ConfigError, match=r"w_sup > 0 needs ground-truth.*set it to 0"):
        with_sup(truth, *spectra, no_gt)
    with pytest.raises(ConfigError, match=r"w_sup > 0 needs ground-truth"):
        with_sup.check_setup(fmap="wavelet", has_corres=False)
    with pytest.raises(ConfigError, match="w_sup must be >= 0"):
        build_loss("unsup", w_sup=-1.0)
    assert with_sup.needs == frozenset()  # the rows travel in every pair that has them


def test_a_run_with_w_sup_trains_on_the_ground_truth_and_logs_the_term(tmp_path):
    import csv

    from configs import tiny_train_config
    from synthdata import write_dataset

    from rfmnet.cli.train import run_training

    root = tmp_path / "data"
    write_dataset(root, "TINY", n_shapes=4, subdivisions=2, split=(2, 2))
    cfg = tiny_train_config(root, "TINY", "data.val_split=none", "loss.w_sup=0.01")
    run_training(cfg, tmp_path / "run")
    with next((tmp_path / "run").glob("csv/**/metrics.csv")).open() as f:
        sup = [float(r["train/sup"]) for r in csv.DictReader(f) if r.get("train/sup")]
    assert len(sup) == 2 and all(v > 0 for v in sup)  # two steps, off the ground truth
