"""``refine_map``: the pointwise map of a model's ``refine=`` choice, from its functional map."""

from __future__ import annotations

import pytest
import torch

from rfmnet.errors import ConfigError
from rfmnet.fmap import Spectrum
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
    spec_x = Spectrum(ex, lx, torch.full((m,), 1.0 / m, dtype=torch.float64))
    spec_y = Spectrum(ey, ly, torch.full((n,), 1.0 / n, dtype=torch.float64))
    return C, spec_x, spec_y


def test_each_method_is_its_function(pair):
    C, sx, sy = pair
    plain = refine_map(C, sx, sy)
    assert torch.equal(plain, p2p_from_fmap(C, sx.evecs[:, :8], sy.evecs[:, :8]))
    mwp = refine_map(C, sx, sy, method="mwp")
    assert torch.equal(mwp, mwp_refine(C, sx.truncate(8), sy.truncate(8))[0])
    zo = refine_map(C, sx, sy, method="zoomout", k_start=4, step=2)
    assert torch.equal(zo, zoomout(C[:4, :4], sx, sy, step=2)[0])  # up to all 12
    # k_start is capped by the size of the map
    capped = refine_map(C, sx, sy, method="zoomout", k_start=32)
    assert torch.equal(capped, zoomout(C, sx, sy)[0])
    assert plain.dtype == torch.long and plain.shape == (60,)


def test_an_unknown_method_is_a_config_error(pair):
    with pytest.raises(ConfigError, match="refine='icp'; use one of null, zoomout, mwp"):
        refine_map(*pair, method="icp")
