"""Training losses: RFMNet's Eq. (7), supervised baselines, SURFMNet-style penalties.

Pure functions (torch in, torch out, batched ``[B, ...]`` or unbatched) live in
:mod:`~rfmnet.losses.unsupervised`, :mod:`~rfmnet.losses.supervised` and
:mod:`~rfmnet.losses.structural`; :class:`FmapLoss` (built by :func:`build_loss` from a ``loss=``
config choice) combines them; each ``loss=`` name is a subclass registered in :data:`LOSSES`. Every
loss is reduced within a pair and averaged over a batch.
"""

from rfmnet.losses.composite import (
    GEO_ROWS,
    LOSS_NAMES,
    LOSSES,
    REVERSE_MAP,
    FmapLoss,
    FmapSupLoss,
    FmnetSupLoss,
    UnsupLoss,
    build_loss,
)
from rfmnet.losses.structural import (
    bijectivity_penalty,
    descriptor_penalty,
    laplacian_penalty,
    orthogonality_penalty,
)
from rfmnet.losses.supervised import (
    fmap_sup_loss,
    fmnet_soft_geodesic_loss,
    fmnet_soft_rows,
    gt_fmap,
)
from rfmnet.losses.unsupervised import rfm_unsup_loss

__all__ = [
    "GEO_ROWS",
    "LOSSES",
    "LOSS_NAMES",
    "REVERSE_MAP",
    "FmapLoss",
    "FmapSupLoss",
    "FmnetSupLoss",
    "UnsupLoss",
    "bijectivity_penalty",
    "build_loss",
    "descriptor_penalty",
    "fmap_sup_loss",
    "fmnet_soft_geodesic_loss",
    "fmnet_soft_rows",
    "gt_fmap",
    "laplacian_penalty",
    "orthogonality_penalty",
    "rfm_unsup_loss",
]
