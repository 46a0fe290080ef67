"""Memory-lean Sinkhorn: same values and gradients as plain autograd, on every internal path;
on every device (CPU, a CUDA GPU) the same as on the CPU, with no host sync on a GPU."""

from __future__ import annotations

import pytest
import torch
from fused_chain import soft_fmap_chain
from hostreads import HostReadError, host_read_guard, no_host_syncs

import rfmnet.fmap.sinkhorn.defaults as defaults
import rfmnet.fmap.sinkhorn.kernel as kernel
import rfmnet.fmap.sinkhorn.numerics as numerics
from rfmnet.errors import ConfigError, ShapeError
from rfmnet.fmap.modules import WaveletFmap
from rfmnet.fmap.sinkhorn import SoftMap, sinkhorn, sinkhorn_lean, sinkhorn_naive, soft_map
from rfmnet.fmap.spectrum import Spectrum
from rfmnet.losses.unsupervised import rfm_unsup_loss
from rfmnet.runtime import denormals_flushed, matmul_precision, torch_settings

F64 = torch.float64


def _gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def _pair(m: int, n: int, q: int, seed: int, dtype=F64, outliers: float = 0.0):
    """Features of a pair; ``outliers`` moves one row of each far from the rest."""
    x = torch.randn(m, q, generator=_gen(seed), dtype=F64)
    y = 1.3 * torch.randn(n, q, generator=_gen(seed + 1), dtype=F64) + 0.4
    if outliers:
        x[1] -= outliers
        y[0] += outliers
        y[3] *= 3.0
    return x.to(dtype).requires_grad_(), y.to(dtype).requires_grad_()


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    """Max-norm relative error ``max|a - b| / max|b|``."""
    a, b = a.detach().double(), b.detach().double()
    return float((a - b).abs().max() / b.abs().max())


def _probe(P, Z: torch.Tensor, W: torch.Tensor | None) -> torch.Tensor:
    """A scalar that depends on P through a product (and through its entries if ``W``)."""
    out = (P @ Z).square().sum()
    if W is not None:
        dense = P if isinstance(P, torch.Tensor) else P.dense()
        out = out + (dense * W).sum()
    return out


def _value_and_grads(fn, x, y, Z, W):
    P = fn(x, y)
    dense = P if isinstance(P, torch.Tensor) else P.dense()
    gx, gy = torch.autograd.grad(_probe(P, Z, W), (x, y))
    return dense.detach(), gx, gy


MODES = {
    "dense": lambda a, b, **kw: sinkhorn(a, b, **kw),
    "lean": lambda a, b, **kw: soft_map(a, b, storage="lean", **kw),
    "online": lambda a, b, **kw: soft_map(a, b, storage="online", **kw),
}


@pytest.mark.parametrize(("m", "n", "q"), [(300, 400, 16), (1000, 700, 32)])
def test_float32_matches_naive_values_and_gradients(m, n, q):
    x, y = _pair(m, n, q, 0, torch.float32)
    Z = torch.randn(n, 8, generator=_gen(5))
    W = torch.randn(m, n, generator=_gen(6))
    ref = _value_and_grads(sinkhorn_naive, x, y, Z, W)
    for mode, fn in MODES.items():
        got = _value_and_grads(fn, x, y, Z, W)
        errors = [_rel(a, b) for a, b in zip(got, ref, strict=True)]  # P, grad x, grad y
        # float32 rounding over 700-term sums: up to 1.14e-5 (online, grad y) on some x86 CPUs,
        # below 1e-5 on others; an algorithmic error is >= 1e-3
        assert max(errors) < 3e-5, (mode, errors)


@pytest.mark.parametrize("n_iter", [0, 1, 3, 10])
@pytest.mark.parametrize("mode", list(MODES))
def test_float64_exact_with_small_blocks(mode, n_iter):
    # Blocks of 40 entries: every blocked loop (rows and columns) runs several times.
    x, y = _pair(23, 17, 5, 1)
    Z = torch.randn(17, 3, generator=_gen(2), dtype=F64)
    W = torch.randn(23, 17, generator=_gen(3), dtype=F64)
    ref = _value_and_grads(lambda a, b: sinkhorn_naive(a, b, 0.2, n_iter), x, y, Z, W)
    fn = MODES[mode]
    got = _value_and_grads(
        lambda a, b: fn(a, b, sigma=0.2, n_iter=n_iter, block_elems=40), x, y, Z, W
    )
    for a, b in zip(got, ref, strict=True):
        assert _rel(a, b) < 1e-11


