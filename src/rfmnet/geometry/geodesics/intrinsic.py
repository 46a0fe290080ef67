"""Intrinsic triangulations: connectivity plus edge lengths, no vertex positions.

The heat method (:mod:`rfmnet.geometry.geodesics.heat`) needs only the lengths of a
triangulation's edges, so it runs unchanged on an *intrinsic* triangulation whose edges are
geodesic segments of the surface rather than straight chords between input vertices. Three
constructions make the robust variant of the method (Sharp & Crane 2020, "A Laplacian for
Nonmanifold Triangle Meshes"; the same steps potpourri3d / geometry-central take):

* :func:`mollify` adds one small length ``delta`` to every edge so that every triangle satisfies
  the triangle inequality with a margin (``1e-5`` of the mean edge length).
* :func:`tufted_cover` doubles every face (a front and a back side) and glues the sides around
  every edge in a cycle, which turns any triangle soup (non-manifold, inconsistently oriented,
  with boundary) into a closed oriented manifold over the same vertices.
* :func:`flip_to_delaunay` flips edges until every edge is intrinsically Delaunay (the sum of the
  cotangents of its two opposite angles is non-negative); then every cotan weight is
  non-negative and the Laplacian is an M-matrix. Boundary edges never flip.

Data layout (:class:`Triangulation`): ``F`` faces with corner vertices ``faces [F, 3]``; the
halfedge ``h = 3 f + c`` goes from ``faces[f, c]`` to ``faces[f, (c + 1) % 3]``; ``twin[h]`` is
the opposite halfedge (``-1`` on the boundary) and ``length[h]`` its edge's length (equal on both
halfedges of an edge). Intrinsic triangulations may have several edges between two vertices, so
adjacency is never looked up by vertex pairs after construction.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass

import numpy as np

from rfmnet.errors import ShapeError
from rfmnet.geometry.topology import undirected_edge_keys

DELAUNAY_EPS = 1e-6  # an edge flips when its cotan weight is below -DELAUNAY_EPS
MOLLIFY_FACTOR = 1e-5  # mollification margin, relative to the mean edge length


@dataclass
class Triangulation:
    """Connectivity and edge lengths of a triangle mesh (see the module docstring).

    Attributes:
        n_verts: number of vertices ``V``.
        faces: ``[F, 3]`` int64 corner vertices.
        twin: ``[3F]`` int64 opposite halfedge, ``-1`` on the boundary.
        length: ``[3F]`` float64 edge length of each halfedge.
        sheets: how many identical copies of this triangulation the operators stand for: 2 for
            one sheet of the tufted cover of a closed oriented manifold (the cover is two
            disjoint copies of it; one is kept, and the solver scales what does not cancel).
    """

    n_verts: int
    faces: np.ndarray
    twin: np.ndarray
    length: np.ndarray
    sheets: int = 1

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    def edge_mask(self) -> np.ndarray:
        """``[3F]`` True for one halfedge of every edge (the larger-indexed twin is skipped)."""
        h = np.arange(3 * self.n_faces)
        return (self.twin < 0) | (self.twin > h)

    def mean_edge_length(self) -> float:
        """Mean length over edges (each edge once)."""
        return float(self.length[self.edge_mask()].mean())

    def corner_lengths(self) -> np.ndarray:
        """``[F, 3]``: column ``c`` is the length of the edge from corner ``c`` to ``c + 1``."""
        return self.length.reshape(-1, 3)


def _halfedge_keys(faces: np.ndarray, n_verts: int) -> tuple[np.ndarray, np.ndarray]:
    tail = faces.reshape(-1)
    tip = faces[:, [1, 2, 0]].reshape(-1)
    return tail * n_verts + tip, tip * n_verts + tail


def manifold_twins(faces: np.ndarray, n_verts: int) -> np.ndarray | None:
    """Twins of an oriented edge-manifold mesh, or ``None`` when it is not one.

    Returns ``None`` when a directed edge appears twice (a non-manifold edge or inconsistently
    oriented neighbours) or a face is degenerate (a repeated vertex).
    """
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        return np.zeros(0, np.int64)
    if (
        (faces[:, 0] == faces[:, 1]).any()
        or (faces[:, 1] == faces[:, 2]).any()
        or (faces[:, 2] == faces[:, 0]).any()
    ):
        return None
    key, rev = _halfedge_keys(faces, n_verts)
    order = np.argsort(key, kind="stable")
    sk = key[order]
    if (sk[1:] == sk[:-1]).any():
        return None
    pos = np.searchsorted(sk, rev)
    pos = np.minimum(pos, len(sk) - 1)
    found = sk[pos] == rev
    return np.where(found, order[pos], -1).astype(np.int64)


def from_mesh(verts: np.ndarray, faces: np.ndarray) -> Triangulation:
    """The triangulation of an oriented manifold mesh with its Euclidean edge lengths.

    Args:
        verts: ``[V, 3]`` coordinates.
        faces: ``[F, 3]`` triangles.

    Raises:
        ShapeError: the mesh is not an oriented edge-manifold (use :func:`tufted_cover`).
    """
    faces = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    twin = manifold_twins(faces, len(verts))
    if twin is None:
        raise ShapeError("mesh is not an oriented edge-manifold; build its tufted cover instead")
    return Triangulation(len(verts), faces, twin, _euclidean_lengths(verts, faces))


def _euclidean_lengths(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    verts = np.asarray(verts, dtype=np.float64)
    tip = faces[:, [1, 2, 0]]
    return np.linalg.norm(verts[tip] - verts[faces], axis=-1).reshape(-1)


def tufted_cover(verts: np.ndarray, faces: np.ndarray, lengths: np.ndarray | None = None):
    """The tufted cover of any triangle soup: a closed oriented manifold over the same vertices.

    Face ``f`` of the input becomes the front side ``f`` (same corners) and the back side
    ``F + f`` (corners reversed). Around every undirected edge the ``m`` input faces that contain
    it are taken in input order and glued in a cycle, each face's "outgoing" side to the next
    face's "incoming" side; ``m = 1`` (a boundary edge) glues a face's front to its own back.
    A consistently oriented manifold mesh without boundary becomes two disjoint copies of
    itself (its front and back sheets), so nothing changes for such meshes but the cost.

    Args:
        verts: ``[V, 3]`` coordinates (for Euclidean lengths when ``lengths`` is not given).
        faces: ``[F, 3]`` triangles (repeats allowed; no face may repeat a vertex).
        lengths: optional ``[3F]`` lengths of the input halfedges (e.g. mollified).

    Returns:
        :class:`Triangulation` with ``2F`` faces and no boundary.
    """
    faces = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    n_faces = len(faces)
    n_verts = len(verts)
    if lengths is None:
        lengths = _euclidean_lengths(verts, faces)
    back = faces[:, [0, 2, 1]]  # corners (a, c, b): halfedges a->c, c->b, b->a
    all_faces = np.concatenate([faces, back])
    # back halfedge of front halfedge (f, c) -- same edge, other direction
    # front slot 0 (a->b) <-> back slot 2 (b->a); 1 (b->c) <-> 1 (c->b); 2 (c->a) <-> 0 (a->c)
    slot_map = np.array([2, 1, 0])
    front_h = np.arange(3 * n_faces)
    other = 3 * n_faces + 3 * (front_h // 3) + slot_map[front_h % 3]
    length = np.concatenate([lengths, lengths.reshape(-1, 3)[:, slot_map].reshape(-1)])
    twin = np.full(6 * n_faces, -1, np.int64)

    tail = faces.reshape(-1)
    key = undirected_edge_keys(faces, n_verts)
    order = np.argsort(key, kind="stable")  # input order within each edge
    sk = key[order]
    starts = np.flatnonzero(np.r_[True, sk[1:] != sk[:-1]])
    ends = np.r_[starts[1:], len(sk)]
    # An edge's direction is that of its first face's halfedge; its faces go around it in the
    # order first, last, ..., second (a new face is linked in right after the first one), and
    # each face's side along the edge's direction is glued to the next face's side against it.
    # (geometry-central's construction; the distances agree with potpourri3d's to 1e-14 where
    # the local triangulations agree, see the tests.)
    size = np.repeat(ends - starts, ends - starts)  # [3F] sorted: faces around the edge
    first = np.repeat(starts, ends - starts)
    rank = np.arange(len(order)) - first  # position of each face in input order
    along = np.empty(3 * n_faces, dtype=bool)
    along[order] = tail[order] == tail[order[first]]
    out_side = np.where(along, front_h, other)  # the side running along the edge's direction
    in_side = np.where(along, other, front_h)
    # cyclic position k of input rank r: k(0) = 0, k(r) = m - r; the next face has k + 1
    nxt_k = ((size - rank) % size + 1) % size
    nxt = order[first + (size - nxt_k) % size]
    a = out_side[order]
    b = in_side[nxt]
    twin[a] = b
    twin[b] = a
    return Triangulation(n_verts, all_faces, twin, length)


def mollify(tri: Triangulation, factor: float = MOLLIFY_FACTOR) -> float:
    """Add the smallest ``delta >= 0`` to every edge so each triangle has a margin (in place).

    After the call every face satisfies ``l_a + l_b - l_c >= factor * mean_edge_length``.

    Returns:
        The ``delta`` added (0 for a mesh without near-degenerate faces).
    """
    delta = _mollify_delta(tri.corner_lengths(), factor * tri.mean_edge_length())
    if delta > 0:
        tri.length += delta
    return delta


def _mollify_delta(lc: np.ndarray, eps: float) -> float:
    """Smallest ``delta >= 0`` with ``l_a + l_b - l_c + delta >= eps`` in every face ``[F, 3]``."""
    slack = np.max(lc - np.roll(lc, 1, axis=1) - np.roll(lc, 2, axis=1), axis=1)
    return max(0.0, float(np.max(slack + eps, initial=-np.inf)))


def _cot_weights(lc: np.ndarray) -> np.ndarray:
    """``[F, 3]`` half the cotangent of the angle opposite each halfedge (0 for a flat face)."""
    a2 = lc**2
    area = face_areas_from_lengths(lc)
    num = -a2 + np.roll(a2, -1, axis=1) + np.roll(a2, 1, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = num / (8.0 * area[:, None])
    return np.where(area[:, None] > 0, w, 0.0)


def face_areas_from_lengths(lc: np.ndarray) -> np.ndarray:
    """``[F]`` areas from ``[F, 3]`` edge lengths (Kahan's stable Heron formula; 0 if invalid)."""
    s = -np.sort(-lc, axis=1)  # a >= b >= c
    a, b, c = s[:, 0], s[:, 1], s[:, 2]
    prod = (a + (b + c)) * (c - (a - b)) * (c + (a - b)) * (a + (b - c))
    return 0.25 * np.sqrt(np.maximum(prod, 0.0))


# scalar twins of the two functions above, for the flip loop (numpy on one face is ~10x slower)
def _area(la: float, lb: float, lc: float) -> float:
    a, b, c = sorted((la, lb, lc), reverse=True)
    prod = (a + (b + c)) * (c - (a - b)) * (c + (a - b)) * (a + (b - c))
    return 0.25 * float(np.sqrt(max(prod, 0.0)))


def _half_cot(lh: float, ln: float, lp: float) -> float:
    area = _area(lh, ln, lp)
    if area <= 0:
        return 0.0
    return (-lh * lh + ln * ln + lp * lp) / (8.0 * area)


def flip_to_delaunay(tri: Triangulation, eps: float = DELAUNAY_EPS) -> int:
    """Flip edges until every interior edge is intrinsically Delaunay (in place).

    An edge flips when ``w = (cot a + cot b) / 2 < -eps`` for the angles ``a, b`` opposite it;
    the new edge's length comes from laying the two triangles out in the plane. All edges are
    checked at once first; a flip queues the four edges around it again.

    Returns:
        The number of flips.
    """
    twin = tri.twin
    queue, queued = _initial_flip_queue(tri, eps)
    n_flips = 0
    while queue:
        h = queue.popleft()
        queued[h] = False
        t = int(twin[h])
        if t < 0:
            continue
        if t < h:  # the edge is represented by its smaller halfedge
            h, t = t, h
        if not _flip_edge(tri, h, t, eps):
            continue
        n_flips += 1
        fa, fb = h // 3, t // 3
        for e in (3 * fa, 3 * fa + 1, 3 * fb, 3 * fb + 1):
            if not queued[e]:
                queue.append(e)
                queued[e] = True
    return n_flips


def _initial_flip_queue(tri: Triangulation, eps: float) -> tuple[collections.deque, np.ndarray]:
    """The interior edges that are not Delaunay (by their smaller halfedge), all checked at once,
    and the ``[3F]`` mask of the halfedges in that queue."""
    twin = tri.twin
    w = _cot_weights(tri.corner_lengths()).reshape(-1)
    h_all = np.arange(len(twin))
    interior = twin > h_all
    bad = interior & (w + np.where(twin >= 0, w[np.maximum(twin, 0)], 0.0) < -eps)
    queue = collections.deque(int(h) for h in np.flatnonzero(bad))
    queued = np.zeros(len(twin), dtype=bool)
    queued[list(queue)] = True
    return queue, queued


def _halfedge_cot(length: np.ndarray, h: int) -> float:
    """Half the cotangent of the angle opposite halfedge ``h``, from its face's lengths."""
    f, c = divmod(h, 3)
    b = 3 * f
    return _half_cot(length[h], length[b + (c + 1) % 3], length[b + (c + 2) % 3])


def _flip_edge(tri: Triangulation, h: int, t: int, eps: float) -> bool:
    """Flip the edge of halfedges ``h < t`` (in place) if it is not Delaunay and can flip.

    Returns:
        Whether it flipped: not for an edge inside one face, a Delaunay edge, an edge at a
        degree-2 vertex (the flip would fold) or a non-finite new length.
    """
    faces, twin, length = tri.faces, tri.twin, tri.length
    fa, fb = h // 3, t // 3
    if fa == fb:
        return False
    if _halfedge_cot(length, h) + _halfedge_cot(length, t) >= -eps:
        return False
    ca, cb = h % 3, t % 3
    h1, h2 = 3 * fa + (ca + 1) % 3, 3 * fa + (ca + 2) % 3  # j->k, k->i
    t1, t2 = 3 * fb + (cb + 1) % 3, 3 * fb + (cb + 2) % 3  # i->l, l->j
    if twin[h2] == t1 or twin[h1] == t2:  # a degree-2 vertex: the flip would fold
        return False
    i, j = int(faces[fa, ca]), int(faces[fa, (ca + 1) % 3])
    k, l_ = int(faces[fa, (ca + 2) % 3]), int(faces[fb, (cb + 2) % 3])
    new_len = _flipped_length(length[h], length[h1], length[h2], length[t1], length[t2])
    if not np.isfinite(new_len):
        return False
    # new faces: A' = (k, i, l), B' = (l, j, k)
    moved = {h2: 3 * fa + 0, t1: 3 * fa + 1, t2: 3 * fb + 0, h1: 3 * fb + 1}
    old_twin = {old: int(twin[old]) for old in moved}
    old_len = {old: float(length[old]) for old in moved}
    faces[fa] = (k, i, l_)
    faces[fb] = (l_, j, k)
    for old, new in moved.items():
        ot = old_twin[old]
        ot = moved.get(ot, ot)
        twin[new] = ot
        if ot >= 0:
            twin[ot] = new
        length[new] = old_len[old]
    na, nb = 3 * fa + 2, 3 * fb + 2  # l->k and k->l
    twin[na], twin[nb] = nb, na
    length[na] = length[nb] = new_len
    return True


def _flipped_length(l_ij: float, l_jk: float, l_ki: float, l_il: float, l_lj: float) -> float:
    """Length of the new edge ``k-l`` when the edge ``i-j`` of triangles ``(i, j, k)`` and
    ``(j, i, l)`` flips, from laying them out in the plane (possibly not finite)."""
    # lay out i = (0, 0), j = (l_ij, 0), k above, l below the edge
    xk = (l_ij**2 + l_ki**2 - l_jk**2) / (2 * l_ij)
    yk = np.sqrt(max(l_ki**2 - xk**2, 0.0))
    xl = (l_ij**2 + l_il**2 - l_lj**2) / (2 * l_ij)
    yl = -np.sqrt(max(l_il**2 - xl**2, 0.0))
    return float(np.hypot(xk - xl, yk - yl))


def robust_mesh(verts: np.ndarray, faces: np.ndarray) -> Triangulation:
    """The intrinsic Delaunay triangulation the robust heat method runs on (meshes).

    The mesh is replaced by its tufted cover, then mollified and flipped. For a closed oriented
    manifold mesh the cover is two disjoint copies of the mesh, which flip alike: one copy is
    kept (``sheets=2``), half the work for the same result.
    """
    faces = np.ascontiguousarray(faces, dtype=np.int64).reshape(-1, 3)
    twin = manifold_twins(faces, len(verts))
    if twin is None or (twin < 0).any():
        tri = tufted_cover(verts, faces)
    else:
        tri = Triangulation(len(verts), faces.copy(), twin, _euclidean_lengths(verts, faces), 2)
    mollify(tri)
    flip_to_delaunay(tri)
    return tri


def cloud_triangulation(points: np.ndarray, local_faces: np.ndarray) -> Triangulation:
    """The intrinsic Delaunay tufted cover of a point cloud's local triangulations.

    ``local_faces`` is the union of every point's local triangulation (potpourri3d's
    ``PointCloudLocalTriangulation``): a non-manifold soup, mollified on its own edges, then
    covered and flipped (the construction of Sharp & Crane 2020, Sec. 5).
    """
    faces = np.ascontiguousarray(local_faces, dtype=np.int64).reshape(-1, 3)
    length = _euclidean_lengths(points, faces)
    # mean over the soup's distinct edges, as a mesh built from the soup counts them
    _, first = np.unique(undirected_edge_keys(faces, len(points)), return_index=True)
    delta = _mollify_delta(length.reshape(-1, 3), MOLLIFY_FACTOR * float(length[first].mean()))
    tri = tufted_cover(points, faces, length + delta)
    flip_to_delaunay(tri)
    return tri
