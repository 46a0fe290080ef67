"""scipy sparse matrices to torch sparse tensors.

The geometry package builds its operators (gradients, Laplacians) as ``scipy.sparse`` CSR in
float64; :func:`to_torch_sparse` is the one place they become torch tensors, for the data
pipeline (``gradX``/``gradY`` of every shape), the backbones' tests and the GPU heat-method
solver.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse
import torch

from rfmnet.errors import ConfigError

__all__ = ["to_torch_sparse"]


def to_torch_sparse(
    mat: scipy.sparse.spmatrix | scipy.sparse.sparray,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str | None = None,
    layout: str = "coo",
) -> torch.Tensor:
    """Convert a scipy sparse matrix to a torch sparse tensor.

    COO (the default) is the stable layout: it works with autograd on CPU and CUDA, can be
    stacked into ``[B, V, V]`` and moved with ``.to(device)``. CSR is offered for speed on CUDA
    (torch marks its CSR support as beta). A COO result is flagged coalesced (duplicates summed,
    indices sorted), and the flag survives ``.to(device)``.

    Args:
        mat: any scipy sparse matrix ``[R, C]``.
        dtype: torch dtype of the values.
        device: target device.
        layout: ``"coo"`` (coalesced) or ``"csr"``.

    Returns:
        torch sparse ``[R, C]`` tensor.
    """
    csr = scipy.sparse.csr_matrix(mat)
    csr.sum_duplicates()
    csr.sort_indices()
    shape = tuple(int(s) for s in csr.shape)
    if layout == "coo":
        coo = csr.tocoo()
        idx = torch.from_numpy(np.stack([coo.row, coo.col]).astype(np.int64))
        vals = torch.from_numpy(np.asarray(coo.data)).to(dtype)
        out = torch.sparse_coo_tensor(
            idx, vals, shape, is_coalesced=True, check_invariants=False, dtype=dtype
        )
    elif layout == "csr":
        with warnings.catch_warnings():  # asked for explicitly: torch's "beta" notice is noise
            warnings.filterwarnings("ignore", message="Sparse CSR tensor support is in beta")
            out = torch.sparse_csr_tensor(
                torch.from_numpy(csr.indptr.astype(np.int64)),
                torch.from_numpy(csr.indices.astype(np.int64)),
                torch.from_numpy(np.asarray(csr.data)).to(dtype),
                shape,
                dtype=dtype,
                check_invariants=False,
            )
    else:
        raise ConfigError(f"unknown sparse layout {layout!r}; use 'coo' or 'csr'")
    return out if device is None else out.to(device)
