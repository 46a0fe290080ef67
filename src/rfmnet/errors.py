"""Exceptions raised by rfmnet.

Every error says what was wrong and what to do about it. They derive from ``ValueError``
(bad input) or ``FileNotFoundError`` (missing data) so callers can catch them generically.
"""


class ShapeError(ValueError):
    """A mesh or point cloud that cannot be processed as given (bad values, bad topology)."""


class TooFewVerticesError(ShapeError):
    """A shape with no more vertices than the eigenpairs ``k`` it needs (``n_verts``, ``k``)."""

    def __init__(self, message: str, n_verts: int, k: int):
        super().__init__(message)
        self.n_verts, self.k = int(n_verts), int(k)

    def __reduce__(self):  # across the preprocessing worker processes, with its fields
        return (type(self), (str(self), self.n_verts, self.k))


class ShapeReadError(ShapeError):
    """A shape file that is unreadable, truncated or in an unsupported format."""


class CorrespondenceError(ValueError):
    """A ground-truth correspondence file (``.vts``) that does not fit its shape."""


class DatasetNotFoundError(FileNotFoundError):
    """A dataset folder or its files are missing."""


class DatasetError(ValueError):
    """A dataset folder whose files contradict each other (e.g. two files for one shape)."""


class ConfigError(ValueError):
    """A configuration that cannot work; raised before any heavy work starts."""
