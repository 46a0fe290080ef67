"""Meyer filter bank: exact kernel values, Parseval tight frame, scales, guards."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from rfmnet.errors import ConfigError
from rfmnet.fmap.functional import meyer_filters, meyer_g, meyer_h, meyer_scales, meyer_v

SQRT_HALF = math.sqrt(0.5)


def _ref_v(x: float) -> float:
    return x**4 * (35 - 84 * x + 70 * x**2 - 20 * x**3)


def _ref_h(x: float) -> float:
    if x < 2 / 3:
        return 1.0
    if x < 4 / 3:
        return math.cos(math.pi / 2 * _ref_v(3 * x / 2 - 1))
    return 0.0


def _ref_g(x: float) -> float:
    if x < 2 / 3:
        return 0.0
    if x < 4 / 3:
        return math.sin(math.pi / 2 * _ref_v(3 * x / 2 - 1))
    if x < 8 / 3:
        return math.cos(math.pi / 2 * _ref_v(3 * x / 4 - 1))
    return 0.0


def _t(values) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.float64)


def test_v_polynomial_values():
    x = _t([0.0, 0.25, 0.5, 1.0])
    expected = _t([0.0, _ref_v(0.25), 0.5, 1.0])
    torch.testing.assert_close(meyer_v(x), expected)
    # v(x) + v(1 - x) = 1 is what makes h^2 + g^2 = 1.
    y = torch.linspace(0, 1, 101, dtype=torch.float64)
    torch.testing.assert_close(meyer_v(y) + meyer_v(1 - y), torch.ones_like(y))


def test_h_and_g_exact_values():
    x = _t([0.0, 0.5, 0.66, 2 / 3, 1.0, 4 / 3, 2.0, 8 / 3, 3.0, 10.0])
    h = _t([1.0, 1.0, 1.0, 1.0, SQRT_HALF, 0.0, 0.0, 0.0, 0.0, 0.0])
    g = _t([0.0, 0.0, 0.0, 0.0, SQRT_HALF, 1.0, SQRT_HALF, 0.0, 0.0, 0.0])
    torch.testing.assert_close(meyer_h(x), h, atol=1e-15, rtol=0)
    torch.testing.assert_close(meyer_g(x), g, atol=1e-15, rtol=0)


def test_h_and_g_match_scalar_reference():
    x = torch.linspace(-0.5, 3.5, 4001, dtype=torch.float64)
    torch.testing.assert_close(meyer_h(x), _t([_ref_h(float(a)) for a in x]))
    torch.testing.assert_close(meyer_g(x), _t([_ref_g(float(a)) for a in x]))


def test_scales_for_l5():
    s = meyer_scales(_t([3.0]), 5)
    torch.testing.assert_close(s, _t([[64, 32, 16, 8, 4]]) / 9.0)


@pytest.mark.parametrize("n_scales", [1, 2, 3, 5, 7])
@pytest.mark.parametrize("lambda_max", [1e-3, 1.0, 37.5, 812.0])
def test_parseval_on_dense_grid(n_scales: int, lambda_max: float):
    lam = torch.linspace(0.0, lambda_max, 20001, dtype=torch.float64)
    G = meyer_filters(lam, n_scales)  # lambda_max = lam[-1]
    assert G.shape == (n_scales + 1, lam.numel())
    torch.testing.assert_close(G.square().sum(0), torch.ones_like(lam), atol=1e-12, rtol=0)
    assert bool((G >= 0).all())


def test_filters_match_definition_and_bands():
    lmax = 3.0
    lam = torch.rand(200, dtype=torch.float64) * lmax
    lam[-1] = lmax
    G = meyer_filters(lam, 5)
    s = [4 / (3 * lmax) * 2 ** (5 - 1 - l) for l in range(5)]
    ref = [[_ref_h(s[0] * float(a)) for a in lam]]
    ref += [[_ref_g(sl * float(a)) for a in lam] for sl in s]
    torch.testing.assert_close(G, _t(ref))
    # lambda_max sits at the peak of the coarsest wavelet; 0 is pure scaling function.
    end = meyer_filters(_t([0.0, lmax]), 5)
    torch.testing.assert_close(end[:, 0], _t([1, 0, 0, 0, 0, 0]), atol=1e-15, rtol=0)
    torch.testing.assert_close(end[:, 1], _t([0, 0, 0, 0, 0, 1]), atol=1e-15, rtol=0)


def test_parseval_fails_beyond_lambda_max():
    G = meyer_filters(_t([1.5, 2.0, 5.0]), 5, lambda_max=1.0)
    total = G.square().sum(0)
    assert 0 < float(total[0]) < 1
    assert float(total[1]) == pytest.approx(0.0, abs=1e-15)
    assert float(total[2]) == 0.0


def test_lambda_max_zero_guard():
    G = meyer_filters(torch.zeros(4, dtype=torch.float64), 5)
    assert torch.isfinite(G).all()
    torch.testing.assert_close(G[0], torch.ones(4, dtype=torch.float64))
    torch.testing.assert_close(G[1:], torch.zeros(5, 4, dtype=torch.float64))


def test_batched_equals_unbatched_and_per_shape_lambda_max():
    ev = torch.sort(torch.rand(3, 30, dtype=torch.float64) * torch.tensor([[1.0], [10.0], [50.0]]))
    ev = ev.values
    G = meyer_filters(ev, 5)
    assert G.shape == (3, 6, 30)
    for b in range(3):
        torch.testing.assert_close(G[b], meyer_filters(ev[b], 5))
    lmax = _t([2.0, 20.0, 100.0])
    Gl = meyer_filters(ev, 5, lambda_max=lmax)
    for b in range(3):
        torch.testing.assert_close(Gl[b], meyer_filters(ev[b], 5, lambda_max=float(lmax[b])))


def test_gradient_finite_far_above_lambda_max():
    ev = _t([0.0, 0.5, 1.0, 1e3, 1e6]).requires_grad_()
    meyer_filters(ev, 5, lambda_max=1.0).sum().backward()
    assert torch.isfinite(ev.grad).all()


def test_invalid_scales():
    with pytest.raises(ConfigError, match="n_scales"):
        meyer_filters(torch.ones(3), 0)


def test_float32_parseval():
    lam = torch.from_numpy(np.linspace(0, 250.0, 5001, dtype=np.float32))
    G = meyer_filters(lam, 5)
    torch.testing.assert_close(G.square().sum(0), torch.ones_like(lam), atol=1e-5, rtol=0)
