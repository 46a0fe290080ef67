"""Denoising a point cloud before its operators: each point moved onto a local quadric fitted to
its neighbours (moving least squares of degree 2, one "jet" per point).

Scanner noise hurts a cloud twice: the coordinates a network reads are displaced, and the area
estimate that scales the cloud to unit area grows with the noise (each point's local
triangulation becomes rough), so a noisy scan comes out too small. Fitting a smooth surface to
each neighbourhood and projecting the point onto it removes most of the noise normal to the
surface, which is the part that changes the geometry; noise along the surface only resamples it.

Per point and iteration: the ``k`` nearest neighbours (the point included), their centroid and
PCA frame ``(t1, t2, n)``, the least-squares height function
``h(u, v) = a u^2 + b uv + c v^2 + d u + e v + f`` of the neighbours in that frame, and the
point's new position ``centroid + u t1 + v t2 + h(u, v) n`` at its own ``(u, v)``. A plane
(degree 1) would flatten curved parts; the quadric keeps them. The point indices do not change,
so ground truth stays valid.
"""

from __future__ import annotations

import numpy as np

from rfmnet.errors import ShapeError


def denoise_cloud(points: np.ndarray, k: int = 30, iterations: int = 1) -> np.ndarray:
    """Project every point of a cloud onto the quadric fitted to its neighbourhood.

    Args:
        points: ``[V, 3]`` point positions (any scale: neighbourhoods are counts, not radii).
        k: neighbours per fit, the point itself included; at least 10, clipped to ``V``.
        iterations: projection passes (0: the points unchanged).

    Returns:
        ``[V, 3]`` float64 denoised positions, in the same order.

    Raises:
        ShapeError: fewer than 10 points, non-finite coordinates, ``k < 10`` or negative
            ``iterations``.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ShapeError(f"denoise_cloud: points must be [V, 3], got {pts.shape}")
    if iterations < 0:
        raise ShapeError(f"denoise_cloud: iterations={iterations} must be >= 0")
    if k < 10:
        raise ShapeError(f"denoise_cloud: k={k} must be >= 10 (6 quadric coefficients)")
    if len(pts) < 10:
        raise ShapeError(f"denoise_cloud: {len(pts)} points; at least 10 are needed")
    if not np.isfinite(pts).all():
        raise ShapeError("denoise_cloud: the points have non-finite coordinates")
    for _ in range(iterations):
        pts = _project_once(pts, min(k, len(pts)))
    return pts


def _project_once(pts: np.ndarray, k: int) -> np.ndarray:
    """One projection pass of :func:`denoise_cloud` on ``pts [V, 3]`` with ``k`` neighbours."""
    import scipy.spatial

    _, idx = scipy.spatial.cKDTree(pts).query(pts, k=k)
    nb = pts[np.asarray(idx, dtype=np.int64).reshape(len(pts), k)]  # [V, k, 3]
    centre = nb.mean(axis=1)  # [V, 3]
    local = nb - centre[:, None]
    _, frames = np.linalg.eigh(np.einsum("vki,vkj->vij", local, local))  # ascending
    # frames[..., 0] is the normal (least variance), [..., 2] and [..., 1] span the plane
    uvw = np.einsum("vki,vij->vkj", local, frames[:, :, ::-1])  # [V, k, (u, v, w)]
    u, v, w = uvw[..., 0], uvw[..., 1], uvw[..., 2]
    design = np.stack([u * u, u * v, v * v, u, v, np.ones_like(u)], axis=-1)  # [V, k, 6]
    # normal equations with a tiny ridge: a degenerate neighbourhood (collinear points) keeps a
    # finite, near-planar fit instead of a singular solve
    gram = np.einsum("vki,vkj->vij", design, design)
    scale = np.trace(gram, axis1=1, axis2=2)[:, None, None] / 6.0
    gram = gram + 1e-9 * scale * np.eye(6)
    coef = np.linalg.solve(gram, np.einsum("vki,vk->vi", design, w)[..., None])[..., 0]
    p = pts - centre
    pu = np.einsum("vi,vi->v", p, frames[:, :, 2])
    pv = np.einsum("vi,vi->v", p, frames[:, :, 1])
    h = (
        coef[:, 0] * pu * pu
        + coef[:, 1] * pu * pv
        + coef[:, 2] * pv * pv
        + coef[:, 3] * pu
        + coef[:, 4] * pv
        + coef[:, 5]
    )
    out = centre + pu[:, None] * frames[:, :, 2] + pv[:, None] * frames[:, :, 1]
    return out + h[:, None] * frames[:, :, 0]