@pytest.mark.parametrize("storage", ["lean", "online"])
def test_gradcheck_float64(storage):
    x, y = _pair(5, 4, 3, 4)
    Z = torch.randn(4, 2, generator=_gen(1), dtype=F64, requires_grad=True)

    def through_products(a, b, z):
        P = soft_map(a, b, sigma=0.4, n_iter=3, storage=storage, block_elems=6)
        return P @ z, P.dense()

    assert torch.autograd.gradcheck(through_products, (x, y, Z))
    assert torch.autograd.gradcheck(lambda a, b: sinkhorn_lean(a, b, 0.3, 2, block_elems=5), (x, y))


@pytest.mark.parametrize(
    ("outliers", "limit", "path"),
    [(0.0, kernel.RANGE_LIMIT, "rowmax"), (20.0, kernel.RANGE_LIMIT, "B1"), (0.0, -1.0, "log")],
)
def test_every_internal_path_is_exact(monkeypatch, outliers, limit, path):
    # Remote rows/columns make exp(L0 - rowmax) underflow a whole column: the kernel must
    # fall back to the column-normalized B_1 (built in the log domain); a negative range limit
    # forces the pure log-domain fallback.
    monkeypatch.setattr(kernel, "RANGE_LIMIT", limit)
    x, y = _pair(40, 30, 16, 7, outliers=outliers)
    Z = torch.randn(30, 4, generator=_gen(8), dtype=F64)
    W = torch.randn(40, 30, generator=_gen(9), dtype=F64)
    ref = _value_and_grads(sinkhorn_naive, x, y, Z, W)
    assert soft_map(x, y, block_elems=100)._kernels[0].path == path
    got = _value_and_grads(lambda a, b: soft_map(a, b, block_elems=100), x, y, Z, W)
    for a, b in zip(got, ref, strict=True):
        assert _rel(a, b) < 1e-9


def _weights(m: int, seed: int) -> torch.Tensor:
    """Positive vertex weights (as the areas of an unevenly meshed shape) spanning ~10x."""
    return torch.rand(m, generator=_gen(seed), dtype=F64) + 0.1


@pytest.mark.parametrize(
    ("outliers", "limit", "path"),
    [(0.0, kernel.RANGE_LIMIT, "rowmax"), (20.0, 30.0, "B1"), (0.0, -1.0, "log")],
)
@pytest.mark.parametrize("mode", list(MODES))
def test_weighted_marginals_exact_on_every_path(monkeypatch, outliers, limit, path, mode):
    # fmap.marginals=area: the lean kernel's potentials and its reverse sweep with the marginals
    # give the values and gradients of plain autograd through the weighted reference. (The
    # weighted cost mean keeps these outliers in the default range: a lower limit forces B1.)
    monkeypatch.setattr(kernel, "RANGE_LIMIT", limit)
    x, y = _pair(40, 30, 16, 7, outliers=outliers)
    a, b = _weights(40, 11), _weights(30, 12)
    Z = torch.randn(30, 4, generator=_gen(8), dtype=F64)
    W = torch.randn(40, 30, generator=_gen(9), dtype=F64)
    ref = _value_and_grads(lambda u, v: sinkhorn_naive(u, v, mass_x=a, mass_y=b), x, y, Z, W)
    fn = MODES[mode]
    if mode != "online":
        assert soft_map(x, y, block_elems=100, mass_x=a, mass_y=b)._kernels[0].path == path
    got = _value_and_grads(lambda u, v: fn(u, v, block_elems=100, mass_x=a, mass_y=b), x, y, Z, W)
    for g, r in zip(got, ref, strict=True):
        assert _rel(g, r) < 1e-9
    plain = _value_and_grads(sinkhorn_naive, x, y, Z, W)
    assert _rel(got[0], plain[0]) > 1e-3  # the weights do change the map


