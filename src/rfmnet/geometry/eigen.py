"""The truncated Laplace-Beltrami eigenbasis: ``L φ = λ diag(mass) φ``, first ``k`` pairs.

Shift-invert Lanczos (``scipy.sparse.linalg.eigsh``) as in the authors' code: solve with
``L + ε I`` and shift ``σ = ε``; on a factorization or convergence failure, retry with a shift ten
times larger (up to ``max_retries``). The eigenpairs of ``L + ε I`` are those of ``L`` biased by
about ``ε V / area`` (``V`` vertices), which grows with each retry, so the returned eigenvalues
are the Rayleigh quotients ``φᵀ L φ`` of the mass-normalized eigenvectors: exact for ``L`` up to
a second-order error. Negative eigenvalues (round-off) are clipped to 0 and the eigenvectors are
returned mass-orthonormal (``Φᵀ diag(mass) Φ = I``). Lanczos starts from a seeded vector, so a
shape's eigenbasis is the same, bit for bit, in every run.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from rfmnet.errors import ShapeError

log = logging.getLogger(__name__)


def eigendecomposition(
    L: sp.spmatrix,
    mass: np.ndarray,
    k: int,
    *,
    eps: float = 1e-8,
    tol: float = 1e-10,
    max_retries: int = 4,
    name: str = "shape",
) -> tuple[np.ndarray, np.ndarray]:
    """First ``k`` generalized eigenpairs.

    Args:
        L: ``[V, V]`` symmetric PSD stiffness matrix.
        mass: ``[V]`` lumped mass (positive).
        k: number of eigenpairs, ``1 <= k < V``.
        eps: initial regularization and shift.
        tol: relative accuracy of the Lanczos iteration (0 = machine precision).
        max_retries: shift increases (×10 each) before giving up.
        name: used in messages.

    Returns:
        ``evals [k]`` ascending, non-negative, and ``evecs [V, k]`` with
        ``evecsᵀ diag(mass) evecs = I``.

    Raises:
        ShapeError: ``k`` not smaller than the vertex count, or every retry failed.
    """
    n = L.shape[0]
    _check_k(n, k, name)
    mass = np.asarray(mass, dtype=np.float64)
    M = sp.diags(mass).tocsc()
    L = sp.csc_matrix(L, dtype=np.float64)
    evecs = _shift_invert_eigsh(L, M, k, eps=eps, tol=tol, max_retries=max_retries, name=name)
    evals, evecs = _rayleigh_pairs(L, mass, evecs)
    if not (np.isfinite(evals).all() and np.isfinite(evecs).all()):
        raise ShapeError(f"{name}: eigendecomposition produced non-finite values")
    return evals, evecs


def _check_k(n: int, k: int, name: str) -> None:
    """Raise unless ``1 <= k < n`` (``n`` vertices)."""
    if k < 1:
        raise ShapeError(f"{name}: k={k} eigenpairs requested; k must be >= 1")
    if k >= n:
        raise ShapeError(
            f"{name}: has {n} vertices but k={k} eigenpairs were requested; use k <= {n - 1} "
            "(k=N, which sets data.preprocess.k) or a finer mesh"
        )


def _start(n: int) -> np.ndarray:
    """ARPACK's start vector ``[n]``, seeded: the same shape gives the same eigenbasis, bit for
    bit, in every run (scipy's default draws a fresh random vector each call)."""
    return np.random.default_rng(0).uniform(-1.0, 1.0, n)


def _shift_invert_eigsh(
    L: sp.csc_matrix,
    M: sp.csc_matrix,
    k: int,
    *,
    eps: float,
    tol: float,
    max_retries: int,
    name: str,
) -> np.ndarray:
    """Eigenvectors ``[V, k]`` of ``(L + shift I) φ = λ M φ`` nearest ``σ = shift``, the shift
    starting at ``eps`` and growing ×10 on each failure (``max_retries`` times).

    Raises:
        ShapeError: every attempt failed.
    """
    n = L.shape[0]
    shift = eps
    last_err: Exception | None = None
    for _attempt in range(max_retries + 1):
        try:
            op = (L + shift * sp.identity(n, format="csc")).tocsc()
            # Factor (L + εI - σM) once ourselves: a symmetric fill-reducing ordering makes the
            # solves several times cheaper than eigsh's default factorization.
            lu = sla.splu((op - shift * M).tocsc(), permc_spec="MMD_AT_PLUS_A")
            op_inv = sla.LinearOperator((n, n), matvec=lu.solve, dtype=np.float64)
            _evals, evecs = sla.eigsh(
                op, k=k, M=M, sigma=shift, which="LM", OPinv=op_inv, tol=tol, v0=_start(n)
            )
            return evecs
        except (RuntimeError, sla.ArpackError, sla.ArpackNoConvergence, ValueError) as exc:
            last_err = exc
            log.warning("%s: eigsh failed with shift %.1e (%s); retrying", name, shift, exc)
            shift *= 10.0
    raise ShapeError(
        f"{name}: eigendecomposition failed after {max_retries + 1} attempts ({last_err}); "
        "the mesh may be degenerate: check for isolated pieces or zero-area regions"
    )


def _rayleigh_pairs(
    L: sp.csc_matrix, mass: np.ndarray, evecs: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Mass-normalize ``evecs [V, k]`` exactly and sort them by their Rayleigh quotients
    ``φᵀ L φ`` (clipped at 0): the eigenvalues of ``L`` itself, without the shift's bias."""
    # eigsh returns M-orthonormal vectors up to round-off; renormalize columns exactly.
    norms = np.sqrt(np.einsum("vk,v,vk->k", evecs, mass, evecs))
    evecs = evecs / norms
    # Rayleigh quotients: the eigenvalues of L itself, without the bias of the εI term
    evals = np.einsum("vk,vk->k", evecs, L @ evecs)
    order = np.argsort(evals)
    evals = np.clip(evals[order], 0.0, None)
    evecs = evecs[:, order]
    return evals, evecs
