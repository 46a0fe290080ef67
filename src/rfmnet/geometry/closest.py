"""Closest points on a triangle mesh: the face and barycentric coordinates of the nearest surface
point to each query point (exact, KD-tree accelerated; no ``rtree`` needed).

Used to transfer points between two poses of one topology: a point's face and barycentric
coordinates on one pose name the same body point on every other pose.
"""

from __future__ import annotations

import numpy as np


def closest_points(
    verts: np.ndarray, faces: np.ndarray, points: np.ndarray, k: int = 16
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The nearest point of the surface ``(verts, faces)`` to every query point.

    Exact: the ``k`` faces with the nearest centroids give an upper bound ``d`` on each point's
    distance; a face closer than ``d`` has its centroid within ``d + R`` (``R``: the largest
    centroid-to-corner distance of the mesh), and every such face is tried for the points whose
    ``k`` candidates do not already cover that ball.

    Args:
        verts: ``[V, 3]`` mesh vertices.
        faces: ``[F, 3]`` triangles (no degenerate ones).
        points: ``[P, 3]`` query points.
        k: faces tried first per point.

    Returns:
        ``(face [P] int64, bary [P, 3], dist [P])``: the face holding the nearest surface point,
        its barycentric coordinates there (``sum_c bary[:, c] * verts[faces[face, c]]`` is the
        point) and the distance to it.
    """
    from scipy.spatial import cKDTree

    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    points = np.asarray(points, dtype=np.float64)
    tri = verts[faces]  # [F, 3, 3]
    centers = tri.mean(axis=1)  # [F, 3]
    reach = float(np.linalg.norm(tri - centers[:, None], axis=2).max())
    tree = cKDTree(centers)
    k = min(k, len(faces))
    cdist, cand = tree.query(points, k=k)
    cdist, cand = cdist.reshape(len(points), k), cand.reshape(len(points), k)  # [P, k]
    bary, dist = _closest_on_triangles(tri[cand], points[:, None, :])  # [P, k, 3], [P, k]
    best = np.argmin(dist, axis=1)
    rows = np.arange(len(points))
    face, out_bary, out_dist = cand[rows, best], bary[rows, best], dist[rows, best]
    # points whose k candidates may miss a closer face: every face within d + R, all at once
    todo = np.nonzero(cdist[:, -1] < out_dist + reach)[0] if k < len(faces) else rows[:0]
    if len(todo):
        near = tree.query_ball_point(points[todo], out_dist[todo] + reach)
        counts = np.array([len(n) for n in near])
        owner = np.repeat(todo, counts)  # [N] query point of each (point, face) pair
        cand_f = np.concatenate([np.asarray(n, dtype=np.int64) for n in near])
        b, d = _closest_on_triangles(tri[cand_f], points[owner])
        order = np.lexsort((d, owner))  # per point, nearest first
        first = order[np.r_[0, np.nonzero(np.diff(owner[order]))[0] + 1]]
        better = d[first] < out_dist[owner[first]]
        i, j = owner[first][better], first[better]
        face[i], out_bary[i], out_dist[i] = cand_f[j], b[j], d[j]
    return face.astype(np.int64), out_bary, out_dist


def _closest_on_triangles(tri: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Barycentric coordinates ``[..., 3]`` of the nearest point of each triangle
    ``tri [..., 3, 3]`` to ``p [..., 3]`` (broadcast), and the distance ``[...]`` (the Voronoi
    regions of Ericson, *Real-Time Collision Detection*, 5.1.5, tested in his order)."""
    a, b, c = tri[..., 0, :], tri[..., 1, :], tri[..., 2, :]
    a, b, c, p = np.broadcast_arrays(a, b, c, p)
    ab, ac = b - a, c - a
    d1, d2 = _dot(ab, p - a), _dot(ac, p - a)
    d3, d4 = _dot(ab, p - b), _dot(ac, p - b)
    d5, d6 = _dot(ab, p - c), _dot(ac, p - c)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        v_in, w_in = vb / (va + vb + vc), vc / (va + vb + vc)
    zero, one = np.zeros_like(d1), np.ones_like(d1)
    regions = [  # (condition, v, w): the point is a + v ab + w ac
        ((d1 <= 0) & (d2 <= 0), zero, zero),  # vertex a
        ((d3 >= 0) & (d4 <= d3), one, zero),  # vertex b
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), t_ab, zero),  # edge ab
        ((d6 >= 0) & (d5 <= d6), zero, one),  # vertex c
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), zero, t_ac),  # edge ac
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), 1.0 - t_bc, t_bc),  # edge bc
    ]
    v, w = v_in, w_in  # inside the face, unless a region above holds
    for cond, vv, ww in reversed(regions):  # the first region that holds wins
        v, w = np.where(cond, vv, v), np.where(cond, ww, w)
    bary = np.stack([1.0 - v - w, v, w], axis=-1)
    q = bary[..., 0:1] * a + bary[..., 1:2] * b + bary[..., 2:3] * c
    return bary, np.linalg.norm(p - q, axis=-1)


def _dot(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", x, y)