@pytest.mark.parametrize("mode", ["naive", "dense", "online"])
def test_area_marginals_do_not_see_a_split_vertex(mode):
    # The property that makes area marginals robust to refinement: splitting a vertex of N into
    # three coincident copies that share its weight leaves the map unchanged (the three columns
    # sum to the old one), and so does splitting a vertex of M (its copies get its row).
    x, y = _pair(20, 15, 6, 3)
    a, b = _weights(20, 1), _weights(15, 2)
    iy, ix = torch.tensor([*range(15), 4, 4]), torch.tensor([*range(20), 7, 7])
    b2, a2 = b[iy].clone(), a[ix].clone()
    b2[[4, 15, 16]], a2[[7, 20, 21]] = b[4] / 3, a[7] / 3

    def soft(u, v, wu, wv):
        P = sinkhorn(u, v, sigma=0.3, mode=mode, block_elems=60, mass_x=wu, mass_y=wv)
        return (P if isinstance(P, torch.Tensor) else P.dense()).detach()

    P = soft(x, y, a, b)
    Py = soft(x, y.detach()[iy], a, b2)
    merged = Py[:, :15].clone()
    merged[:, 4] += Py[:, 15] + Py[:, 16]
    assert _rel(merged, P) < 1e-12
    Px = soft(x.detach()[ix], y, a2, b)
    assert _rel(Px[:20], P) < 1e-12 and _rel(Px[[20, 21]], P[[7, 7]]) < 1e-12
    # uniform marginals (the authors') are not invariant: the split vertex draws more mass
    U, Uy = soft(x, y, None, None), soft(x, y.detach()[iy], None, None)
    assert float((Uy[:, [4, 15, 16]].sum(1) - U[:, 4]).mean()) > 0.05


def test_weighted_marginals_converge_to_the_weights():
    # Enough rounds: the weighted column sums of P are the column weights (both as distributions)
    x, y = _pair(25, 18, 4, 5)
    a, b = _weights(25, 3), _weights(18, 4)
    P = sinkhorn(x, y, sigma=0.6, n_iter=400, mass_x=a, mass_y=b).detach()
    torch.testing.assert_close(P.sum(1), torch.ones(25, dtype=F64))
    torch.testing.assert_close((a / a.sum()) @ P, b / b.sum(), atol=1e-9, rtol=0)
    # constant weights are the uniform marginals exactly
    c = sinkhorn(x, y, mass_x=torch.full_like(a, 3.0), mass_y=torch.full_like(b, 0.2))
    assert _rel(c, sinkhorn(x, y)) < 1e-14


def test_marginal_errors():
    x, y = _pair(6, 5, 3, 1)
    with pytest.raises(ShapeError, match="one weight per vertex"):
        sinkhorn(x, y, mass_x=torch.ones(5, dtype=F64))
    with pytest.raises(ShapeError, match="finite and > 0"):
        sinkhorn(x, y, mass_y=torch.tensor([1.0, 0.0, 1.0, 1.0, 1.0], dtype=F64))
    with pytest.raises(ConfigError, match="unknown Sinkhorn marginals 'areas'"):
        WaveletFmap(marginals="areas")


def test_products_dense_and_batching():
    x, y = _pair(12, 9, 4, 10)
    P = soft_map(x, y)
    dense = P.dense()
    assert P.shape == (12, 9) and P.ndim == 2 and dense.shape == (12, 9)
    torch.testing.assert_close(dense.sum(-1), torch.ones(12, dtype=F64))
    Z = torch.randn(9, 3, generator=_gen(0), dtype=F64)
    torch.testing.assert_close(P @ Z, dense @ Z)
    torch.testing.assert_close(P @ Z[:, 0], dense @ Z[:, 0])
    # batched == unbatched, for the operator and for sinkhorn()
    xb = torch.stack([x, 2.0 * x + 1.0]).detach()
    yb = torch.stack([y, y.flip(0)]).detach()
    Pb = soft_map(xb, yb, storage="online")
    assert Pb.shape == (2, 12, 9) and Pb.ndim == 3
    out = Pb @ Z.expand(2, 9, 3)
    for b in range(2):
        torch.testing.assert_close(out[b], sinkhorn_naive(xb[b], yb[b]) @ Z)
        torch.testing.assert_close(sinkhorn(xb, yb)[b], sinkhorn_naive(xb[b], yb[b]))
    assert P.unsqueeze(0).shape == (1, 12, 9)
    torch.testing.assert_close(P.unsqueeze(0).squeeze(0) @ Z, dense @ Z)


def test_several_products_share_one_sweep():
    # Eq. (4) and Eq. (7) both multiply with P, the second with a Z that depends on the first.
    x, y = _pair(15, 11, 4, 11)
    evecs = torch.randn(11, 5, generator=_gen(1), dtype=F64)

    def loss(P):
        q = P @ evecs  # [m, 5]
        c = q[:5] * 0.5  # [5, 5], any function of the first product
        return (P @ (evecs @ c)).square().mean() + q.sum()

    gx, gy = torch.autograd.grad(loss(soft_map(x, y, storage="online")), (x, y))
    rx, ry = torch.autograd.grad(loss(sinkhorn_naive(x, y)), (x, y))
    torch.testing.assert_close(gx, rx)
    torch.testing.assert_close(gy, ry)


