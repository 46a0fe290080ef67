"""Functional maps: Sinkhorn soft maps, Meyer-wavelet filtering, pointwise maps, refinement.

Pure functions live in :mod:`rfmnet.fmap.functional`; :mod:`rfmnet.fmap.modules` wraps them in one
``nn.Module`` per ``fmap=`` config choice (:func:`build_fmap`).
"""

from rfmnet.fmap.modules import (
    FMAP_REGISTRY,
    FmapModule,
    FmapOutput,
    LstsqFmap,
    OTFmap,
    WaveletFmap,
    build_fmap,
)
from rfmnet.fmap.sinkhorn import SoftMap

__all__ = [
    "FMAP_REGISTRY",
    "FmapModule",
    "FmapOutput",
    "LstsqFmap",
    "OTFmap",
    "SoftMap",
    "WaveletFmap",
    "build_fmap",
]
