"""rfmnet: robust deep functional maps for non-rigid shape correspondence."""

__version__ = "0.1.0"