def _spectra(m: int, n: int, k: int, seed: int) -> tuple[Spectrum, Spectrum]:
    ev_x = torch.linalg.qr(torch.randn(m, k, generator=_gen(seed), dtype=F64))[0]
    ev_y = torch.linalg.qr(torch.randn(n, k, generator=_gen(seed + 1), dtype=F64))[0]
    mass_x = torch.rand(m, generator=_gen(seed + 2), dtype=F64) + 0.5
    mass_y = torch.rand(n, generator=_gen(seed + 3), dtype=F64) + 0.5
    lam_x = torch.sort(torch.rand(k, generator=_gen(seed + 4), dtype=F64) * 9).values
    lam_y = torch.sort(torch.rand(k, generator=_gen(seed + 5), dtype=F64) * 7).values
    lam_x[0] = lam_y[0] = 0.0
    return Spectrum(ev_x, lam_x, mass_x), Spectrum(ev_y, lam_y, mass_y)


@pytest.mark.parametrize("mode", ["naive", "dense", "lean", "online"])
def test_fused_chain_equals_module_plus_loss(mode):
    x, y = _pair(30, 25, 6, 12)
    sp_x, sp_y = _spectra(30, 25, 8, 13)
    ev_x, ev_y = sp_x.evecs, sp_y.evecs
    ref_mod = WaveletFmap(mode="naive")
    ref = ref_mod(x, y, sp_x, sp_y)
    ref_loss = rfm_unsup_loss(ref.P, ev_x, ev_y, ref.C)
    ref_g = torch.autograd.grad(ref_loss, (x, y))

    out = soft_fmap_chain(x, y, sp_x, sp_y, mode=mode)
    torch.testing.assert_close(out.C, ref.C)
    torch.testing.assert_close(out.C_raw, ref.C_raw)
    torch.testing.assert_close(out.loss, ref_loss)
    for a, b in zip(torch.autograd.grad(out.loss, (x, y)), ref_g, strict=True):
        torch.testing.assert_close(a, b)

    # the module in this mode, with the standard loss (two products with P)
    mod = WaveletFmap(mode=mode)
    res = mod(x, y, sp_x, sp_y)
    assert isinstance(res.P, SoftMap) == (mode in ("lean", "online"))
    loss = rfm_unsup_loss(res.P, ev_x, ev_y, res.C)
    torch.testing.assert_close(loss, ref_loss)
    for a, b in zip(torch.autograd.grad(loss, (x, y)), ref_g, strict=True):
        torch.testing.assert_close(a, b)
    assert f"mode={mode}" in repr(mod)


def test_fused_chain_batched_and_sum_reduction():
    x, y = _pair(14, 10, 4, 20)
    sp_x, sp_y = _spectra(14, 10, 5, 21)
    one = soft_fmap_chain(x, y, sp_x, sp_y, n_scales=None, reduction="sum")

    def two_of(sp: Spectrum) -> Spectrum:
        return Spectrum(sp.evecs.expand(2, -1, -1), sp.evals.expand(2, -1), sp.mass.expand(2, -1))

    two = soft_fmap_chain(
        x.expand(2, -1, -1), y.expand(2, -1, -1), two_of(sp_x), two_of(sp_y),
        n_scales=None, reduction="sum", mode="online",
    )  # fmt: skip
    assert two.C.shape == (2, 5, 5)
    torch.testing.assert_close(two.C[1], one.C)
    torch.testing.assert_close(two.loss, one.loss)
    torch.testing.assert_close(one.C, one.C_raw)  # n_scales=None: no wavelet filter


def test_no_mn_tensor_is_saved_for_backward():
    # autograd itself keeps nothing [m, n]; online mode has no buffer at all.
    m, n = 40, 30
    x, y = _pair(m, n, 4, 30)
    sp_x, sp_y = _spectra(m, n, 6, 31)
    saved: list[int] = []

    def pack(t):
        saved.append(t.numel())
        return t

    with torch.autograd.graph.saved_tensors_hooks(pack, lambda t: t):
        out = soft_fmap_chain(x, y, sp_x, sp_y, mode="online")
    assert max(saved) < m * n
    assert all(k.buf is None for k in out.P._kernels)
    out.loss.backward()
    assert torch.isfinite(x.grad).all()


