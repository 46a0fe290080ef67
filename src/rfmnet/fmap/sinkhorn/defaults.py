"""Defaults of the Sinkhorn layer and the one argument check of its entry points.

``sigma``, ``n_iter`` and the collapse guard ``eps`` are those of the authors' code (SPEC
"Sinkhorn as in the authors' code"); the block and tile sizes and the range limit are tuning
constants of the stabilized kernel (:mod:`rfmnet.fmap.sinkhorn.kernel`).
"""

from __future__ import annotations

import torch

from rfmnet.errors import ConfigError, ShapeError

DEFAULT_SIGMA = 0.1
DEFAULT_N_ITER = 10
DEFAULT_COLLAPSE_EPS = 1e-12

#: where a soft map lives: one ``[m, n]`` buffer per pair (``lean``) or none (``online``)
STORAGES = ("lean", "online")
#: what :func:`rfmnet.fmap.sinkhorn.sinkhorn` returns: a tensor (``naive``, ``dense``) or a
#: :class:`~rfmnet.fmap.sinkhorn.SoftMap` (``lean``, ``online``)
FMAP_MODES = ("naive", "dense", "lean", "online")
DEFAULT_BLOCK_ELEMS = 1 << 22  # entries per temporary block (16 MiB in float32)
#: entries per tile of a chain of elementwise passes (1 MiB in float32: stays in a core's L2), so
#: the chain reads and writes memory once instead of once per pass
TILE_ELEMS = 1 << 18
RANGE_LIMIT = 55.0  # float32; float64 gets 12x (see kernel._limit)


def check_args(
    sigma: float,
    n_iter: int,
    mode: str | None = None,
    storage: str | None = None,
    feat_x: torch.Tensor | None = None,
    feat_y: torch.Tensor | None = None,
) -> None:
    """Check the arguments of a Sinkhorn entry point; an argument left ``None`` is not checked.

    Args:
        sigma: entropic temperature, ``> 0``.
        n_iter: Sinkhorn rounds, an integer ``>= 0``.
        mode: an fmap mode, one of :data:`FMAP_MODES`.
        storage: a soft-map storage, one of :data:`STORAGES`.
        feat_x: ``[B, m, q]`` or ``[m, q]`` with ``m >= 1`` (checked together with ``feat_y``).
        feat_y: ``[B, n, q]`` or ``[n, q]`` with ``n >= 1`` and the same ``q``.

    Raises:
        ConfigError: ``sigma``, ``n_iter``, ``mode`` or ``storage`` is invalid.
        ShapeError: the features are not two sets of vertices with the same channels.
    """
    if sigma <= 0:
        raise ConfigError(f"sinkhorn sigma must be > 0, got {sigma}; the default is 0.1")
    if int(n_iter) != n_iter or n_iter < 0:
        raise ConfigError(f"sinkhorn n_iter must be an integer >= 0, got {n_iter}")
    if mode is not None and mode not in FMAP_MODES:
        raise ConfigError(f"unknown fmap mode {mode!r}; valid choices: {', '.join(FMAP_MODES)}")
    if storage is not None and storage not in STORAGES:
        raise ConfigError(f"unknown soft-map storage {storage!r}; choose one of {STORAGES}")
    if feat_x is None or feat_y is None:
        return
    if feat_x.ndim < 2 or feat_y.ndim < 2 or feat_x.shape[-2] < 1 or feat_y.shape[-2] < 1:
        raise ShapeError(
            f"feat_x {tuple(feat_x.shape)} and feat_y {tuple(feat_y.shape)} must be [m, q] / "
            "[n, q] (or batched) with at least one vertex each"
        )
    if feat_x.shape[-1] != feat_y.shape[-1]:
        raise ShapeError(
            f"feat_x {tuple(feat_x.shape)} and feat_y {tuple(feat_y.shape)} must have the same "
            "number of channels"
        )
