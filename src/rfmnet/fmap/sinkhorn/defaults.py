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
#: the Sinkhorn marginals of ``fmap=ot|wavelet``: every vertex weighs the same (the authors'
#: code) or its lumped area (the measure of the surface: a locally refined mesh keeps its map)
MARGINALS = ("uniform", "area")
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


def _checks_values(device: torch.device) -> bool:
    """Whether argument values are checked on ``device``: on CPU only, since on a GPU reading
    them on the host would stall the stream at every step."""
    return device.type == "cpu"


def check_marginals(marginals: str) -> str:
    """Return ``marginals`` if it is one of :data:`MARGINALS`, else raise ``ConfigError``."""
    if marginals not in MARGINALS:
        raise ConfigError(
            f"unknown Sinkhorn marginals {marginals!r}; choose one of {', '.join(MARGINALS)} "
            "(area: weigh every vertex by its area, for unevenly meshed or sampled shapes)"
        )
    return marginals


def log_marginals(
    weights: torch.Tensor | None, feat: torch.Tensor, name: str
) -> torch.Tensor | None:
    """The log of a Sinkhorn marginal, normalized to mean 1 per pair (``None``: uniform).

    Args:
        weights: ``[B, m]`` or ``[m]`` positive vertex weights (e.g. the lumped areas), or
            ``None``; ``[m]`` only for one pair. No gradient flows into them.
        feat: ``[B, m, q]`` or ``[m, q]``, the features the marginal belongs to (batch axis
            and vertex count are checked against it).
        name: the argument's name, for error messages.

    Returns:
        ``[B, m]`` ``log(weights / mean(weights))``, or ``None`` for uniform weights.

    Raises:
        ShapeError: the weights do not match the features, or (on CPU) are not finite and
            positive.
    """
    if weights is None:
        return None
    w = weights.detach().to(feat.dtype)
    w = w.unsqueeze(0) if w.ndim == 1 else w
    want = (feat.shape[0] if feat.ndim == 3 else 1, feat.shape[-2])
    if w.ndim != 2 or tuple(w.shape) != want:
        raise ShapeError(
            f"{name} {tuple(weights.shape)} must hold one weight per vertex of the features "
            f"{tuple(feat.shape)}, batched like them: shape {want if feat.ndim == 3 else want[1:]}"
        )
    if _checks_values(w.device) and not bool((torch.isfinite(w) & (w > 0)).all()):
        raise ShapeError(
            f"{name}: Sinkhorn marginal weights must be finite and > 0 (vertex areas); got "
            f"min {float(w.min()):.3g}, max {float(w.max()):.3g}"
        )
    return torch.log(w / w.mean(dim=1, keepdim=True))