def test_collapsed_features_uniform_in_every_storage():
    x = torch.ones(5, 3, dtype=F64, requires_grad=True)
    y = torch.ones(4, 3, dtype=F64, requires_grad=True)
    for storage in ["lean", "online"]:
        P = soft_map(x, y, storage=storage)
        torch.testing.assert_close(P.dense(), torch.full((5, 4), 0.25, dtype=F64))
        gx, gy = torch.autograd.grad((P @ torch.arange(4.0, dtype=F64)).sum(), (x, y))
        assert torch.isfinite(gx).all() and torch.isfinite(gy).all()


def test_in_place_edit_of_the_storage_is_caught():
    x, y = _pair(6, 5, 2, 40)
    P = sinkhorn(x, y)
    with pytest.raises(RuntimeError, match="modified inplace"):
        P.mul_(2.0)  # autograd forbids it on the returned view
    # Sneaking past autograd: the kernel stores P and checks its version before backward.
    sm = soft_map(x, y)
    sm.dense().detach().mul_(2.0)
    with pytest.raises(RuntimeError, match="modified in place"):
        (sm @ torch.ones(5, dtype=F64)).sum().backward()


def test_batched_buffers_backward_and_edit_check():
    # The buffers of a batch are views of one tensor with one version counter: a later pair's
    # forward write must not look like an edit of an earlier pair's P (it once did).
    x1, y1 = _pair(12, 9, 3, 41)
    x2, y2 = _pair(12, 9, 3, 42, outliers=20.0)  # pair 2 takes another internal path
    x, y = torch.stack([x1, x2]).detach().requires_grad_(), torch.stack([y1, y2]).detach()
    y.requires_grad_()
    Z = torch.randn(2, 9, 2, generator=_gen(43), dtype=F64)
    W = torch.randn(2, 12, 9, generator=_gen(44), dtype=F64)
    ref = _value_and_grads(sinkhorn_naive, x, y, Z, W)
    for mode in ("dense", "lean"):
        got = _value_and_grads({**MODES, "dense": sinkhorn_lean}[mode], x, y, Z, W)
        for a, b in zip(got, ref, strict=True):
            assert _rel(a, b) < 1e-9, mode
    sm = soft_map(x, y)
    sm.dense().detach()[1].mul_(2.0)
    with pytest.raises(RuntimeError, match="modified in place"):
        (sm @ Z).sum().backward()


@pytest.mark.parametrize("mode", ["naive", "dense", "lean", "online"])
def test_one_entry_point_for_every_mode(mode):
    # sinkhorn(mode=...) is what the fmap modules call: a tensor for naive / dense, an operator
    # for lean / online, the same P in every mode; the default is the dense mode.
    x, y = _pair(13, 8, 3, 45)
    P = sinkhorn(x, y, mode=mode, block_elems=30)
    assert isinstance(P, SoftMap) == (mode in ("lean", "online"))
    dense = P if isinstance(P, torch.Tensor) else P.dense()
    torch.testing.assert_close(dense, sinkhorn_naive(x, y))
    assert torch.equal(sinkhorn(x, y), sinkhorn(x, y, mode="dense"))


def test_errors():
    x, y = _pair(6, 5, 2, 50)
    with pytest.raises(ConfigError, match="storage"):
        soft_map(x, y, storage="gpu")
    with pytest.raises(ConfigError, match="mode"):
        sinkhorn(x, y, mode="fast")
    with pytest.raises(ConfigError, match="mode"):
        WaveletFmap(mode="fast")
    for mode in ("naive", "dense", "lean", "online"):  # one check for every entry point
        with pytest.raises(ConfigError, match="sigma"):
            sinkhorn(x, y, sigma=0.0, mode=mode)
    with pytest.raises(ConfigError, match="sigma"):
        soft_map(x, y, sigma=0.0)
    with pytest.raises(ConfigError, match="sigma"):
        WaveletFmap(sigma=-1.0)
    with pytest.raises(ConfigError, match="n_iter"):
        WaveletFmap(n_iter=-1)
    with pytest.raises(ConfigError, match="n_iter"):
        soft_map(x, y, n_iter=-1)
    with pytest.raises(ShapeError, match="channels"):
        soft_map(x, y[:, :1])
    P = soft_map(x, y)
    with pytest.raises(ShapeError, match="rows"):
        P @ torch.ones(6, 2, dtype=F64)
    with pytest.raises(AttributeError, match="mode='dense'"):
        P.sum()  # noqa: B018 - a SoftMap is not a tensor
    with pytest.raises(ShapeError):
        P.unsqueeze(1)


