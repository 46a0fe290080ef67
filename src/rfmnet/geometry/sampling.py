"""Point clouds sampled on a mesh surface (uniform with respect to area)."""

from __future__ import annotations

import numpy as np


def sample_surface(
    verts: np.ndarray, faces: np.ndarray, n_points: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n_points`` independent points, uniform with respect to area on a triangle mesh.

    Args:
        verts: ``[V, 3]``.
        faces: ``[F, 3]`` with positive total area.
        n_points: number of points.
        rng: random generator (the points depend on it alone).

    Returns:
        ``(points [n, 3], face [n] int64, bary [n, 3])``: each point, the face it lies on and
        its barycentric coordinates there (``points = sum_c bary[:, c] * verts[faces[face, c]]``).
    """
    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    if not areas.sum() > 0:
        raise ValueError("cannot sample a surface of zero area")
    face = rng.choice(len(faces), size=n_points, p=areas / areas.sum())
    u, w = rng.uniform(size=(2, n_points))
    su = np.sqrt(u)  # uniform barycentric sampling
    bary = np.stack([1 - su, su * (1 - w), su * w], axis=1)
    # summed in this order, the generator's clouds stay byte-identical to its earlier versions
    points = (bary[:, :1] * a[face] + bary[:, 1:2] * b[face]) + bary[:, 2:] * c[face]
    return points, face.astype(np.int64), bary
