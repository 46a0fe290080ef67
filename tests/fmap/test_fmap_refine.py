"""``refine_map``: the pointwise map of a model's ``refine=`` choice, from its functional map."""

from __future__ import annotations

import pytest
import torch

from rfmnet.errors import ConfigError
from rfmnet.fmap.functional import mwp_refine, p2p_from_fmap, refine_map, zoomout


@pytest.fixture
def pair():
    g = torch.Generator().manual_seed(0)
    m, n, k = 60, 50, 12
    ex, _ = torch.linalg.qr(torch.randn(m, k, dtype=torch.float64, generator=g))
    ey, _ = torch.linalg.qr(torch.randn(n, k, dtype=torch.float64, generator=g))
    lx = torch.linspace(0, 3, k, dtype=torch.float64)
    ly = torch.linspace(0, 3.3, k, dtype=torch.float64)
    C = torch.eye(k, dtype=torch.float64)[:8, :8] + 0.1 * torch.randn(8, 8, generator=g).double()
    return C, ex, ey, torch.full((m,), 1.0 / m, dtype=torch.float64), lx, ly


def test_each_method_is_its_function(pair):
    C, ex, ey, mx, lx, ly = pair
    plain = refine_map(C, ex, ey, mx, lx, ly)
    assert torch.equal(plain, p2p_from_fmap(C, ex[:, :8], ey[:, :8]))
    mwp = refine_map(C, ex, ey, mx, lx, ly, method="mwp")
    assert torch.equal(mwp, mwp_refine(C, ex[:, :8], ey[:, :8], mx, lx[:8], ly[:8])[0])
    zo = refine_map(C, ex, ey, mx, lx, ly, method="zoomout", k_start=4, step=2)
    assert torch.equal(zo, zoomout(C[:4, :4], ex, ey, mx, step=2)[0])  # up to all 12
    # k_start is capped by the size of the map
    capped = refine_map(C, ex, ey, mx, lx, ly, method="zoomout", k_start=32)
    assert torch.equal(capped, zoomout(C, ex, ey, mx)[0])
    assert plain.dtype == torch.long and plain.shape == (60,)


def test_an_unknown_method_is_a_config_error(pair):
    with pytest.raises(ConfigError, match="refine='icp'; use one of null, zoomout, mwp"):
        refine_map(*pair, method="icp")
