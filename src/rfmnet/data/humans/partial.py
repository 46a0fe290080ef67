"""Partial shapes of a posed body (SHREC'16 cuts and holes) and their exact ground truth on the
subject's full ("null") shape in another pose.

Pure functions of numpy arrays (no torch), run in worker processes
(:mod:`rfmnet.data.humans.partialset` drives them):

1. A draw cuts the posed template (``verts [V, 3]``, ``faces [F, 3]``, the topology every pose
   and subject shares) along the zero level of a per-vertex field, splitting the crossed
   triangles exactly (:func:`cut_by_field`), and keeps the largest connected part: a
   :class:`Piece`, whose faces remember the template face they lie in. Cuts: the field is the
   signed distance to random planes (:func:`draw_cut`); holes: the edge-graph geodesic distance
   to random centers minus each disc's radius (:func:`draw_holes`).
2. The piece is remeshed (:func:`rfmnet.data.humans.remesh.isotropic_remesh`), so the partial
   shape has the density of the full ones and a clean boundary, and shares no vertex with them.
3. Ground truth (:func:`ground_truth`): each partial vertex's closest point on the piece, as a
   template face and barycentric coordinates (:func:`body_points`), is the same body point on
   the null pose's posed template (:func:`transfer`); the null shape's vertex nearest to it is
   the partial vertex's ground truth, as the full shapes' ``.vts`` take the vertex nearest to
   each template vertex.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rfmnet.data.humans.config import PartialConfig, ScanConfig
from rfmnet.data.humans.remesh import connected_components, nearest_vertices
from rfmnet.geometry.closest import closest_points

#: Holes: centers at least this multiple of the two radii apart (distinct holes).
_HOLE_SPACING = 1.25
#: Holes: a draw may detach at most this area fraction besides its discs (else drawn again).
_MAX_DETACHED = 0.01


@dataclass
class Piece:
    """A part of a posed template mesh, its crossed triangles split at the cut.

    Attributes:
        verts: ``[V', 3]`` the template's vertices it keeps, then the points on cut edges.
        faces: ``[F', 3]`` triangles (orientation of the template's).
        parent: ``[F']`` the template face each triangle lies in.
    """

    verts: np.ndarray
    faces: np.ndarray
    parent: np.ndarray

    @property
    def face_areas(self) -> np.ndarray:
        """``[F']`` triangle areas."""
        return face_areas(self.verts, self.faces)

    @property
    def area(self) -> float:
        return float(self.face_areas.sum())


def face_areas(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """``[F]`` areas of the triangles ``faces [F, 3]`` of ``verts [V, 3]``."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)


def cut_by_field(
    verts: np.ndarray, faces: np.ndarray, field: np.ndarray, parent: np.ndarray | None = None
) -> Piece:
    """The part of a mesh where a piecewise-linear vertex field is ``>= 0``.

    Faces with three kept vertices stay; a face with one or two kept vertices is split along the
    zero level of the field (linear along each edge) into one or two triangles; the others go.

    Args:
        verts: ``[V, 3]``.
        faces: ``[F, 3]``.
        field: ``[V]`` the field (a value of exactly 0 counts as kept and is nudged off zero,
            so that no new point falls on a vertex).
        parent: ``[F]`` template face of each face (default: ``arange(F)``, the mesh is the
            template).

    Returns:
        The kept part (unreferenced vertices dropped).
    """
    verts = np.asarray(verts, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    parent = np.arange(len(faces)) if parent is None else np.asarray(parent, dtype=np.int64)
    field = np.asarray(field, dtype=np.float64).copy()
    scale = max(float(np.abs(field).max()), 1e-300)
    field[field == 0] = 1e-12 * scale
    inside = field[faces] >= 0  # [F, 3]
    n_in = inside.sum(axis=1)
    # rotate the split faces so that the odd vertex comes first (orientation is kept)
    one, two = np.nonzero(n_in == 1)[0], np.nonzero(n_in == 2)[0]
    odd1 = np.argmax(inside[one], axis=1)  # the kept vertex
    odd2 = np.argmin(inside[two], axis=1)  # the removed vertex
    t1 = _rotated(faces[one], odd1)  # [n1, 3]: a kept, b and c removed
    t2 = _rotated(faces[two], odd2)  # [n2, 3]: a removed, b and c kept
    edges = np.concatenate([t1[:, [0, 1]], t1[:, [0, 2]], t2[:, [0, 1]], t2[:, [0, 2]]])
    key = np.sort(edges, axis=1)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    lo, hi = uniq[:, 0], uniq[:, 1]
    t = field[lo] / (field[lo] - field[hi])  # [E] the zero crossing, lo -> hi
    new = verts[lo] + t[:, None] * (verts[hi] - verts[lo])  # [E, 3]
    e = len(verts) + inv  # vertex index of each requested edge point
    n1, n2 = len(one), len(two)
    e1_ab, e1_ac = e[:n1], e[n1 : 2 * n1]
    e2_ab, e2_ac = e[2 * n1 : 2 * n1 + n2], e[2 * n1 + n2 :]
    new_faces = np.concatenate(
        [
            faces[n_in == 3],
            np.stack([t1[:, 0], e1_ab, e1_ac], axis=1),
            np.stack([e2_ab, t2[:, 1], t2[:, 2]], axis=1),
            np.stack([e2_ab, t2[:, 2], e2_ac], axis=1),
        ]
    )
    new_parent = np.concatenate([parent[n_in == 3], parent[one], parent[two], parent[two]])
    return _compact(np.concatenate([verts, new]), new_faces, new_parent)


def _rotated(tris: np.ndarray, first: np.ndarray) -> np.ndarray:
    """Each row of ``tris [n, 3]`` cyclically rotated so that column ``first[i]`` comes first."""
    cols = (first[:, None] + np.arange(3)[None]) % 3
    return np.take_along_axis(tris, cols, axis=1)


def _compact(verts: np.ndarray, faces: np.ndarray, parent: np.ndarray) -> Piece:
    used = np.unique(faces)
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return Piece(verts[used], remap[faces], parent)


def largest_piece(piece: Piece) -> Piece:
    """The connected part of ``piece`` with the largest area."""
    if len(piece.faces) == 0:
        return piece
    labels = connected_components(len(piece.verts), piece.faces)[piece.faces[:, 0]]  # [F']
    keep = labels == np.argmax(np.bincount(labels, weights=piece.face_areas))
    return _compact(piece.verts, piece.faces[keep], piece.parent[keep])


def draw_cut(
    verts: np.ndarray, faces: np.ndarray, rng: np.random.Generator, config: PartialConfig
) -> tuple[Piece, dict] | None:
    """One random cut of a posed template: 1 to ``max_planes`` planes of random direction, each
    placed so that its kept side holds its share of the target area fraction (drawn uniformly in
    ``[min_fraction, max_fraction]``), the largest connected part kept after each.

    Returns:
        ``(piece, info)`` (``info``: the planes and the area fraction kept), or ``None`` when the
        part kept is outside ``[min_fraction, max_fraction]`` (a plane through a limb may leave
        less than its share): draw again.
    """
    total = float(face_areas(verts, faces).sum())
    n_planes = int(rng.integers(1, config.max_planes + 1))
    target = rng.uniform(config.min_fraction, config.max_fraction)
    keep = target ** (1.0 / n_planes)  # per plane, of what the planes before it left
    piece = Piece(np.asarray(verts, np.float64), np.asarray(faces, np.int64), np.arange(len(faces)))
    planes = []
    for _ in range(n_planes):
        normal = rng.normal(size=3)
        normal /= np.linalg.norm(normal)
        height = piece.verts[piece.faces].mean(axis=1) @ normal  # [F'] face centers
        areas = piece.face_areas
        order = np.argsort(height)
        cum = np.cumsum(areas[order]) / areas.sum()
        offset = float(height[order][min(np.searchsorted(cum, 1.0 - keep), len(order) - 1)])
        piece = largest_piece(
            cut_by_field(piece.verts, piece.faces, piece.verts @ normal - offset, piece.parent)
        )
        planes.append({"normal": [round(float(x), 9) for x in normal], "offset": round(offset, 9)})
    fraction = piece.area / total
    if not config.min_fraction <= fraction <= config.max_fraction:
        return None
    return piece, {"planes": planes, "area_fraction": round(fraction, 6)}


def draw_holes(
    verts: np.ndarray,
    faces: np.ndarray,
    rng: np.random.Generator,
    config: PartialConfig | ScanConfig,
) -> tuple[Piece, dict] | None:
    """Random holes in a posed template: ``min_holes`` to ``max_holes`` discs of the edge-graph
    geodesic distance around area-uniform random centers, each of an area fraction drawn in
    ``[min_hole_area, max_hole_area]`` (its radius is that quantile of the vertex areas sorted
    by distance), centers at least 1.25 times the sum of two radii apart.

    Returns:
        ``(piece, info)`` (``info``: centers, radii, the area fraction kept), or ``None`` when the
        discs do not fit apart or removing them detaches more than 1 % of the area besides them
        (a disc around a wrist): draw again.
    """
    from scipy.sparse.csgraph import dijkstra

    verts = np.asarray(verts, np.float64)
    faces = np.asarray(faces, np.int64)
    areas = face_areas(verts, faces)
    total = float(areas.sum())
    vertex_area = np.bincount(faces.reshape(-1), np.repeat(areas / 3.0, 3), len(verts))  # [V]
    graph = _edge_graph(verts, faces)
    n_holes = int(rng.integers(config.min_holes, config.max_holes + 1))
    centers: list[int] = []
    radii: list[float] = []
    dists: list[np.ndarray] = []
    for _ in range(20 * n_holes):
        if len(centers) == n_holes:
            break
        center = int(rng.choice(len(verts), p=vertex_area / total))
        share = rng.uniform(config.min_hole_area, config.max_hole_area)
        d = dijkstra(graph, indices=center)  # [V]
        order = np.argsort(d, kind="stable")
        j = int(np.searchsorted(np.cumsum(vertex_area[order]) / total, share))
        j = min(j, len(order) - 2)
        radius = 0.5 * float(d[order[j]] + d[order[j + 1]])  # between two vertices: no zero
        if any(d[c] < _HOLE_SPACING * (radius + r) for c, r in zip(centers, radii, strict=True)):
            continue
        centers.append(center)
        radii.append(radius)
        dists.append(d)
    if len(centers) < n_holes:
        return None
    if n_holes == 0:  # (the scans' ``min_holes=0``) the whole surface
        whole = Piece(verts, faces, np.arange(len(faces)))
        return whole, {"centers": [], "radii": [], "area_fraction": 1.0}
    field = np.min([d - r for d, r in zip(dists, radii, strict=True)], axis=0)  # [V]
    cut = cut_by_field(verts, faces, field)
    piece = largest_piece(cut)
    if cut.area - piece.area > _MAX_DETACHED * total:
        return None
    info = {
        "centers": centers,
        "radii": [round(r, 9) for r in radii],
        "area_fraction": round(piece.area / total, 6),
    }
    return piece, info


def _edge_graph(verts: np.ndarray, faces: np.ndarray):
    """Sparse symmetric ``[V, V]`` matrix of the mesh's edge lengths."""
    from scipy.sparse import coo_matrix

    e = np.unique(np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0)
    w = np.linalg.norm(verts[e[:, 0]] - verts[e[:, 1]], axis=1)
    n = len(verts)
    i, j = np.concatenate([e[:, 0], e[:, 1]]), np.concatenate([e[:, 1], e[:, 0]])
    return coo_matrix((np.concatenate([w, w]), (i, j)), shape=(n, n)).tocsr()


def body_points(
    points: np.ndarray, piece: Piece, template_verts: np.ndarray, template_faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The body point of each query point: its closest point on ``piece``, as a template face
    and barycentric coordinates in it.

    Args:
        points: ``[P, 3]`` (e.g. the vertices of the piece's remeshing).
        piece: a part of the posed template ``template_verts``.
        template_verts: ``[V, 3]`` the posed template the piece was cut from.
        template_faces: ``[F, 3]``.

    Returns:
        ``(face [P], bary [P, 3])``: template faces and barycentric coordinates.
    """
    face, bary, _ = closest_points(piece.verts, piece.faces, points)
    on_piece = np.einsum("pc,pcd->pd", bary, piece.verts[piece.faces[face]])  # [P, 3]
    parent = piece.parent[face]
    return parent, barycentric(template_verts[template_faces[parent]], on_piece)


def barycentric(tri: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Barycentric coordinates ``[P, 3]`` of points ``p [P, 3]`` in (the planes of) triangles
    ``tri [P, 3, 3]``."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    v0, v1, v2 = b - a, c - a, p - a
    d00, d01, d11 = (v0 * v0).sum(1), (v0 * v1).sum(1), (v1 * v1).sum(1)
    d20, d21 = (v2 * v0).sum(1), (v2 * v1).sum(1)
    denom = d00 * d11 - d01 * d01
    v = (d11 * d20 - d01 * d21) / denom
    w = (d00 * d21 - d01 * d20) / denom
    return np.stack([1.0 - v - w, v, w], axis=1)


def transfer(
    face: np.ndarray, bary: np.ndarray, template_faces: np.ndarray, other_verts: np.ndarray
) -> np.ndarray:
    """Positions ``[P, 3]`` of body points (``face [P]``, ``bary [P, 3]``) on another posed
    template ``other_verts [V, 3]`` of the same topology."""
    return np.einsum("pc,pcd->pd", bary, other_verts[template_faces[face]])


def ground_truth(
    points: np.ndarray,
    piece: Piece,
    template_verts: np.ndarray,
    template_faces: np.ndarray,
    null_template_verts: np.ndarray,
    null_verts: np.ndarray,
) -> np.ndarray:
    """The null shape's vertex at the body point of each partial vertex.

    Args:
        points: ``[P, 3]`` the partial shape's vertices (in the frame of ``template_verts``).
        piece: the part of the posed template the partial shape was remeshed from.
        template_verts: ``[V, 3]`` posed template of the partial shape's pose.
        template_faces: ``[F, 3]`` the template's triangles.
        null_template_verts: ``[V, 3]`` posed template of the null pose (same subject).
        null_verts: ``[N, 3]`` the null shape's vertices (frame of ``null_template_verts``).

    Returns:
        ``[P]`` 0-based vertex indices into ``null_verts``.
    """
    face, bary = body_points(points, piece, template_verts, template_faces)
    return nearest_vertices(transfer(face, bary, template_faces, null_template_verts), null_verts)


def partial_problems(verts: np.ndarray, faces: np.ndarray) -> list[str]:
    """Reasons why a partial mesh is not one connected, edge-manifold, consistently oriented
    surface with a boundary; empty when it is fine.

    Args:
        verts: ``[V, 3]``.
        faces: ``[F, 3]``.
    """
    import trimesh

    if len(faces) == 0:
        return ["no faces"]
    problems = []
    _, counts = np.unique(
        np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1), axis=0, return_counts=True
    )
    if np.any(counts > 2):
        problems.append(f"{int(np.sum(counts > 2))} non-manifold edges")
    if not np.any(counts == 1):
        problems.append("no boundary")
    mesh = trimesh.Trimesh(verts, faces, process=False)
    if not mesh.is_winding_consistent:
        problems.append("inconsistent face orientation")
    n_comp = len(np.unique(connected_components(len(verts), faces)))
    if n_comp != 1:
        problems.append(f"{n_comp} connected components")
    if len(np.unique(faces)) != len(verts):
        problems.append("unreferenced vertices")
    if np.any(face_areas(verts, faces) <= 0):
        problems.append("degenerate faces")
    return problems


def boundary_loops(faces: np.ndarray) -> int:
    """Number of boundary loops of a mesh (``faces [F, 3]``; edge-manifold)."""
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    uniq, counts = np.unique(edges, axis=0, return_counts=True)
    border = uniq[counts == 1]
    if len(border) == 0:
        return 0
    nodes = np.unique(border)
    labels = connected_components(int(nodes.max()) + 1, np.c_[border, border[:, :1]])
    return len(np.unique(labels[nodes]))