def test_lean_ops_flush_denormals_only_while_they_run():
    assert not denormals_flushed()  # the test process runs with the default mode
    x = torch.randn(40, 8, requires_grad=True)
    y = torch.randn(50, 8, requires_grad=True)
    seen = []
    original = kernel.StabilizedKernel.forward

    def spy(self, n_iter):
        seen.append(denormals_flushed())
        return original(self, n_iter)

    kernel.StabilizedKernel.forward = spy
    try:
        P = sinkhorn_lean(x, y)
        (P * torch.randn(40, 50)).sum().backward()
    finally:
        kernel.StabilizedKernel.forward = original
    assert seen == [True]  # flushed inside the op ...
    assert not denormals_flushed()  # ... and restored afterwards
    assert torch.isfinite(x.grad).all() and torch.isfinite(y.grad).all()


def test_floored_exp_is_normal_and_keeps_a_sharp_kernel_exact():
    """``exp`` is floored just above the smallest normal float (x86 ``exp`` is many times slower
    where it underflows); on a kernel where most entries underflow, the lean paths still match
    the naive autograd."""
    tiny = torch.finfo(torch.float32).tiny
    v = torch.tensor([-1000.0, -87.4, -50.0, 0.0])
    out = numerics.exp_(v.clone())
    assert out[0] == out[1] and tiny <= float(out[0]) < 1.02 * tiny  # normal, not 0 or denormal
    assert torch.equal(out[2:], v[2:].exp())
    # points spread along a line: far pairs cost many times the mean, so many entries underflow
    u = torch.randn(16, generator=_gen(7))
    x, y = (
        (torch.rand(k, 1, generator=_gen(8 + k)) * u + 0.01 * torch.randn(k, 16, generator=_gen(k)))
        .float()
        .requires_grad_()
        for k in (300, 400)
    )
    d = torch.cdist(x.detach(), y.detach()).square()
    log_k = -d / (2 * 0.1**2 * d.mean())
    assert float((log_k - log_k.amax(1, keepdim=True) < -87.4).float().mean()) > 0.15
    Z = torch.randn(400, 8, generator=_gen(5))
    W = torch.randn(300, 400, generator=_gen(6))
    x64, y64 = (t.detach().double().requires_grad_() for t in (x, y))
    ref = _value_and_grads(sinkhorn_naive, x64, y64, Z.double(), W.double())
    # float32 itself is ~2e-5 off on this kernel: the floored exp must add nothing to that
    plain = _value_and_grads(sinkhorn_naive, x, y, Z, W)
    naive = [_rel(a, b) for a, b in zip(plain, ref, strict=True)]
    for mode, fn in MODES.items():
        got = _value_and_grads(fn, x, y, Z, W)
        errors = [_rel(a, b) for a, b in zip(got, ref, strict=True)]
        assert all(e <= 1.5 * e0 + 1e-6 for e, e0 in zip(errors, naive, strict=True)), mode


@pytest.fixture
def no_host_reads(monkeypatch):
    """Run the kernels as on a GPU (sync-free) and fail on any read of a tensor's value on the
    host (``float(t)``, ``bool(t)``, ``t.item()``, ...): each would stall a CUDA stream."""
    monkeypatch.setattr(kernel, "_sync_free", lambda device: True)
    return host_read_guard(monkeypatch)


@pytest.mark.parametrize("mode", ["dense", "lean", "online"])
@pytest.mark.parametrize("weighted", [False, True], ids=["uniform", "area"])
def test_sync_free_path_reads_nothing_on_the_host_and_is_exact(
    monkeypatch, no_host_reads, mode, weighted
):
    # The GPU path, run on CPU: log domain from the start, no range checks, no host reads; the
    # same values and gradients as plain autograd. Remote outliers: the CPU fast path would
    # have to fall back here. Weighted marginals: their value check is skipped off the CPU.
    x, y = _pair(40, 30, 16, 7, outliers=20.0)
    Z = torch.randn(30, 4, generator=_gen(8), dtype=F64)
    W = torch.randn(40, 30, generator=_gen(9), dtype=F64)
    w = {"mass_x": _weights(40, 11), "mass_y": _weights(30, 12)} if weighted else {}
    ref = _value_and_grads(lambda u, v: sinkhorn_naive(u, v, **w), x, y, Z, W)
    fn = {**MODES, "dense": sinkhorn_lean}[mode]
    monkeypatch.setattr(defaults, "_checks_values", lambda device: False)  # as on a GPU
    no_host_reads["on"] = True
    P = fn(x, y, block_elems=100, **w)
    dense = P if isinstance(P, torch.Tensor) else P.dense()
    gx, gy = torch.autograd.grad(_probe(P, Z, W), (x, y))
    no_host_reads["on"] = False
    kern = P._kernels[0] if isinstance(P, SoftMap) else soft_map(x, y, block_elems=100)._kernels[0]
    assert kern.path == ("online" if mode == "online" else "log")
    assert kern.contract_ref is None
    for a, b in zip((dense.detach(), gx, gy), ref, strict=True):
        assert _rel(a, b) < 1e-9


