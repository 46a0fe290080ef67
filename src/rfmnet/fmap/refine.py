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
    evecs_x: torch.Tensor,
    evecs_y: torch.Tensor,
    mass_x: torch.Tensor,
    evals_x: torch.Tensor,
    evals_y: torch.Tensor,
    method: str | None = None,
    k_start: int = DEFAULT_ZOOMOUT["k_start"],
    step: int = DEFAULT_ZOOMOUT["step"],
) -> torch.Tensor:
    """Pointwise map M -> N from a functional map, refined by ``method``.

    The plain map and ``mwp`` use the first ``kx`` / ``ky`` eigenpairs (``[kx, ky]`` the size of
    ``C``); ``zoomout`` grows the map up to all the eigenvectors given.

    Args:
        C: ``[B, kx, ky]`` or ``[kx, ky]`` functional map (e.g. a model's ``out.C``).
        evecs_x: ``[B, m, Kx]`` or ``[m, Kx]`` eigenvectors of M, ``Kx >= kx``.
        evecs_y: ``[B, n, Ky]`` or ``[n, Ky]`` eigenvectors of N, ``Ky >= ky``.
        mass_x: ``[B, m]`` or ``[m]`` vertex areas of M.
        evals_x: ``[B, >=kx]`` or ``[>=kx]`` eigenvalues of M (``mwp``).
        evals_y: ``[B, >=ky]`` or ``[>=ky]`` eigenvalues of N (``mwp``).
        method: ``None`` | ``"zoomout"`` | ``"mwp"``.
        k_start: ZoomOut's starting size (capped by the size of ``C``).
        step: eigenvectors ZoomOut adds per iteration.

    Returns:
        ``p2p`` ``[B, m]`` or ``[m]`` ``torch.long``, ``p2p[i]`` a vertex of N.
    """
    check_refinement(method)
    if method == "zoomout":
        k0 = min(int(k_start), C.shape[-1])
        p2p, _ = zoomout(C[..., :k0, :k0], evecs_x, evecs_y, mass_x, step=int(step))
    elif method == "mwp":
        p2p, _ = mwp_refine(C, evecs_x, evecs_y, mass_x, evals_x, evals_y)
    else:
        p2p = p2p_from_fmap(C, evecs_x, evecs_y)
    return p2p
