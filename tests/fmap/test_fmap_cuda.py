"""The Sinkhorn layer on a GPU: same values and gradients as on CPU, and no host syncs.

Skipped without CUDA (the CI machines have none); run them on a GPU machine with
``python -m pytest -q tests/fmap/test_fmap_cuda.py``.
"""

from __future__ import annotations

import pytest
import torch
from fused_chain import soft_fmap_chain

from rfmnet.fmap.sinkhorn import sinkhorn_lean, sinkhorn_naive, soft_map
from rfmnet.fmap.spectrum import Spectrum
from rfmnet.runtime import matmul_precision

pytestmark = pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA GPU")


def _pair(m: int, n: int, q: int, seed: int):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(m, q, generator=g), 1.3 * torch.randn(n, q, generator=g) + 0.4


def _run(fn, x, y, W, Z):
    x, y = x.clone().requires_grad_(), y.clone().requires_grad_()
    P = fn(x, y)
    dense = P if isinstance(P, torch.Tensor) else P.dense()
    out = (dense * W).sum() + (dense * W).square().sum() + (P @ Z).square().sum()
    gx, gy = torch.autograd.grad(out, (x, y))
    return dense.detach(), gx, gy  # on the device: copying to the host would sync


def _host(ts):
    return [t.double().cpu() for t in ts]


def _rel(a, b):
    return float((a - b).abs().max() / b.abs().max())


@pytest.mark.parametrize("storage", ["dense", "lean", "online"])
def test_gpu_lean_sinkhorn_matches_cpu_without_host_syncs(storage):
    x, y = _pair(700, 600, 32, 0)
    W = torch.randn(700, 600, generator=torch.Generator().manual_seed(1))
    Z = torch.randn(600, 8, generator=torch.Generator().manual_seed(2))
    fns = {
        "dense": sinkhorn_lean,
        "lean": lambda a, b: soft_map(a, b, storage="lean"),
        "online": lambda a, b: soft_map(a, b, storage="online"),
    }
    ref = _host(_run(fns[storage], x, y, W, Z))  # CPU
    dev = torch.device("cuda")
    torch.cuda.synchronize()
    torch.cuda.set_sync_debug_mode("error")
    try:
        got = _run(fns[storage], x.to(dev), y.to(dev), W.to(dev), Z.to(dev))
    finally:
        torch.cuda.set_sync_debug_mode("default")
    got = _host(got)
    errors = [_rel(g, r) for g, r in zip(got, ref, strict=True)]
    assert max(errors) < 1e-5, errors
    naive = _host(_run(sinkhorn_naive, x.to(dev), y.to(dev), W.to(dev), Z.to(dev)))
    assert max(_rel(g, r) for g, r in zip(got, naive, strict=True)) < 1e-5


def test_gpu_kernels_stay_exact_with_tf32():
    x, y = _pair(500, 400, 64, 3)
    W = torch.randn(500, 400, generator=torch.Generator().manual_seed(4))
    Z = torch.randn(400, 8, generator=torch.Generator().manual_seed(5))
    dev = torch.device("cuda")
    args = (x.to(dev), y.to(dev), W.to(dev), Z.to(dev))
    lean = lambda a, b: soft_map(a, b, storage="lean")  # noqa: E731 (P @ Z inside the kernels)
    ref = _host(_run(lean, *args))
    with matmul_precision("high"):
        got = _host(_run(lean, *args))
    assert max(_rel(g, r) for g, r in zip(got, ref, strict=True)) < 1e-6


def test_gpu_fused_chain_runs_without_host_syncs():
    dev = torch.device("cuda")
    x, y = (t.to(dev).requires_grad_() for t in _pair(300, 280, 16, 6))
    ex, ey = torch.randn(300, 20, device=dev), torch.randn(280, 20, device=dev)
    mass = torch.rand(300, device=dev) + 0.5
    lx = torch.sort(torch.rand(20, device=dev) * 50).values
    ly = torch.sort(torch.rand(20, device=dev) * 50).values
    sp_x, sp_y = Spectrum(ex, lx, mass), Spectrum(ey, ly, torch.ones(280, device=dev))
    torch.cuda.synchronize()
    torch.cuda.set_sync_debug_mode("error")
    try:
        out = soft_fmap_chain(x, y, sp_x, sp_y, mode="lean")
        out.loss.backward()
    finally:
        torch.cuda.set_sync_debug_mode("default")
    assert torch.isfinite(x.grad).all() and torch.isfinite(y.grad).all()
