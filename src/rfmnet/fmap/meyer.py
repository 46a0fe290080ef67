"""Meyer spectral filter bank: one scaling function and ``L`` wavelets forming a Parseval frame.

Exactly as in SPEC "Meyer filter bank" (L = 5 wavelets + 1 scaling function, "Nf = 6"):

- ``v(x) = x^4 (35 - 84 x + 70 x^2 - 20 x^3)``;
- scaling ``h(x)``: 1 for ``x < 2/3``; ``cos(pi/2 v(3x/2 - 1))`` for ``2/3 <= x < 4/3``; else 0;
- wavelet ``g(x)``: 0 for ``x < 2/3``; ``sin(pi/2 v(3x/2 - 1))`` for ``2/3 <= x < 4/3``;
  ``cos(pi/2 v(3x/4 - 1))`` for ``4/3 <= x < 8/3``; else 0;
- scales ``s_l = 4 / (3 lambda_max) * 2^(L-1-l)``, ``l = 0..L-1``;
- filters ``G_0(lam) = h(s_0 lam)``, ``G_{l+1}(lam) = g(s_l lam)``.

Then ``sum_s G_s(lam)^2 = 1`` for every ``lam`` in ``[0, lambda_max]`` (Parseval). Above
``lambda_max`` only the coarsest-scale wavelet remains and the sum decays to 0 at
``2 lambda_max``.

Everything is vectorized over scales (one tensor op per piece), so there are no closures in loops.
"""

from __future__ import annotations

import math

import torch

from rfmnet.batching import add_batch, drop_batch
from rfmnet.errors import ConfigError

DEFAULT_N_SCALES = 5


def meyer_v(x: torch.Tensor) -> torch.Tensor:
    """Meyer's auxiliary polynomial ``v(x) = x^4 (35 - 84x + 70x^2 - 20x^3)`` (any shape)."""
    return x**4 * (35.0 - 84.0 * x + 70.0 * x**2 - 20.0 * x**3)


def _v01(t: torch.Tensor) -> torch.Tensor:
    return meyer_v(t.clamp(0.0, 1.0)).clamp(0.0, 1.0)


def _cos_v(t: torch.Tensor) -> torch.Tensor:
    # Clamp the argument so that the polynomial stays bounded outside its piece: values there are
    # masked by torch.where, and an inf in a masked branch would still poison the gradient with
    # NaN. Clamp the value too: rounding can push v(~1) just above 1, and cos below 0.
    return torch.cos(0.5 * math.pi * _v01(t))


def _sin_v(t: torch.Tensor) -> torch.Tensor:
    return torch.sin(0.5 * math.pi * _v01(t))


def meyer_h(x: torch.Tensor) -> torch.Tensor:
    """Meyer scaling kernel ``h(x)`` (elementwise, any shape)."""
    one, zero = torch.ones_like(x), torch.zeros_like(x)
    mid = _cos_v(1.5 * x - 1.0)
    return torch.where(x < 2.0 / 3.0, one, torch.where(x < 4.0 / 3.0, mid, zero))


def meyer_g(x: torch.Tensor) -> torch.Tensor:
    """Meyer wavelet kernel ``g(x)`` (elementwise, any shape)."""
    zero = torch.zeros_like(x)
    rise = _sin_v(1.5 * x - 1.0)
    fall = _cos_v(0.75 * x - 1.0)
    out = torch.where(x < 8.0 / 3.0, fall, zero)
    out = torch.where(x < 4.0 / 3.0, rise, out)
    return torch.where(x < 2.0 / 3.0, zero, out)


def meyer_scales(lambda_max: torch.Tensor, n_scales: int = DEFAULT_N_SCALES) -> torch.Tensor:
    """Wavelet scales ``s_l = 4 / (3 lambda_max) * 2^(L-1-l)``.

    Args:
        lambda_max: ``[B]`` largest eigenvalue of each shape. Values ``<= 0`` (a basis made only
            of constant functions) are replaced by 1: every eigenvalue is then 0, where ``G_0 = 1``
            and the wavelets vanish whatever the scale, so the filters stay exact.
        n_scales: ``L``, the number of wavelets.

    Returns:
        ``[B, L]`` scales, largest (finest in space, lowest in frequency) first.
    """
    lam = torch.where(lambda_max > 0, lambda_max, torch.ones_like(lambda_max))
    powers = 2.0 ** torch.arange(n_scales - 1, -1, -1, dtype=lam.dtype, device=lam.device)  # [L]
    return (4.0 / (3.0 * lam)).unsqueeze(-1) * powers


def meyer_filters(
    evals: torch.Tensor,
    n_scales: int = DEFAULT_N_SCALES,
    lambda_max: float | torch.Tensor | None = None,
) -> torch.Tensor:
    """Meyer filter bank evaluated at the eigenvalues of a shape.

    Args:
        evals: ``[B, k]`` or ``[k]`` Laplacian eigenvalues (non-negative).
        n_scales: ``L``, number of wavelets; the bank has ``L + 1`` filters.
        lambda_max: ``[B]`` tensor, a float, or ``None`` for the largest eigenvalue of each shape
            (``lambda_k`` for sorted eigenvalues).

    Returns:
        ``G`` ``[B, L + 1, k]`` (or ``[L + 1, k]``): ``G[:, 0]`` is the scaling function
        ``h(s_0 lam)``, ``G[:, l + 1] = g(s_l lam)``.

    Raises:
        ConfigError: if ``n_scales < 1``.
    """
    if n_scales < 1:
        raise ConfigError(f"n_scales (L) must be >= 1, got {n_scales}; the paper uses L = 5")
    (ev,), batched = add_batch([evals], [1], ["evals"])
    if lambda_max is None:
        lmax = ev.max(dim=-1).values  # [B]
    else:
        lmax = torch.as_tensor(lambda_max, dtype=ev.dtype, device=ev.device).expand(ev.shape[0])
    s = meyer_scales(lmax, n_scales)  # [B, L]
    g = meyer_g(s.unsqueeze(-1) * ev.unsqueeze(-2))  # [B, L, k]
    h = meyer_h(s[:, :1].unsqueeze(-1) * ev.unsqueeze(-2))  # [B, 1, k]
    return drop_batch(torch.cat([h, g], dim=-2), batched)
