"""Maps that need no trained model: the ground-truth map and the axiomatic HKS/WKS + ZoomOut
baseline. Both return a pointwise map ``p2p [m]`` from shape X to shape Y;
:func:`baseline_predictor` makes either a predictor over two shape sets (``eval.py baseline=``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
import torch
from scipy.spatial import cKDTree

from rfmnet.errors import ConfigError, CorrespondenceError
from rfmnet.fmap.functional import fmap_lstsq, zoomout
from rfmnet.fmap.spectrum import Spectrum
from rfmnet.geometry.shape import SpectralShape


def ground_truth_p2p(
    x: SpectralShape, y: SpectralShape, corres_x: np.ndarray, corres_y: np.ndarray
) -> np.ndarray:
    """The pointwise map that the ground truth defines, on every vertex of X.

    A vertex of X hit by several ground-truth rows takes the first row's target; vertices hit
    by none take the target of their nearest (Euclidean) vertex that has one. Its geodesic error
    is therefore only the vertex snapping of the ground truth (several template points per vertex).

    Args:
        x, y: the shapes.
        corres_x: ``[R]`` rows on X (``-1``: missing).
        corres_y: ``[R]`` rows on Y.

    Returns:
        ``[m]`` int64.

    Raises:
        CorrespondenceError: no row is present on both shapes (as the evaluation does for such
            a pair), e.g. every row fell on a component that ``components=largest`` removed.
    """
    ok = (corres_x >= 0) & (corres_y >= 0)
    if not ok.any():
        raise CorrespondenceError(
            f"pair {x.name}->{y.name}: no ground-truth row is present on both shapes (none of "
            f"{len(ok)} rows survived preprocessing); data.preprocess.components=largest drops "
            "the rows on the removed components (data.preprocess.components=keep keeps them), "
            "else check its .vts files"
        )
    cx, cy = corres_x[ok], corres_y[ok]
    first_rows = np.unique(cx, return_index=True)[1]
    known_v, known_t = cx[first_rows], cy[first_rows]
    p2p = np.empty(x.n_verts, np.int64)
    _, nearest = cKDTree(x.verts[known_v]).query(x.verts)
    p2p[:] = known_t[nearest]
    p2p[known_v] = known_t
    return p2p


def zoomout_baseline(
    x: SpectralShape,
    y: SpectralShape,
    k_init: int = 30,
    k_end: int = 128,
    step: int = 1,
    descriptors: tuple[str, ...] = ("hks", "wks"),
    lambda_reg: float = 1e-3,
) -> np.ndarray:
    """Axiomatic baseline: a descriptor-preservation functional map (HKS + WKS, Laplacian
    commutativity regularized, Eq. 2 with GeomFmaps' regularizer) at ``k_init``, refined by
    ZoomOut up to ``k_end``.

    Intrinsic descriptors cannot tell left from right, so this baseline suffers from
    symmetry flips: that is the point of comparing learned features against it.

    Returns:
        ``[m]`` int64 map from X to Y.
    """
    k_end = min(k_end, x.k, y.k)
    k_init = min(k_init, k_end)

    def feats(s: SpectralShape) -> torch.Tensor:
        parts = [torch.from_numpy(np.asarray(s.descriptor(d), np.float64)) for d in descriptors]
        f = torch.cat(parts, dim=1)
        return f / f.norm(dim=0, keepdim=True).clamp_min(1e-12)

    def spectrum(s: SpectralShape, k: int) -> Spectrum:
        def t(a):
            return torch.from_numpy(np.asarray(a, np.float64))

        return Spectrum(t(s.evecs[:, :k]), t(s.evals[:k]), t(s.mass))

    spec_x, spec_y = spectrum(x, k_end), spectrum(y, k_end)
    c0 = fmap_lstsq(
        feats(x), feats(y), spec_x.truncate(k_init), spec_y.truncate(k_init), lambda_reg
    )
    p2p, _ = zoomout(c0, spec_x, spec_y, step=step)
    return p2p.numpy().astype(np.int64)


def baseline_predictor(
    name: str, set_x, set_y, zoomout: Mapping | None = None
) -> Callable[[int, int], np.ndarray]:
    """The predictor of a baseline that needs no network.

    Args:
        name: ``gt`` (the ground-truth map, a sanity check) or ``zoomout`` (ZoomOut from a
            descriptor-based initial map).
        set_x: source shapes.
        set_y: target shapes.
        zoomout: ZoomOut's settings (``k_init``, ``k_end``, ``step``, ``descriptors``,
            ``lambda_reg``, as in ``eval.yaml``'s ``zoomout``); needed for ``zoomout``.

    Raises:
        ConfigError: another name, or ``zoomout`` without its settings.
    """
    if name == "gt":

        def predict(i, j):
            cx, cy = set_x.pair_corres(i, set_y, j)
            return ground_truth_p2p(set_x[i], set_y[j], cx, cy)

        return predict
    if name != "zoomout":
        raise ConfigError(f"unknown baseline {name!r}; use gt or zoomout")
    if zoomout is None:
        raise ConfigError("the zoomout baseline needs its settings (eval.yaml's zoomout: group)")
    z = zoomout

    def predict(i, j):
        return zoomout_baseline(
            set_x[i],
            set_y[j],
            k_init=z["k_init"],
            k_end=z["k_end"],
            step=z["step"],
            descriptors=tuple(z["descriptors"]),
            lambda_reg=z["lambda_reg"],
        )

    return predict
