"""Tests for rfmnet.geometry.sparse: scipy sparse to torch sparse."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse
import torch

from rfmnet.errors import ConfigError
from rfmnet.geometry.sparse import to_torch_sparse


def test_to_torch_sparse_layouts_dtype_and_coalesced_flag() -> None:
    rng = np.random.default_rng(0)
    mat = scipy.sparse.random(6, 7, density=0.4, random_state=rng, format="csr")
    dense = torch.from_numpy(mat.toarray())
    for layout, torch_layout in (("coo", torch.sparse_coo), ("csr", torch.sparse_csr)):
        t = to_torch_sparse(mat, dtype=torch.float64, layout=layout)
        assert t.layout == torch_layout and t.shape == (6, 7)
        torch.testing.assert_close(t.to_dense(), dense, rtol=0, atol=0)
    assert to_torch_sparse(mat).dtype == torch.float32
    assert to_torch_sparse(mat).is_coalesced()
    with pytest.raises(ConfigError, match="layout"):
        to_torch_sparse(mat, layout="bsr")


def test_to_torch_sparse_sums_duplicate_entries() -> None:
    mat = scipy.sparse.coo_matrix(([1.0, 2.0, 3.0], ([0, 0, 1], [1, 1, 0])), shape=(2, 2))
    expected = torch.tensor([[0.0, 3.0], [3.0, 0.0]], dtype=torch.float64)
    for layout in ("coo", "csr"):
        t = to_torch_sparse(mat, dtype=torch.float64, layout=layout)
        torch.testing.assert_close(t.to_dense(), expected, rtol=0, atol=0)
