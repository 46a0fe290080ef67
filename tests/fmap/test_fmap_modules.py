"""The fmap modules and their registry: identity pair, shapes, truncation, errors, gradients."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from rfmnet.errors import ConfigError, ShapeError
from rfmnet.fmap import (
    FMAP_REGISTRY,
    FmapOutput,
    LstsqFmap,
    OTFmap,
    Spectrum,
    WaveletFmap,
    build_fmap,
)
from rfmnet.fmap.functional import p2p_from_fmap, wavelet_filter


def _pair_inputs(shape, q: int = 64, seed: int = 0):
    gen = torch.Generator().manual_seed(seed)
    feat = torch.randn(shape.evecs.shape[0], q, generator=gen, dtype=torch.float64)
    return (feat, feat, shape.spectrum, shape.spectrum)


def test_registry_and_build():
    assert set(FMAP_REGISTRY) == {"lstsq", "ot", "wavelet"}
    assert isinstance(build_fmap("lstsq", lambda_reg=0.1), LstsqFmap)
    assert isinstance(build_fmap("ot", sigma=0.2), OTFmap)
    m = build_fmap("wavelet", n_scales=4, k=16)
    assert isinstance(m, WaveletFmap) and isinstance(m, nn.Module)
    assert m.n_scales == 4 and m.k == (16, 16)
    assert len(list(m.parameters())) == 0


def test_build_errors_list_valid_choices():
    with pytest.raises(ConfigError, match="lstsq, ot, wavelet"):
        build_fmap("sinkhorn")
    with pytest.raises(ConfigError, match="does not take n_scales.*accepts lambda_reg, k"):
        build_fmap("lstsq", n_scales=5)
    with pytest.raises(ConfigError, match="n_scales"):
        build_fmap("wavelet", n_scales=0)


@pytest.mark.parametrize("name", ["lstsq", "ot", "wavelet"])
def test_identity_pair_gives_identity(bumpy, name: str):
    out = build_fmap(name, k=30)(*_pair_inputs(bumpy))
    assert isinstance(out, FmapOutput)
    eye = torch.eye(30, dtype=torch.float64)
    torch.testing.assert_close(out.C, eye, atol=1e-6, rtol=0)
    n = bumpy.evecs.shape[0]
    assert torch.equal(p2p_from_fmap(out.C, bumpy.evecs, bumpy.evecs), torch.arange(n))
    if name == "lstsq":
        assert out.P is None and out.C_raw is out.C
    else:
        assert out.P.shape == (n, n)
        torch.testing.assert_close(out.P, torch.eye(n, dtype=torch.float64), atol=1e-6, rtol=0)


def test_wavelet_output_is_filtered_raw_map(bumpy, bumpy_moved):
    moved, _ = bumpy_moved
    gen = torch.Generator().manual_seed(1)
    fx = torch.randn(bumpy.evecs.shape[0], 8, generator=gen, dtype=torch.float64)
    fy = torch.randn(moved.evecs.shape[0], 8, generator=gen, dtype=torch.float64)
    args = (fx, fy, bumpy.spectrum, moved.spectrum)
    out = WaveletFmap(k=(20, 24))(*args)
    assert out.C.shape == (20, 24) and out.C_raw.shape == (20, 24)
    torch.testing.assert_close(out.C, wavelet_filter(out.C_raw, bumpy.evals[:20], moved.evals[:24]))
    torch.testing.assert_close(out.C_raw, OTFmap(k=(20, 24))(*args).C)


def test_batched_equals_unbatched(bumpy, bumpy_moved):
    moved, _ = bumpy_moved
    gen = torch.Generator().manual_seed(2)
    n = bumpy.evecs.shape[0]
    fx = torch.randn(2, n, 40, generator=gen, dtype=torch.float64)
    fy = torch.randn(2, n, 40, generator=gen, dtype=torch.float64)

    def stack(a, b):
        return torch.stack([a, b])

    ex, ey = stack(bumpy.evecs, moved.evecs), stack(moved.evecs, bumpy.evecs)
    mx, my = stack(bumpy.mass, moved.mass), stack(moved.mass, bumpy.mass)
    lx, ly = stack(bumpy.evals, moved.evals), stack(moved.evals, bumpy.evals)
    spec_x, spec_y = Spectrum(ex, lx, mx), Spectrum(ey, ly, my)
    for name, kw in [("lstsq", {"lambda_reg": 1e-3}), ("ot", {}), ("wavelet", {})]:
        module = build_fmap(name, k=16, **kw)
        out = module(fx, fy, spec_x, spec_y)
        assert out.C.shape == (2, 16, 16)
        for b in range(2):
            one_x, one_y = Spectrum(ex[b], lx[b], mx[b]), Spectrum(ey[b], ly[b], my[b])
            torch.testing.assert_close(out.C[b], module(fx[b], fy[b], one_x, one_y).C)


def test_module_errors(bumpy):
    args = _pair_inputs(bumpy, q=8)
    with pytest.raises(ConfigError, match="underdetermined"):
        LstsqFmap(k=20)(*args)
    with pytest.raises(ConfigError, match="only 60 / 60 eigenpairs"):
        OTFmap(k=100)(*args)
    fx, fy, spec, _ = args
    with pytest.raises(ShapeError, match="spec_x has no batch axis"):  # batched features
        LstsqFmap()(fx[None], fy[None], spec, spec)


def test_gradients_reach_features(random_basis):
    phi_x, mass_x = random_basis(7, 3, 3)
    phi_y, mass_y = random_basis(6, 3, 4)
    lam = torch.tensor([0.0, 1.0, 2.0], dtype=torch.float64)
    spec_x, spec_y = Spectrum(phi_x, lam, mass_x), Spectrum(phi_y, lam, mass_y)
    gen = torch.Generator().manual_seed(5)
    fx = torch.randn(7, 4, generator=gen, dtype=torch.float64, requires_grad=True)
    fy = torch.randn(6, 4, generator=gen, dtype=torch.float64, requires_grad=True)
    module = WaveletFmap(sigma=0.5, n_iter=3)

    def fn(a, b):
        return module(a, b, spec_x, spec_y).C

    assert torch.autograd.gradcheck(fn, (fx, fy))
