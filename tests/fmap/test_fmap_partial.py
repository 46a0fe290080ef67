"""The k_M rule for partial shapes."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import trimesh

from rfmnet.errors import ConfigError
from rfmnet.fmap.functional import partial_k


def test_exact_values():
    full = torch.tensor([0.0, 1.0, 2.0, 3.0, 4.0])
    assert partial_k(torch.tensor([0.0, 0.5, 1.5, 2.0, 2.5]), full, 3) == 4  # <= is inclusive
    assert partial_k(torch.tensor([0.0, 2.5, 3.0]), full, 3) == 1
    assert partial_k(torch.tensor([5.0, 6.0]), full, 3) == 1  # at least 1
    assert partial_k(torch.tensor([0.0, 0.1, 0.2]), full, 5) == 3  # capped at kp
    assert partial_k(np.array([0.0, 1.0, 9.0]), np.array([0.0, 4.0]), 2) == 2


def test_batched_returns_long_tensor():
    full = torch.tensor([[0.0, 1.0, 2.0], [0.0, 10.0, 20.0]])
    part = torch.tensor([[0.0, 1.5, 3.0, 4.0], [0.0, 5.0, 15.0, 19.0]])
    k = partial_k(part, full, 3)
    assert k.dtype == torch.long and k.tolist() == [2, 4]


def test_k_full_out_of_range():
    with pytest.raises(ConfigError, match="k_full"):
        partial_k(torch.zeros(3), torch.zeros(3), 4)
    with pytest.raises(ConfigError, match="k_full"):
        partial_k(torch.zeros(3), torch.zeros(3), 0)


def test_half_sphere_keeps_about_half_the_eigenpairs(eigen):
    # Weyl's law: the eigenvalue count below lam grows like area * lam / (4 pi), so a part with
    # half the area keeps about half of the full shape's eigenpairs.
    sphere = trimesh.creation.icosphere(subdivisions=3)
    v, f = np.asarray(sphere.vertices), np.asarray(sphere.faces)
    keep = v[f].mean(1)[:, 2] > 0
    used = np.unique(f[keep])
    remap = -np.ones(len(v), dtype=np.int64)
    remap[used] = np.arange(len(used))
    full = eigen(v, f, 40)
    half = eigen(v[used], remap[f[keep]], 40)
    k = partial_k(half.evals, full.evals, 36)
    assert 14 <= k <= 22, k
