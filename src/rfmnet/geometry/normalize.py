"""Placing shapes in a common frame: area-weighted centroid at the origin, unit total area.

Meshes use the exact surface area. Point clouds have no faces, so their area is the sum of the
robust point-cloud Laplacian's lumped mass (the Voronoi-like area that each point represents), and
their centroid is the mass-weighted mean of the points. With that rule a densely sampled cloud of
a unit-area surface is itself (close to) unit area, so meshes and clouds of one surface agree.
"""

from __future__ import annotations

import numpy as np

from rfmnet.errors import ShapeError


def face_areas(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Triangle areas.

    Args:
        verts: ``[V, 3]``.
        faces: ``[F, 3]``.

    Returns:
        ``[F]`` areas.
    """
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def surface_area(verts: np.ndarray, faces: np.ndarray) -> float:
    """Total area of a mesh, or the estimated area of a point cloud (``faces`` empty)."""
    if len(faces) == 0:
        return float(point_cloud_areas(verts).sum())
    return float(face_areas(verts, faces).sum())


def point_cloud_areas(verts: np.ndarray, n_neighbors: int = 30) -> np.ndarray:
    """Per-point area of a point cloud: the lumped mass of ``robust_laplacian``.

    Args:
        verts: ``[V, 3]``.
        n_neighbors: neighbourhood size of the local triangulation.

    Returns:
        ``[V]`` areas.
    """
    from rfmnet.geometry.laplacian import point_cloud_laplacian

    return point_cloud_laplacian(verts, n_neighbors)[1]


def centroid_and_area(
    verts: np.ndarray, faces: np.ndarray, n_neighbors: int = 30
) -> tuple[np.ndarray, float]:
    """Area-weighted centroid ``[3]`` and total area of a mesh or point cloud (whose areas use
    ``n_neighbors``, see :func:`point_cloud_areas`)."""
    if len(faces) == 0:
        w = point_cloud_areas(verts, n_neighbors)
        return (w[:, None] * verts).sum(0) / w.sum(), float(w.sum())
    fa = face_areas(verts, faces)
    total = float(fa.sum())
    centers = verts[faces].mean(axis=1)  # [F, 3]
    with np.errstate(invalid="ignore", divide="ignore"):  # zero area: the caller decides
        return (fa[:, None] * centers).sum(0) / total, total


def normalize(
    verts: np.ndarray, faces: np.ndarray, n_neighbors: int = 30
) -> tuple[np.ndarray, float, np.ndarray]:
    """Center at the area-weighted centroid and scale to unit total area.

    Args:
        verts: ``[V, 3]``.
        faces: ``[F, 3]`` (empty for a point cloud).
        n_neighbors: point clouds: neighbourhood size of the per-point areas; use the one of
            the cloud's Laplacian so that its mass sums to 1.

    Returns:
        ``(verts [V, 3], original_area, original_centroid [3])``; the normalized vertices are
        ``(verts - centroid) / sqrt(original_area)``.

    Raises:
        ShapeError: the area is zero or not finite.
    """
    verts = np.asarray(verts, dtype=np.float64)
    center, area = centroid_and_area(verts, faces, n_neighbors)
    if not np.isfinite(area) or area <= 0:
        raise ShapeError(
            f"cannot normalize a shape of area {area}; its faces (or points) span no surface"
        )
    return (verts - center) / np.sqrt(area), area, center
