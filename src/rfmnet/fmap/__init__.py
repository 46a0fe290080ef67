"""Functional maps: Sinkhorn soft maps, Meyer-wavelet filtering, pointwise maps, refinement.

Pure functions live in :mod:`rfmnet.fmap.functional`; :mod:`rfmnet.fmap.modules` wraps them in one
``nn.Module`` per ``fmap=`` config choice (:func:`build_fmap`). Each shape of a pair enters as a
:class:`Spectrum` (eigenvectors, eigenvalues, vertex areas).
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
from rfmnet.fmap.spectrum import Spectrum

__all__ = [
    "FMAP_REGISTRY",
    "FmapModule",
    "FmapOutput",
    "LstsqFmap",
    "OTFmap",
    "SoftMap",
    "Spectrum",
    "WaveletFmap",
    "build_fmap",
]
