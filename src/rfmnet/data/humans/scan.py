"""Scan-like point clouds of a posed body and their exact ground truth on the subject's full
("null") shape in another pose.

Pure functions of numpy arrays (no torch), run in worker processes
(:mod:`rfmnet.data.humans.scanset` drives them). A scan is made from the posed template
(``verts [V, 3]``, ``faces [F, 3]``, the topology every pose and subject shares) in three steps,
each from its own random generator (:class:`~rfmnet.data.humans.config.ScanConfig`):

1. missing patches (:func:`draw_patches`): geodesic discs cut out exactly, the partial
   benchmark's holes (:func:`rfmnet.data.humans.partial.draw_holes`); a :class:`Piece` is left,
   whose faces remember the template face they lie in;
2. sampling (:func:`sample_scan`): points uniform with respect to area on the piece, each with
   its template face and barycentric coordinates there (a body point);
3. noise (:func:`add_noise`): an isotropic Gaussian displacement of every point.

The ground truth of a point (:func:`scan_ground_truth`) is the null shape's vertex nearest to its
body point on the null pose's posed template: exact up to that nearest-vertex rounding, as the
full shapes' ``.vts`` are. The noise moves the measured position, not the body point.
"""

from __future__ import annotations

import numpy as np

from rfmnet.data.humans import partial as PT
from rfmnet.data.humans.config import ScanConfig
from rfmnet.data.humans.remesh import nearest_vertices
from rfmnet.errors import ShapeError
from rfmnet.geometry.sampling import sample_surface


def draw_patches(
    verts: np.ndarray, faces: np.ndarray, rng: np.random.Generator, config: ScanConfig
) -> tuple[PT.Piece, dict] | None:
    """The posed template with ``min_holes`` to ``max_holes`` geodesic discs removed (none with
    ``max_holes=0``).

    Returns:
        ``(piece, info)`` (``info``: centers, radii, the area fraction kept), or ``None`` when the
        draw is rejected (see :func:`~rfmnet.data.humans.partial.draw_holes`): draw again.
    """
    return PT.draw_holes(verts, faces, rng, config)


def draw_patches_until_accepted(
    verts: np.ndarray,
    faces: np.ndarray,
    rng: np.random.Generator,
    config: ScanConfig,
    what: str,
    fix: str,
) -> tuple[PT.Piece, dict, int]:
    """The first accepted draw of :func:`draw_patches` in ``config.max_draws``: ``(piece,
    info, number of draws)``.

    Raises:
        ShapeError: no draw accepted; the message names ``what`` and suggests ``fix``.
    """
    for n in range(1, config.max_draws + 1):
        out = draw_patches(verts, faces, rng, config)
        if out is not None:
            return out[0], out[1], n
    raise ShapeError(
        f"{what}: no draw of the missing patches accepted in {config.max_draws}; {fix}"
    )


def scan_point_count(config: ScanConfig, target_vertices: int, kept_fraction: float) -> int:
    """Points of a scan: the density of ``config.points`` (default ``target_vertices``) points on
    the whole body, on the ``kept_fraction`` of its area that the scan keeps."""
    total = target_vertices if config.points is None else config.points
    return max(1, round(total * kept_fraction))


def sample_scan(
    piece: PT.Piece,
    template_verts: np.ndarray,
    template_faces: np.ndarray,
    n_points: int,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n_points`` points uniform with respect to area on ``piece``, as body points.

    Args:
        piece: a part of the posed template ``template_verts`` (its ``parent``: template faces).
        template_verts: ``[V, 3]`` the posed template.
        template_faces: ``[F, 3]``.
        n_points: number of points.
        rng: the sampling's random generator.

    Returns:
        ``(points [n, 3], face [n], bary [n, 3])``: the points (on the piece, in the posed
        frame), the template face each lies in and its barycentric coordinates there.
    """
    points, face, _ = sample_surface(piece.verts, piece.faces, n_points, rng)
    parent = piece.parent[face]  # a piece triangle lies in the plane of its template face
    bary = PT.barycentric(template_verts[template_faces[parent]], points)
    return points, parent, bary


def bbox_diagonal(verts: np.ndarray) -> float:
    """Length of the diagonal of the axis-aligned bounding box of ``verts [V, 3]``."""
    return float(np.linalg.norm(verts.max(axis=0) - verts.min(axis=0)))


def add_noise(points: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    """``points [n, 3]`` each moved by an isotropic Gaussian of standard deviation ``sigma`` per
    axis (``sigma=0``: unchanged, and ``rng`` is not used)."""
    if sigma == 0:
        return np.array(points, dtype=np.float64)
    return points + rng.normal(scale=sigma, size=points.shape)


def scan_ground_truth(
    face: np.ndarray,
    bary: np.ndarray,
    template_faces: np.ndarray,
    null_template_verts: np.ndarray,
    null_verts: np.ndarray,
) -> np.ndarray:
    """The null shape's vertex at each body point.

    Args:
        face: ``[n]`` template faces of the scan's sample points.
        bary: ``[n, 3]`` their barycentric coordinates.
        template_faces: ``[F, 3]`` the template's triangles.
        null_template_verts: ``[V, 3]`` posed template of the null pose (same subject).
        null_verts: ``[N, 3]`` the null shape's vertices (frame of ``null_template_verts``).

    Returns:
        ``[n]`` 0-based vertex indices into ``null_verts``.
    """
    on_null = PT.transfer(face, bary, template_faces, null_template_verts)  # [n, 3]
    return nearest_vertices(on_null, null_verts)
