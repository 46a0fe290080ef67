"""Spectral projection and the soft-map functional map of Eq. (4).

Conventions (SPEC "Notation"): eigenvectors are mass-orthonormal, ``Phi^T A Phi = I``, so
``pinv(Phi) = Phi^T A`` with ``A`` the lumped (diagonal) vertex mass, passed as a vector.
``C [k_M, k_N]`` maps spectral coefficients on N to coefficients on M:
``C = Phi_M^T A_M Pi Phi_N`` for a (soft) pointwise map ``Pi [m, n]`` from M to N.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from rfmnet.batching import add_batch, drop_batch
from rfmnet.errors import ShapeError

if TYPE_CHECKING:  # spectrum.py imports spectral_project from here
    from rfmnet.fmap.spectrum import Spectrum


def spectral_project(f: torch.Tensor, evecs: torch.Tensor, mass: torch.Tensor) -> torch.Tensor:
    """Spectral coefficients ``pinv(Phi) f = Phi^T A f`` of vertex functions.

    Args:
        f: ``[B, V, q]`` or ``[V, q]`` functions on the vertices.
        evecs: ``[B, V, k]`` or ``[V, k]`` mass-orthonormal eigenvectors ``Phi``.
        mass: ``[B, V]`` or ``[V]`` lumped vertex areas (the diagonal of ``A``).

    Returns:
        ``[B, k, q]`` (or ``[k, q]``) coefficients.
    """
    (f_, ev, ms), batched = add_batch([f, evecs, mass], [2, 2, 1], ["f", "evecs", "mass"])
    if not (f_.shape[1] == ev.shape[1] == ms.shape[1]):
        raise ShapeError(
            f"f {tuple(f.shape)}, evecs {tuple(evecs.shape)} and mass {tuple(mass.shape)} must "
            "have the same number of vertices; pass the eigenvectors and mass of the same shape"
        )
    coeffs = (ev * ms.unsqueeze(-1)).transpose(-1, -2) @ f_  # [B, k, q]
    return drop_batch(coeffs, batched)


def pull_back(P: torch.Tensor, evecs_y: torch.Tensor) -> torch.Tensor:
    """``P Phi_N``: the eigenvectors of N pulled back to M through a soft map.

    Args:
        P: ``[B, m, n]`` or ``[m, n]`` soft map from M to N (a tensor or a lean ``SoftMap``).
        evecs_y: ``[B, n, ky]`` or ``[n, ky]`` eigenvectors of N.

    Returns:
        ``[B, m, ky]`` (or ``[m, ky]``).
    """
    (p, ey), batched = add_batch([P, evecs_y], [2, 2], ["P", "evecs_y"])
    if p.shape[-1] != ey.shape[-2]:
        raise ShapeError(
            f"P {tuple(P.shape)} has {p.shape[-1]} columns but evecs_y {tuple(evecs_y.shape)} has "
            f"{ey.shape[-2]} vertices; P must be [m, n] from M (evecs_x) to N (evecs_y)"
        )
    return drop_batch(p @ ey, batched)


def fmap_from_soft_map(P: torch.Tensor, spec_x: Spectrum, spec_y: Spectrum) -> torch.Tensor:
    """Functional map of a soft pointwise map, Eq. (4): ``C = Phi_M^T A_M P Phi_N``.

    Args:
        P: ``[B, m, n]`` or ``[m, n]`` soft map from M to N (rows are distributions over N).
        spec_x: spectrum of M, ``evecs [B, m, kx]`` or ``[m, kx]`` (its eigenvectors and mass).
        spec_y: spectrum of N, ``evecs [B, n, ky]`` or ``[n, ky]`` (its eigenvectors).

    Returns:
        ``C`` ``[B, kx, ky]`` (or ``[kx, ky]``).
    """
    return spec_x.project(pull_back(P, spec_y.evecs))
