"""Spectral point descriptors from a truncated eigenbasis: HKS and WKS (torch in, torch out).

Both accept unbatched ``evals [K]``, ``evecs [V, K]`` or batched ``[B, K]``, ``[B, V, K]`` tensors,
and are differentiable. :data:`DESCRIPTOR_DIMS` is the one table of the input descriptors' sizes
(the ``input_features`` a backbone can take).
"""

from __future__ import annotations

import math

import torch

from rfmnet.geometry.shot import SHOT_DIM

HKS_TIMES = (1e-2, 1.0, 16)  # (t_min, t_max, n): logspace(-2, 0, 16), SPEC
WKS_ENERGIES = 100  # energies of the default WKS

#: channels of each input descriptor with its default settings (``SpectralShape.descriptor``)
DESCRIPTOR_DIMS: dict[str, int] = {
    "hks": HKS_TIMES[2],
    "wks": WKS_ENERGIES,
    "xyz": 3,
    "shot": SHOT_DIM,
}


def hks_times(
    n: int = HKS_TIMES[2], t_min: float = HKS_TIMES[0], t_max: float = HKS_TIMES[1]
) -> torch.Tensor:
    """Logarithmically spaced diffusion times ``[n]`` (SPEC: ``logspace(-2, 0, 16)``)."""
    return torch.logspace(math.log10(t_min), math.log10(t_max), n, dtype=torch.float64)


def hks(
    evals: torch.Tensor, evecs: torch.Tensor, times: torch.Tensor | None = None
) -> torch.Tensor:
    """Heat kernel signature ``HKS(x, t) = Σ_i exp(-λ_i t) φ_i(x)²``.

    Args:
        evals: ``[K]`` or ``[B, K]`` eigenvalues.
        evecs: ``[V, K]`` or ``[B, V, K]`` eigenvectors.
        times: ``[T]`` diffusion times (default 16 times ``logspace(-2, 0)``).

    Returns:
        ``[V, T]`` or ``[B, V, T]``.
    """
    if times is None:
        times = hks_times()
    times = times.to(device=evecs.device, dtype=evecs.dtype)
    coefs = torch.exp(-evals.unsqueeze(-1) * times)  # [..., K, T]
    return (evecs**2) @ coefs  # [..., V, T]


def wks(
    evals: torch.Tensor,
    evecs: torch.Tensor,
    n_energies: int = WKS_ENERGIES,
    sigma_factor: float = 7.0,
) -> torch.Tensor:
    """Wave kernel signature (Aubry et al. 2011), the standard log-energy variant.

    Energies ``e`` are evenly spaced in ``[log λ_1, log λ_K]`` (the zero eigenvalue is left out),
    ``σ = sigma_factor · Δe``, ``WKS(x, e) = Σ_i φ_i(x)² exp(-(e - log λ_i)² / 2σ²) / C_e`` with
    ``C_e = Σ_i exp(-(e - log λ_i)² / 2σ²)``.

    Args:
        evals: ``[K]`` or ``[B, K]``.
        evecs: ``[V, K]`` or ``[B, V, K]``.
        n_energies: number of energies (descriptor dimension).
        sigma_factor: width of the band-pass filters in units of the energy step.

    Returns:
        ``[V, n_energies]`` or ``[B, V, n_energies]``.
    """
    tiny = torch.finfo(evecs.dtype).tiny
    valid = evals > 1e-5 * evals.amax(dim=-1, keepdim=True).clamp_min(tiny)  # [..., K]
    log_e = torch.log(evals.clamp_min(tiny))
    big = torch.finfo(evecs.dtype).max
    e_min = torch.where(valid, log_e, torch.full_like(log_e, big)).amin(dim=-1, keepdim=True)
    e_max = log_e.amax(dim=-1, keepdim=True)
    steps = torch.linspace(0, 1, n_energies, dtype=evecs.dtype, device=evecs.device)
    energies = e_min + (e_max - e_min) * steps  # [..., E]
    sigma = sigma_factor * (e_max - e_min) / max(n_energies - 1, 1)  # [..., 1]
    diff = energies.unsqueeze(-2) - log_e.unsqueeze(-1)  # [..., K, E]
    coefs = torch.exp(-(diff**2) / (2 * sigma.unsqueeze(-1) ** 2)) * valid.unsqueeze(-1)
    norm = coefs.sum(dim=-2, keepdim=True).clamp_min(tiny)  # [..., 1, E]
    return (evecs**2) @ (coefs / norm)
