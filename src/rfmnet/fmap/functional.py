"""Pure, batched functional-map functions (torch in, torch out).

Every function accepts batched ``[B, ...]`` or unbatched tensors and returns the same kind.
Notation: source M (``*_x``, ``m`` vertices), target N (``*_y``, ``n`` vertices); ``C [kx, ky]``
maps spectral coefficients on N to coefficients on M, ``C ~ Phi_M^T A_M Pi Phi_N``.
"""

from rfmnet.fmap.lstsq import fmap_lstsq
from rfmnet.fmap.meyer import meyer_filters, meyer_g, meyer_h, meyer_scales, meyer_v
from rfmnet.fmap.mwp import mwp_refine
from rfmnet.fmap.p2p import fmap_from_p2p, nearest_neighbors, p2p_from_fmap
from rfmnet.fmap.partial import partial_k
from rfmnet.fmap.refine import refine_map
from rfmnet.fmap.sinkhorn import (
    SoftMap,
    log_sinkhorn,
    normalized_cost,
    pairwise_sq_dist,
    sinkhorn,
    sinkhorn_lean,
    sinkhorn_naive,
    soft_map,
)
from rfmnet.fmap.spectral import fmap_from_soft_map, spectral_project
from rfmnet.fmap.wavelet import wavelet_filter, wavelet_weights
from rfmnet.fmap.zoomout import zoomout

__all__ = [
    "SoftMap",
    "fmap_from_p2p",
    "fmap_from_soft_map",
    "fmap_lstsq",
    "log_sinkhorn",
    "meyer_filters",
    "meyer_g",
    "meyer_h",
    "meyer_scales",
    "meyer_v",
    "mwp_refine",
    "nearest_neighbors",
    "normalized_cost",
    "p2p_from_fmap",
    "pairwise_sq_dist",
    "partial_k",
    "refine_map",
    "sinkhorn",
    "sinkhorn_lean",
    "sinkhorn_naive",
    "soft_map",
    "spectral_project",
    "wavelet_filter",
    "wavelet_weights",
    "zoomout",
]
