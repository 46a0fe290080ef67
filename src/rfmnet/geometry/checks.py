"""Validation and documented repairs of input shapes, before any operator is built.

What is checked, and what happens (the repair is logged as a warning and recorded in
``CleanShape.notes``):

- NaN / Inf coordinates: error (there is no honest repair; fix or drop the file).
- a bounding box of diagonal outside ``[1e-30, 1e30]`` (all points at one place, or units so
  extreme that areas under/overflow float64): error.
- point clouds whose points all lie on one line: error (they span no surface).
- face indices out of range: error.
- faces that repeat a vertex, zero-area faces, duplicate faces: removed.
- coincident vertices (same position up to ``1e-9`` of the bounding-box diagonal): in a point
  cloud, merged into the first occurrence. In a mesh, merged only where that is a repair: a group
  of coincident vertices that all lie on the mesh's boundary (an open seam, as in a triangle
  soup), or of which faces use at most one, is merged into its first vertex, unless that would
  make the mesh non-manifold.
  Coincident vertices that are distinct in the connectivity of a closed, manifold mesh (FAUST_r
  has some, two edges apart) stay distinct: merging them would pinch the surface, make the mesh
  non-manifold and renumber the file's vertices. ``vertex_map`` sends every original vertex to
  its representative.
- vertices used by no face (meshes): dropped; ``vertex_map`` sends them to ``-1``, so ground-truth
  rows that point at them are skipped by the evaluation.
- faces wound against their neighbours, or a closed component wound inward: reoriented
  (consistent, outward; :func:`rfmnet.geometry.orientation.orient_faces`), so that normals and
  DiffusionNet's gradient features do not mirror the shape.
- non-manifold edges or vertices: kept; ``nonmanifold=True`` makes the Laplacian use the robust
  (tufted intrinsic Delaunay) Laplacian of Sharp & Crane 2020, which handles them.
- several connected components: ``components="error"`` (default) raises with the counts;
  ``"largest"`` keeps the component of largest area (others map to ``-1``); ``"keep"`` keeps all.
- fewer vertices than requested eigenpairs: error (checked by the eigensolver's caller).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from rfmnet.errors import ShapeError

log = logging.getLogger(__name__)

COMPONENT_POLICIES = ("error", "largest", "keep")
MIN_DIAGONAL, MAX_DIAGONAL = 1e-30, 1e30  # bounding-box diagonals that float64 areas survive


@dataclass
class CleanShape:
    """A validated shape.

    Attributes:
        verts: ``[V, 3]`` float64 vertices after repairs.
        faces: ``[F, 3]`` int64 faces (``F = 0`` for a point cloud).
        vertex_map: ``[V_in]`` int64, new index of every input vertex, ``-1`` where dropped.
        nonmanifold: the mesh has non-manifold edges or vertices.
        n_components: connected components of the repaired mesh (1 for point clouds).
        notes: human-readable list of the repairs that were made.
    """

    verts: np.ndarray
    faces: np.ndarray
    vertex_map: np.ndarray
    nonmanifold: bool = False
    n_components: int = 1
    notes: list[str] = field(default_factory=list)

    @property
    def is_cloud(self) -> bool:
        return len(self.faces) == 0


def clean_shape(
    verts: np.ndarray,
    faces: np.ndarray | None,
    *,
    name: str = "shape",
    components: str = "error",
    merge_duplicates: bool = True,
) -> CleanShape:
    """Validate a mesh or point cloud and apply the documented repairs (see module docstring).

    Args:
        verts: ``[V, 3]`` coordinates.
        faces: ``[F, 3]`` triangles, empty or ``None`` for a point cloud.
        name: used in messages.
        components: policy for several connected components: ``error`` | ``largest`` | ``keep``.
        merge_duplicates: merge coincident vertices where that is a repair (every one of a
            point cloud; a mesh's only on its open seams, see the module docstring).

    Returns:
        The repaired shape with its ``vertex_map``.

    Raises:
        ShapeError: non-finite coordinates, bad face indices, nothing left after repairs, or
            several components under ``components="error"``.
    """
    if components not in COMPONENT_POLICIES:
        raise ShapeError(
            f"components={components!r} (data.preprocess.components); use one of "
            f"{COMPONENT_POLICIES}"
        )
    verts, faces = _checked_arrays(verts, faces, name)
    notes: list[str] = []
    vertex_map = np.arange(len(verts), dtype=np.int64)

    if merge_duplicates:
        verts, faces, vertex_map = _merge_duplicates(verts, faces, vertex_map, notes)
    if len(faces):
        verts, faces, vertex_map = _repair_faces(name, verts, faces, vertex_map, notes)

    nonmanifold, n_comp = False, 1
    if len(faces) == 0:
        _check_cloud_spans_surface(name, verts)
    else:
        verts, faces, vertex_map, nonmanifold, n_comp = _mesh_topology(
            name, verts, faces, vertex_map, components, notes
        )
    for note in notes:
        log.warning("%s: %s", name, note)
    return CleanShape(verts, faces, vertex_map, nonmanifold, n_comp, notes)


def _checked_arrays(verts, faces, name: str) -> tuple[np.ndarray, np.ndarray]:
    """``(verts [V, 3] float64, faces [F, 3] int64)`` of the input; a :class:`ShapeError` for
    a wrong array shape, NaN/Inf coordinates, face indices out of range or an extreme extent."""
    verts = np.asarray(verts, dtype=np.float64)
    faces = np.zeros((0, 3), np.int64) if faces is None else np.asarray(faces, np.int64)
    faces = faces.reshape(-1, 3)
    n_in = len(verts)
    if verts.ndim != 2 or verts.shape[1] != 3 or n_in == 0:
        raise ShapeError(f"{name}: vertices must have shape [V, 3] with V > 0, got {verts.shape}")
    bad = ~np.isfinite(verts).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise ShapeError(
            f"{name}: {int(bad.sum())} vertices have NaN/Inf coordinates (first: vertex {first}, "
            f"{verts[first].tolist()}); fix the file or remove the shape from the dataset"
        )
    if len(faces) and (faces.min() < 0 or faces.max() >= n_in):
        raise ShapeError(
            f"{name}: face indices range over [{faces.min()}, {faces.max()}] with {n_in} vertices"
        )
    _check_extent(name, verts)
    return verts, faces


def _check_extent(name: str, verts: np.ndarray) -> None:
    """Raise unless the bounding-box diagonal of ``verts [V, 3]`` is within
    ``[MIN_DIAGONAL, MAX_DIAGONAL]``."""
    with np.errstate(over="ignore", invalid="ignore"):  # huge coordinates: diag = inf
        diag = float(np.linalg.norm(verts.max(0) - verts.min(0)))
    if not MIN_DIAGONAL <= diag <= MAX_DIAGONAL:
        raise ShapeError(
            f"{name}: the vertices span a bounding box of diagonal {diag:.3g}; expected a value "
            f"in [{MIN_DIAGONAL:g}, {MAX_DIAGONAL:g}] (all vertices at one point, or coordinates "
            "in extreme units): fix or rescale the shape"
        )


def _repair_faces(name: str, verts, faces, vertex_map, notes):
    """``(verts, faces, vertex_map)`` of a mesh without degenerate or duplicate faces, without
    unreferenced vertices, consistently and outward oriented; a :class:`ShapeError` if no face
    is left."""
    faces = _drop_bad_faces(verts, faces, notes)
    if len(faces) == 0:
        raise ShapeError(
            f"{name}: every face is degenerate (zero area or repeated vertex); "
            "if this is a point cloud, write it without faces"
        )
    verts, faces, vertex_map = _drop_unreferenced(verts, faces, vertex_map, notes)
    return verts, _orient(verts, faces, notes), vertex_map


def _mesh_topology(name: str, verts, faces, vertex_map, components: str, notes):
    """``(verts, faces, vertex_map, nonmanifold, n_components)`` of a repaired mesh: whether it
    is non-manifold (noted), and its connected components under the ``components`` policy."""
    nonmanifold = _is_nonmanifold(faces, len(verts))
    if nonmanifold:
        notes.append("non-manifold edges/vertices: using the robust (tufted) Laplacian")
    n_comp, labels = connected_components(_vertex_adjacency(faces, len(verts)), directed=False)
    if n_comp > 1:
        verts, faces, vertex_map, n_comp = _handle_components(
            name, verts, faces, vertex_map, labels, n_comp, components, notes
        )
    return verts, faces, vertex_map, nonmanifold, n_comp


def coincident_groups(verts: np.ndarray) -> np.ndarray:
    """``[V]`` int64 label of every vertex's position (equal labels: coincident up to ``1e-9``
    of the bounding-box diagonal), numbered by first occurrence."""
    lo = verts.min(0)
    diag = float(np.linalg.norm(verts.max(0) - lo))
    tol = 1e-9 * diag
    # relative to the box corner, so the integer keys stay below ~1e9 whatever the offset
    keys = np.round((verts - lo) / tol).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[inverse.reshape(-1)]


def has_coincident_vertices(verts: np.ndarray) -> bool:
    """Do two vertices of ``verts [V, 3]`` share a position (see :func:`coincident_groups`)?"""
    verts = np.asarray(verts, dtype=np.float64)
    if len(verts) < 2 or not np.isfinite(verts).all():
        return False
    return int(coincident_groups(verts).max()) + 1 < len(verts)


def _merge_duplicates(verts, faces, vertex_map, notes):
    """Merge coincident vertices where that is a repair: all of them in a point cloud, those on
    open seams in a mesh (:func:`_stitchable`)."""
    group = coincident_groups(verts)
    n_groups = int(group.max()) + 1
    if n_groups == len(verts):
        return verts, faces, vertex_map
    if len(faces):
        group = _stitchable(verts, faces, group)
        n_groups = int(group.max()) + 1
        if n_groups == len(verts):
            return verts, faces, vertex_map
    first = np.full(n_groups, len(verts), np.int64)
    np.minimum.at(first, group, np.arange(len(verts)))
    notes.append(f"merged {len(verts) - n_groups} duplicate vertices")
    verts = verts[first]
    faces = group[faces] if len(faces) else faces
    return verts, faces, _compose(vertex_map, group)


def _stitchable(verts, faces, group):
    """``[V]`` labels that merge only the coincident groups of a mesh that are a repair, numbered
    by first occurrence: those whose every used vertex lies on a boundary edge (an open seam),
    and those in which faces use at most one vertex. The identity when there are none, or when
    stitching them would make the mesh non-manifold where it was not."""
    from rfmnet.geometry.topology import undirected_edge_keys

    n = len(verts)
    keys = undirected_edge_keys(faces, n)
    uniq, counts = np.unique(keys, return_counts=True)
    boundary_edges = uniq[counts == 1]
    on_boundary = np.zeros(n, bool)
    on_boundary[boundary_edges // n] = True
    on_boundary[boundary_edges % n] = True
    used = np.zeros(n, bool)
    used[faces.reshape(-1)] = True
    size = np.bincount(group)
    n_used = np.bincount(group, weights=used.astype(float))
    n_inner = np.bincount(group, weights=(used & ~on_boundary).astype(float))
    # stitched: an open seam (every used member on the boundary), or copies that no face uses
    # beside at most one that faces do (those copies would otherwise be dropped)
    merge = (size > 1) & ((n_inner == 0) | (n_used <= 1))
    identity = np.arange(n, dtype=np.int64)
    if not merge.any():
        return identity
    # merged vertices take their group's label; the others keep their own: renumber by first use
    label = np.where(merge[group], group + n, identity)
    _, first, inverse = np.unique(label, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    stitched = rank[inverse.reshape(-1)]
    if _is_nonmanifold(stitched[faces], len(first)) and not _is_nonmanifold(faces, n):
        return identity
    return stitched


def _orient(verts, faces, notes):
    from rfmnet.geometry.orientation import orient_faces

    oriented, n_flipped = orient_faces(verts, faces)
    if n_flipped:
        notes.append(
            f"{n_flipped} of {len(faces)} faces were wound against their neighbours or inward; "
            "reoriented (consistent, outward)"
        )
    return oriented


def _check_cloud_spans_surface(name, verts):
    if len(verts) < 3:
        raise ShapeError(
            f"{name}: a point cloud needs at least 3 distinct points, got {len(verts)}"
        )
    sv = np.linalg.svd(verts - verts.mean(0), compute_uv=False)  # [3]
    if sv[1] <= 1e-9 * sv[0]:
        raise ShapeError(
            f"{name}: the {len(verts)} points of this point cloud lie on one line; a point cloud "
            "must sample a surface"
        )


def _drop_bad_faces(verts, faces, notes):
    repeated = (
        (faces[:, 0] == faces[:, 1]) | (faces[:, 1] == faces[:, 2]) | (faces[:, 0] == faces[:, 2])
    )
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    positive = areas[areas > 0]
    scale = float(np.median(positive)) if len(positive) else 0.0
    zero = areas <= 1e-12 * scale
    keep = ~(repeated | zero)
    if (~keep).any():
        n_bad = int((~keep).sum())
        notes.append(f"removed {n_bad} degenerate faces (zero area or repeated vertex)")
    faces = faces[keep]
    sorted_faces = np.sort(faces, axis=1)
    _, first = np.unique(sorted_faces, axis=0, return_index=True)
    if len(first) < len(faces):
        notes.append(f"removed {len(faces) - len(first)} duplicate faces")
        faces = faces[np.sort(first)]
    return faces


def _drop_unreferenced(verts, faces, vertex_map, notes):
    used = np.zeros(len(verts), bool)
    used[faces.reshape(-1)] = True
    if used.all():
        return verts, faces, vertex_map
    new_index = np.full(len(verts), -1, np.int64)
    new_index[used] = np.arange(int(used.sum()))
    notes.append(f"dropped {int((~used).sum())} vertices used by no face")
    return verts[used], new_index[faces], _compose(vertex_map, new_index)


def _handle_components(name, verts, faces, vertex_map, labels, n_comp, policy, notes):
    sizes = np.bincount(labels, minlength=n_comp)
    if policy == "error":
        raise ShapeError(
            f"{name}: mesh has {n_comp} connected components (vertex counts "
            f"{sorted(sizes.tolist(), reverse=True)[:5]}); pass "
            "data.preprocess.components=largest to keep the largest one, or "
            "data.preprocess.components=keep to use them all"
        )
    if policy == "keep":
        notes.append(f"kept all {n_comp} connected components (vertex counts {sizes.tolist()[:5]})")
        return verts, faces, vertex_map, n_comp
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    comp_area = np.bincount(labels[faces[:, 0]], weights=areas, minlength=n_comp)
    best = int(np.argmax(comp_area))
    keep_v = labels == best
    new_index = np.full(len(verts), -1, np.int64)
    new_index[keep_v] = np.arange(int(keep_v.sum()))
    faces = faces[keep_v[faces[:, 0]]]
    notes.append(f"kept the largest of {n_comp} components ({int(keep_v.sum())} vertices)")
    return verts[keep_v], new_index[faces], _compose(vertex_map, new_index), 1


def _compose(vertex_map: np.ndarray, new_index: np.ndarray) -> np.ndarray:
    out = np.full_like(vertex_map, -1)
    ok = vertex_map >= 0
    out[ok] = new_index[vertex_map[ok]]
    return out


def _vertex_adjacency(faces: np.ndarray, n: int) -> sp.csr_matrix:
    i = faces[:, [0, 1, 2]].reshape(-1)
    j = faces[:, [1, 2, 0]].reshape(-1)
    return sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()


def _is_nonmanifold(faces: np.ndarray, n: int) -> bool:
    from rfmnet.geometry.topology import has_nonmanifold_edges

    if has_nonmanifold_edges(faces, n):
        return True
    # non-manifold vertex: the faces around it form more than one fan. Count, per vertex,
    # the connected components of its link (edges opposite to it).
    f = np.concatenate([faces, faces[:, [1, 2, 0]], faces[:, [2, 0, 1]]])  # rows: (v, a, b)
    center, a, b = f[:, 0], f[:, 1], f[:, 2]
    # link graph nodes are (center, neighbour) pairs; an edge joins (c, a)-(c, b)
    node_a = center * n + a
    node_b = center * n + b
    nodes, inv = np.unique(np.concatenate([node_a, node_b]), return_inverse=True)
    m = len(f)
    graph = sp.coo_matrix((np.ones(m), (inv[:m], inv[m:])), shape=(len(nodes), len(nodes)))
    _, lab = connected_components(graph, directed=False)
    owner = nodes // n
    comps_per_vertex = np.zeros(n, np.int64)
    uniq = np.unique(np.stack([owner, lab], 1), axis=0)
    np.add.at(comps_per_vertex, uniq[:, 0], 1)
    return bool((comps_per_vertex > 1).any())
