"""The pointwise map of a functional map, refined at test time or not (``refine=`` of a model).

- ``None``: nearest neighbours in the spectral embedding (:func:`~rfmnet.fmap.p2p.p2p_from_fmap`);
- ``"zoomout"``: ZoomOut from the top-left ``k_start x k_start`` block of ``C`` up to every
  eigenvector given (:func:`~rfmnet.fmap.zoomout.zoomout`);
- ``"mwp"``: the axiomatic MWP refinement at the size of ``C``
  (:func:`~rfmnet.fmap.mwp.mwp_refine`).
"""

from __future__ import annotations

import torch

from rfmnet.errors import ConfigError
from rfmnet.fmap.mwp import mwp_refine
from rfmnet.fmap.p2p import p2p_from_fmap
from rfmnet.fmap.spectrum import Spectrum
from rfmnet.fmap.zoomout import zoomout

REFINEMENTS = (None, "zoomout", "mwp")
DEFAULT_ZOOMOUT = {"k_start": 32, "step": 1}


def check_refinement(method: str | None) -> None:
    """Raise :class:`ConfigError` unless ``method`` is one of :data:`REFINEMENTS`."""
    if method not in REFINEMENTS:
        raise ConfigError(f"refine={method!r}; use one of null, zoomout, mwp")


@torch.no_grad()
def refine_map(
    C: torch.Tensor,
    spec_x: Spectrum,
    spec_y: Spectrum,
    method: str | None = None,
    k_start: int = DEFAULT_ZOOMOUT["k_start"],
    step: int = DEFAULT_ZOOMOUT["step"],
) -> torch.Tensor:
    """Pointwise map M -> N from a functional map, refined by ``method``.

    The plain map and ``mwp`` use the first ``kx`` / ``ky`` eigenpairs (``[kx, ky]`` the size of
    ``C``); ``zoomout`` grows the map up to all the eigenpairs given.

    Args:
        C: ``[B, kx, ky]`` or ``[kx, ky]`` functional map (e.g. a model's ``out.C``).
        spec_x: spectrum of M, ``evecs [B, m, Kx]`` or ``[m, Kx]``, ``Kx >= kx``.
        spec_y: spectrum of N, ``evecs [B, n, Ky]`` or ``[n, Ky]``, ``Ky >= ky``.
        method: ``None`` | ``"zoomout"`` | ``"mwp"``.
        k_start: ZoomOut's starting size (capped by the size of ``C``).
        step: eigenvectors ZoomOut adds per iteration.

    Returns:
        ``p2p`` ``[B, m]`` or ``[m]`` ``torch.long``, ``p2p[i]`` a vertex of N.
    """
    check_refinement(method)
    if method == "zoomout":
        k0 = min(int(k_start), C.shape[-1])
        p2p, _ = zoomout(C[..., :k0, :k0], spec_x, spec_y, step=int(step))
    elif method == "mwp":
        p2p, _ = mwp_refine(C, spec_x, spec_y)
    else:
        p2p = p2p_from_fmap(C, spec_x.evecs, spec_y.evecs)
    return p2p