def test_sync_free_chain_and_float32(no_host_reads):
    # The fused Eq. 3 -> 7 chain as a GPU training step runs it, in float32, batched.
    x, y = _pair(120, 90, 16, 3, torch.float32)
    ex = torch.randn(2, 120, 10, generator=_gen(1))
    ey = torch.randn(2, 90, 10, generator=_gen(2))
    mass = torch.rand(2, 120, generator=_gen(3)) + 0.5
    lx = torch.sort(torch.rand(2, 10, generator=_gen(4)) * 50).values
    ly = torch.sort(torch.rand(2, 10, generator=_gen(5)) * 50).values
    sp_x, sp_y = Spectrum(ex, lx, mass), Spectrum(ey, ly, torch.ones(2, 90))  # mass_y: unread

    def run(mode):
        xb, yb = torch.stack([x, 0.8 * x]), torch.stack([y, y + 0.1])
        out = soft_fmap_chain(xb, yb, sp_x, sp_y, mode=mode, block_elems=3000)
        return (out.C.detach(), *torch.autograd.grad(out.loss, (x, y)))

    no_host_reads["on"] = False
    ref = run("naive")
    for mode in ("dense", "lean", "online"):
        no_host_reads["on"] = True
        got = run(mode)
        no_host_reads["on"] = False
        errors = [_rel(a, b) for a, b in zip(got, ref, strict=True)]
        assert max(errors) < 1e-4, (mode, errors)


def test_host_read_guard_catches_the_cpu_fast_path(monkeypatch):
    # The guard of the two tests above works: the CPU fast path does read potentials (its range
    # checks), and the guard says so.
    armed = host_read_guard(monkeypatch, reads=("__float__",))
    armed["on"] = True
    x, y = _pair(20, 15, 4, 2)
    with pytest.raises(HostReadError):
        soft_map(x, y)
    armed["on"] = False


def test_kernels_stay_exact_under_reduced_matmul_precision():
    # matmul_precision=medium makes float32 products bfloat16 (also on AVX-512 BF16 CPUs; TF32
    # with "high" on GPUs). The Sinkhorn kernels compute theirs at full precision regardless:
    # a reduced-precision cost would be off by 0.03 or more in log P (terms of ~50 and more).
    x, y = _pair(200, 150, 64, 11, torch.float32)
    Z = torch.randn(150, 6, generator=_gen(12))
    W = torch.randn(200, 150, generator=_gen(13))

    def run(fn):  # P @ Z only through the lean product: a torch matmul would be bf16 itself
        P = fn(x, y)
        dense = P if isinstance(P, torch.Tensor) else P.dense()
        out = (dense * W).sum() + (dense * W).square().sum()
        if isinstance(P, SoftMap):
            out = out + (P @ Z).square().sum()
        return (dense.detach(), *torch.autograd.grad(out, (x, y)))

    ref = {mode: run(fn) for mode, fn in MODES.items()}
    with matmul_precision("medium"):
        assert torch.get_float32_matmul_precision() == "medium"
        got = {mode: run(fn) for mode, fn in MODES.items()}
        a = torch.randn(300, 258, generator=_gen(14))
        bf16_like = _rel(a @ a.T, (a.double() @ a.double().T).float())
        assert torch.get_float32_matmul_precision() == "medium"  # restored after each kernel
    for mode, vals in got.items():
        errors = [_rel(g, r) for g, r in zip(vals, ref[mode], strict=True)]
        assert max(errors) < 1e-6, (mode, errors)
    if bf16_like > 1e-4:  # this CPU honours the setting: naive would not have stayed exact
        naive = run(sinkhorn_naive)
        with matmul_precision("medium"):
            naive_bf16 = run(sinkhorn_naive)
        assert _rel(naive_bf16[0], naive[0]) > 1e-3


def test_matmul_precision_setting():
    before = torch.get_float32_matmul_precision()
    with torch_settings(precision="high"):
        assert torch.get_float32_matmul_precision() == "high"
    assert torch.get_float32_matmul_precision() == before
    with pytest.raises(ConfigError, match="matmul_precision"), torch_settings(precision="tf32"):
        pass


# ------------------------------------------------------------ on every device (``device``)


def _f32_pair(m: int, n: int, q: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """float32 features of a pair (one generator for both), on the CPU."""
    g = _gen(seed)
    return torch.randn(m, q, generator=g), 1.3 * torch.randn(n, q, generator=g) + 0.4


def _run_on(fn, x, y, W, Z):
    """``P``'s entries and the gradients of a probe through them and ``P @ Z``, left on the
    inputs' device (copying them to the host would sync)."""
    x, y = x.clone().requires_grad_(), y.clone().requires_grad_()
    P = fn(x, y)
    dense = P if isinstance(P, torch.Tensor) else P.dense()
    out = (dense * W).sum() + (dense * W).square().sum() + (P @ Z).square().sum()
    gx, gy = torch.autograd.grad(out, (x, y))
    return dense.detach(), gx, gy


def _host(ts):
    return [t.double().cpu() for t in ts]


STORAGES = {
    "dense": sinkhorn_lean,
    "lean": lambda a, b: soft_map(a, b, storage="lean"),
    "online": lambda a, b: soft_map(a, b, storage="online"),
}

#: Bound on lean vs naive Sinkhorn in float32 on one device. CPU: that of
#: ``test_float32_matches_naive_values_and_gradients`` (float32 rounding; 1.3e-5 here, online
#: storage, grad y). CUDA: the bound this test had as a CUDA-only test, kept as it was; not run on
#: a GPU yet, and maybe too tight there (the sync-free path, run on CPU, is 1.4e-5 off naive here).
NAIVE_BOUND = {"cpu": 3e-5, "cuda": 1e-5}


@pytest.mark.parametrize("storage", list(STORAGES))
def test_lean_sinkhorn_on_device_matches_cpu_without_host_syncs(device, storage):
    x, y = _f32_pair(700, 600, 32, 0)
    W = torch.randn(700, 600, generator=_gen(1))
    Z = torch.randn(600, 8, generator=_gen(2))
    ref = _host(_run_on(STORAGES[storage], x, y, W, Z))  # CPU
    args = [t.to(device) for t in (x, y, W, Z)]
    with no_host_syncs(device):
        got = _run_on(STORAGES[storage], *args)
    got = _host(got)
    errors = [_rel(g, r) for g, r in zip(got, ref, strict=True)]
    assert max(errors) < 1e-5, errors
    naive = _host(_run_on(sinkhorn_naive, *args))
    assert max(_rel(g, r) for g, r in zip(got, naive, strict=True)) < NAIVE_BOUND[device.type]


def test_kernels_on_device_stay_exact_with_tf32(device):
    # matmul_precision=high: TF32 products on a GPU; the kernels keep theirs at full float32
    x, y = _f32_pair(500, 400, 64, 3)
    W = torch.randn(500, 400, generator=_gen(4))
    Z = torch.randn(400, 8, generator=_gen(5))
    args = [t.to(device) for t in (x, y, W, Z)]
    lean = STORAGES["lean"]  # P @ Z inside the kernels
    ref = _host(_run_on(lean, *args))
    with matmul_precision("high"):
        got = _host(_run_on(lean, *args))
    assert max(_rel(g, r) for g, r in zip(got, ref, strict=True)) < 1e-6


def test_fused_chain_on_device_runs_without_host_syncs(device):
    x, y = (t.to(device).requires_grad_() for t in _f32_pair(300, 280, 16, 6))
    ex = torch.randn(300, 20, generator=_gen(7)).to(device)
    ey = torch.randn(280, 20, generator=_gen(8)).to(device)
    mass = (torch.rand(300, generator=_gen(9)) + 0.5).to(device)
    lx = torch.sort(torch.rand(20, generator=_gen(10)) * 50).values.to(device)
    ly = torch.sort(torch.rand(20, generator=_gen(11)) * 50).values.to(device)
    sp_x, sp_y = Spectrum(ex, lx, mass), Spectrum(ey, ly, torch.ones(280, device=device))
    with no_host_syncs(device):
        out = soft_fmap_chain(x, y, sp_x, sp_y, mode="lean")
        out.loss.backward()
    assert torch.isfinite(x.grad).all() and torch.isfinite(y.grad).all()
