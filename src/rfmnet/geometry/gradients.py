"""Vertex normals, tangent frames and DiffusionNet's tangent-plane gradient operators.

DiffusionNet (Sharp et al. 2022) represents the gradient of a scalar function ``f`` at vertex ``i``
as a 2-vector in a tangent frame ``(b_x, b_y)`` of that vertex, obtained by weighted least squares
over the outgoing edges ``i -> j`` (the mesh 1-ring, or the k nearest neighbours of a point cloud):

    e_ij = [ (x_j - x_i) . b_x(i),  (x_j - x_i) . b_y(i) ]          edge vector in the frame of i
    g_i  = argmin_g  sum_j (e_ij . g - (f_j - f_i))^2 + eps_reg |g|^2
         = (E_iᵀ E_i + eps_reg I)^-1  E_iᵀ (f_N(i) - f_i)

so ``g_i`` is linear in ``f`` and the two components form sparse ``[V, V]`` operators ``gradX`` and
``gradY``. All edges have unit weight and ``eps_reg = 1e-5`` (absolute, on the 2x2 normal matrix),
as in DiffusionNet's reference implementation; the value assumes shapes scaled to unit area (see
:mod:`rfmnet.geometry.normalize`). Everything here is vectorized with numpy/scipy: the edge list is
built once, the per-vertex 2x2 normal equations are accumulated with ``np.bincount`` and inverted
in closed form, and the sparse entries come out in one COO -> CSR conversion (the reference builds
the operators in a Python loop over vertices).

Notation: ``V`` vertices, ``F`` faces (``F = 0`` for a point cloud), ``E`` directed edges,
``k`` neighbours per point of a cloud. Arrays are numpy, operators are ``scipy.sparse`` CSR in
float64. The torch conversion lives in :func:`rfmnet.geometry.sparse.to_torch_sparse`.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
import scipy.spatial

from rfmnet.errors import ShapeError

log = logging.getLogger(__name__)

DEFAULT_EPS_REG = 1e-5
"""Tikhonov term added to the 2x2 least-squares normal matrix (DiffusionNet's reference value)."""

DEFAULT_K_NEIGHBORS = 30
"""Neighbourhood size for point clouds (normals and gradients), as in DiffusionNet."""


# ----------------------------------------------------------------------------------------------
# input checks and neighbourhoods
# ----------------------------------------------------------------------------------------------


def _check_shape(verts: np.ndarray, faces: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Validate and convert ``verts [V, 3]`` / ``faces [F, 3]`` (``None`` or empty for a cloud)."""
    verts = np.asarray(verts, dtype=np.float64)
    if verts.ndim != 2 or verts.shape[1] != 3:
        raise ShapeError(f"verts must have shape [V, 3], got {verts.shape}")
    if len(verts) == 0:
        raise ShapeError("the shape has no vertices")
    if not np.isfinite(verts).all():
        raise ShapeError("verts contain NaN or inf values; clean the shape before preprocessing")
    if faces is None:
        faces = np.zeros((0, 3), dtype=np.int64)
    faces = np.asarray(faces)
    if faces.size == 0:
        return verts, np.zeros((0, 3), dtype=np.int64)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ShapeError(f"faces must have shape [F, 3] (triangles), got {faces.shape}")
    if not np.issubdtype(faces.dtype, np.integer):
        raise ShapeError(f"faces must hold integer vertex indices, got dtype {faces.dtype}")
    faces = faces.astype(np.int64, copy=False)
    if faces.min() < 0 or faces.max() >= len(verts):
        raise ShapeError(
            f"faces index vertices in [{faces.min()}, {faces.max()}] but there are only "
            f"{len(verts)} vertices (indices must be 0-based)"
        )
    return verts, faces


def knn_indices(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` nearest neighbours of every point, the point itself excluded.

    Duplicate points are handled: a point's own index is removed from its neighbour list, not
    simply the first column of the query.

    Args:
        points: ``[V, 3]``.
        k: neighbours per point; clipped to ``V - 1``.

    Returns:
        ``[V, k']`` int64 with ``k' = min(k, V - 1)``, nearest first.
    """
    n = len(points)
    if n < 2:
        raise ShapeError(f"a neighbourhood needs at least 2 points, got {n}")
    k = int(min(k, n - 1))
    if k < 1:
        raise ShapeError(f"k_neighbors must be >= 1, got {k}")
    _, idx = scipy.spatial.cKDTree(points).query(points, k=k + 1)
    idx = np.asarray(idx, dtype=np.int64).reshape(n, k + 1)
    drop = idx == np.arange(n)[:, None]  # [V, k+1]
    no_self = ~drop.any(axis=1)
    drop[no_self, -1] = True  # exact duplicates may hide the point itself: drop the farthest
    # rows with self listed more than once cannot happen (indices within a query are unique)
    return idx[~drop].reshape(n, k)


def cloud_ring_edges(verts: np.ndarray) -> np.ndarray:
    """Directed edges from every point to its ring in its local Delaunay triangulation.

    Each point's neighbours, projected to its tangent plane and Delaunay-triangulated there
    (potpourri3d's ``PointCloudLocalTriangulation``, the local meshes of the robust point-cloud
    Laplacian), form a fan around it; the fan's other corners are its ring, the cloud's analogue
    of a mesh's 1-ring (about 6 points against the 30 of :func:`knn_edges`).

    Args:
        verts: ``[V, 3]``, ``V >= 3``.

    Returns:
        ``[2, E]`` int64 rows ``(source, target)``, sorted by source then target.
    """
    import potpourri3d as pp3d

    n = len(verts)
    local = pp3d.PointCloudLocalTriangulation(np.ascontiguousarray(verts, np.float64), True)
    fan = np.asarray(local.get_local_triangulation(), dtype=np.int64)  # [V, T, 3], -1 padded
    src = np.repeat(np.arange(n, dtype=np.int64), 2 * fan.shape[1])
    dst = fan[:, :, 1:].reshape(-1)
    keep = (dst >= 0) & (dst != src)
    keys = np.unique(src[keep] * n + dst[keep])
    return np.stack([keys // n, keys % n])


def mesh_edges(faces: np.ndarray, n_verts: int) -> np.ndarray:
    """Unique directed edges of a triangle mesh, both directions, no self loops.

    Args:
        faces: ``[F, 3]``.
        n_verts: ``V``.

    Returns:
        ``[2, E]`` int64 rows ``(source, target)``, sorted by source then target.
    """
    faces = np.asarray(faces, dtype=np.int64)
    i = faces[:, [0, 1, 2, 1, 2, 0]].ravel()
    j = faces[:, [1, 2, 0, 0, 1, 2]].ravel()
    keep = i != j  # degenerate faces may repeat a vertex
    keys = np.unique(i[keep] * n_verts + j[keep])
    return np.stack([keys // n_verts, keys % n_verts])


def knn_edges(verts: np.ndarray, k: int = DEFAULT_K_NEIGHBORS) -> np.ndarray:
    """Directed edges from every point to its ``k`` nearest neighbours.

    Args:
        verts: ``[V, 3]``.
        k: neighbours per point (clipped to ``V - 1``).

    Returns:
        ``[2, V * k']`` int64 rows ``(source, target)``.
    """
    neigh = knn_indices(verts, k)
    src = np.repeat(np.arange(len(verts), dtype=np.int64), neigh.shape[1])
    return np.stack([src, neigh.ravel()])


# ----------------------------------------------------------------------------------------------
# normals
# ----------------------------------------------------------------------------------------------


def _normalize_rows(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit rows of ``x [N, 3]`` and the mask of rows too short to normalize."""
    norm = np.linalg.norm(x, axis=1)
    scale = norm.max() if len(norm) else 0.0
    bad = ~(norm > 1e-12 * max(scale, 1e-300))
    out = x / np.where(bad, 1.0, norm)[:, None]
    return out, bad


def _pca_normals(points: np.ndarray, neigh: np.ndarray) -> np.ndarray:
    """Unoriented PCA normals: the least-variance direction of each point's neighbourhood.

    Args:
        points: ``[V, 3]`` all points.
        neigh: ``[N, k]`` neighbour indices (into ``points``) of the ``N`` query points.

    Returns:
        ``[N, 3]`` unit normals with arbitrary sign.
    """
    nb = points[neigh]  # [N, k, 3]
    centered = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", centered, centered)  # [N, 3, 3]
    _, vecs = np.linalg.eigh(cov)  # ascending eigenvalues
    return vecs[:, :, 0]


def point_cloud_normals(verts: np.ndarray, k_neighbors: int = DEFAULT_K_NEIGHBORS) -> np.ndarray:
    """Oriented PCA normals of a point cloud.

    Each normal is the least-variance direction of the point's ``k_neighbors`` nearest
    neighbours; signs are then made consistent and outward by
    :func:`rfmnet.geometry.orientation.orient_cloud_normals` (spanning-tree propagation that
    does not cross thin gaps, local votes, and the divergence theorem for each piece's sign).

    Args:
        verts: ``[V, 3]``.
        k_neighbors: neighbourhood size.

    Returns:
        ``[V, 3]`` unit normals.
    """
    verts, _ = _check_shape(verts, None)
    if len(verts) < 3:
        return np.tile(np.array([0.0, 0.0, 1.0]), (len(verts), 1))
    from rfmnet.geometry.orientation import orient_cloud_normals

    neigh = knn_indices(verts, k_neighbors)
    return orient_cloud_normals(verts, _pca_normals(verts, neigh), neigh)


#: how the face normals around a vertex are summed: ``unit`` (each face counts once, as in the
#: reference DiffusionNet) or ``area`` (each face by its area; this project before 2026-12-18)
NORMAL_WEIGHTINGS = ("unit", "area")


def vertex_normals(
    verts: np.ndarray,
    faces: np.ndarray | None,
    k_neighbors: int = DEFAULT_K_NEIGHBORS,
    weighting: str = "unit",
) -> np.ndarray:
    """Unit vertex normals of a mesh or of a point cloud (``faces`` empty).

    Mesh normals are the normalized sums of the adjacent faces' normals ``(b - a) x (c - a)``,
    oriented by the face winding: each face normalized first (``weighting="unit"``, the reference
    DiffusionNet's ``vertex_normals``) or by its area (``"area"``). Vertices where that sum
    vanishes (unreferenced vertices, cancelling faces) fall back to a PCA normal of their nearest
    neighbours, signed to agree with the neighbours' normals. Point clouds use
    :func:`point_cloud_normals`.

    Args:
        verts: ``[V, 3]``.
        faces: ``[F, 3]``; ``None`` or ``[0, 3]`` for a point cloud.
        k_neighbors: neighbourhood size for point clouds and for the fallback.
        weighting: one of :data:`NORMAL_WEIGHTINGS`.

    Returns:
        ``[V, 3]`` unit normals.
    """
    if weighting not in NORMAL_WEIGHTINGS:
        raise ValueError(f"weighting={weighting!r}: use one of {NORMAL_WEIGHTINGS}")
    verts, faces = _check_shape(verts, faces)
    if len(faces) == 0:
        return point_cloud_normals(verts, k_neighbors)
    tri = verts[faces]  # [F, 3, 3]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # [F, 3], |fn| = 2 area
    if weighting == "unit":  # degenerate faces (|fn| = 0) add nothing
        length = np.linalg.norm(fn, axis=1, keepdims=True)
        fn = np.divide(fn, length, out=np.zeros_like(fn), where=length > 0)
    n_verts = len(verts)
    idx = faces.ravel()
    acc = np.stack(
        [np.bincount(idx, weights=np.repeat(fn[:, c], 3), minlength=n_verts) for c in range(3)],
        axis=1,
    )
    normals, bad = _normalize_rows(acc)
    if bad.any():
        log.debug("%d vertices without a face normal; using PCA normals there", int(bad.sum()))
        normals[bad] = _fallback_normals(verts, normals, bad, k_neighbors)
    return normals


def _fallback_normals(
    verts: np.ndarray, normals: np.ndarray, bad: np.ndarray, k: int
) -> np.ndarray:
    """PCA normals ``[N, 3]`` for the ``bad`` vertices, signed to agree with their neighbours."""
    if len(verts) < 3:
        return np.tile(np.array([0.0, 0.0, 1.0]), (int(bad.sum()), 1))
    k = int(min(k, len(verts) - 1))
    _, neigh = scipy.spatial.cKDTree(verts).query(verts[bad], k=k + 1)
    neigh = np.asarray(neigh, dtype=np.int64).reshape(-1, k + 1)
    pca = _pca_normals(verts, neigh)
    good_nb = np.where(bad[neigh][..., None], 0.0, normals[neigh])  # [N, k+1, 3]
    ref = good_nb.sum(axis=1)
    flip = np.einsum("ij,ij->i", pca, ref) < 0
    pca[flip] *= -1.0
    degenerate = ~np.isfinite(pca).all(axis=1)
    pca[degenerate] = np.array([0.0, 0.0, 1.0])
    return pca


# ----------------------------------------------------------------------------------------------
# frames and gradients
# ----------------------------------------------------------------------------------------------


def tangent_frames(verts: np.ndarray, faces: np.ndarray | None, normals: np.ndarray) -> np.ndarray:
    """Orthonormal tangent frames ``(basis_x, basis_y, normal)`` at every vertex.

    ``basis_x`` is the global x axis projected to the tangent plane (the y axis where the normal
    is within ~25 degrees of x), ``basis_y = normal x basis_x``, so every frame is right-handed.
    The choice of ``basis_x`` is arbitrary: DiffusionNet's gradient features are invariant to a
    per-vertex rotation of the frame, so only the tangent plane and the handedness matter.

    Args:
        verts: ``[V, 3]`` (only checked against ``normals``).
        faces: ``[F, 3]`` or empty; unused, kept so all operator builders share one signature.
        normals: ``[V, 3]`` (normalized here).

    Returns:
        ``[V, 3, 3]`` with ``frames[:, 0]`` = basis_x, ``frames[:, 1]`` = basis_y,
        ``frames[:, 2]`` = unit normal.
    """
    verts, _ = _check_shape(verts, faces)
    normals = np.asarray(normals, dtype=np.float64)
    if normals.shape != verts.shape:
        raise ShapeError(f"normals must have shape {verts.shape} like verts, got {normals.shape}")
    normals, bad = _normalize_rows(normals)
    if bad.any():
        raise ShapeError(f"{int(bad.sum())} normals are zero; compute them with vertex_normals")
    ex = np.array([1.0, 0.0, 0.0])
    ey = np.array([0.0, 1.0, 0.0])
    cand = np.where((np.abs(normals @ ex) < 0.9)[:, None], ex, ey)  # [V, 3]
    bx = cand - np.einsum("ij,ij->i", cand, normals)[:, None] * normals
    bx /= np.linalg.norm(bx, axis=1, keepdims=True)
    by = np.cross(normals, bx)
    return np.stack([bx, by, normals], axis=1)


def edge_tangent_vectors(verts: np.ndarray, frames: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Edge vectors ``x_target - x_source`` in the tangent frame of their source vertex.

    Args:
        verts: ``[V, 3]``.
        frames: ``[V, 3, 3]`` from :func:`tangent_frames`.
        edges: ``[2, E]`` ``(source, target)`` rows.

    Returns:
        ``[E, 2]`` components along ``basis_x`` and ``basis_y`` of the source.
    """
    src, dst = edges
    vec = verts[dst] - verts[src]  # [E, 3]
    return np.einsum("ek,eck->ec", vec, frames[src, :2])


def gradient_operators(
    verts: np.ndarray,
    faces: np.ndarray | None,
    frames: np.ndarray,
    k_neighbors: int = DEFAULT_K_NEIGHBORS,
    eps_reg: float = DEFAULT_EPS_REG,
    cloud_edges: str = "knn",
) -> tuple[scipy.sparse.csr_matrix, scipy.sparse.csr_matrix]:
    """Least-squares tangent-plane gradient operators (DiffusionNet), vectorized.

    For every vertex ``i`` with outgoing edges ``E_i`` (mesh: the 1-ring; cloud: ``k_neighbors``
    nearest neighbours) the gradient in the frame of ``i`` is
    ``g_i = (E_iᵀ E_i + eps_reg I)^-1 E_iᵀ (f_N(i) - f_i)``; ``gradX @ f`` and ``gradY @ f``
    are its two components. Rows sum to zero (constants have zero gradient). A vertex without
    neighbours gets a zero row.

    Args:
        verts: ``[V, 3]``.
        faces: ``[F, 3]``; ``None`` or ``[0, 3]`` for a point cloud.
        frames: ``[V, 3, 3]`` from :func:`tangent_frames`.
        k_neighbors: neighbourhood size for point clouds (ignored for meshes).
        eps_reg: Tikhonov term of the 2x2 normal equations (absolute; ``1e-5`` as in DiffusionNet
            for unit-area shapes). ``0`` gives the plain least-squares solution (pseudo-inverse
            where a vertex's edges do not span the plane).

    Returns:
        ``(gradX, gradY)``, float64 CSR ``[V, V]``.
    """
    verts, faces = _check_shape(verts, faces)
    n = len(verts)
    frames = np.asarray(frames, dtype=np.float64)
    if frames.shape != (n, 3, 3):
        raise ShapeError(f"frames must have shape [{n}, 3, 3], got {frames.shape}")
    if eps_reg < 0:
        raise ShapeError(f"eps_reg must be >= 0, got {eps_reg}")
    edges = _gradient_edges(verts, faces, k_neighbors, cloud_edges)
    src, dst = edges
    e = edge_tangent_vectors(verts, frames, edges)  # [E, 2]
    inv = _normal_matrix_inverses(src, e, n, eps_reg)  # [V, 2, 2]
    w = np.einsum("eij,ej->ei", inv[src], e)  # [E, 2] weight of f_j in g_i
    return _assemble_gradients(src, dst, w, n)


def _gradient_edges(
    verts: np.ndarray, faces: np.ndarray, k_neighbors: int, cloud_edges: str
) -> np.ndarray:
    """``[2, E]`` ``(source, target)`` edges of the gradients: a mesh's 1-rings, a cloud's local
    Delaunay rings (``cloud_edges="ring"``, ``V >= 4``) or ``k_neighbors`` nearest neighbours
    (none for a single point)."""
    n = len(verts)
    if len(faces):
        return mesh_edges(faces, n)
    if cloud_edges == "ring" and n >= 4:
        return cloud_ring_edges(verts)
    if cloud_edges not in ("knn", "ring"):
        raise ShapeError(f"cloud_edges must be 'knn' or 'ring', got {cloud_edges!r}")
    if n >= 2:
        return knn_edges(verts, k_neighbors)
    return np.zeros((2, 0), dtype=np.int64)


def _normal_matrix_inverses(src: np.ndarray, e: np.ndarray, n: int, eps_reg: float) -> np.ndarray:
    """``[V, 2, 2]`` inverses of the per-vertex normal matrices ``E_iᵀ E_i + eps_reg I``, in
    closed form (pseudo-inverses where the edges do not span the plane).

    Args:
        src: ``[E]`` source vertex of every edge.
        e: ``[E, 2]`` edge vectors in the source's frame.
        n: ``V``.
        eps_reg: Tikhonov term.
    """
    ex, ey = e[:, 0], e[:, 1]
    # per-vertex normal matrix [[a, b], [b, d]] = E_iᵀ E_i + eps I
    a = np.bincount(src, weights=ex * ex, minlength=n) + eps_reg
    b = np.bincount(src, weights=ex * ey, minlength=n)
    d = np.bincount(src, weights=ey * ey, minlength=n) + eps_reg
    det = a * d - b * b
    ok = det > 1e-14 * np.maximum(a * d, 1e-300)
    inv = np.zeros((n, 2, 2))
    safe = np.where(ok, det, 1.0)
    inv[:, 0, 0], inv[:, 0, 1], inv[:, 1, 1] = d / safe, -b / safe, a / safe
    inv[:, 1, 0] = inv[:, 0, 1]
    if not ok.all():  # edges do not span the plane (only possible with eps_reg = 0)
        mats = np.stack([np.stack([a, b], -1), np.stack([b, d], -1)], -2)[~ok]
        inv[~ok] = np.linalg.pinv(mats, hermitian=True)
    return inv


def _assemble_gradients(
    src: np.ndarray, dst: np.ndarray, w: np.ndarray, n: int
) -> tuple[scipy.sparse.csr_matrix, scipy.sparse.csr_matrix]:
    """``(gradX, gradY)`` CSR ``[V, V]`` from the edge weights ``w [E, 2]`` of ``f_dst`` in
    ``g_src``, with the diagonals that make every row sum to zero."""
    diag = -np.stack([np.bincount(src, weights=w[:, c], minlength=n) for c in range(2)], 1)
    rows = np.concatenate([src, np.arange(n)])
    cols = np.concatenate([dst, np.arange(n)])

    def _assemble(vals: np.ndarray) -> scipy.sparse.csr_matrix:
        mat = scipy.sparse.coo_matrix((vals, (rows, cols)), shape=(n, n)).tocsr()
        mat.sum_duplicates()
        mat.eliminate_zeros()  # e.g. the diagonal of a vertex without neighbours
        mat.sort_indices()
        return mat

    return _assemble(np.concatenate([w[:, 0], diag[:, 0]])), _assemble(
        np.concatenate([w[:, 1], diag[:, 1]])
    )


def frames_and_gradients(
    verts: np.ndarray,
    faces: np.ndarray | None,
    k_neighbors: int = DEFAULT_K_NEIGHBORS,
    eps_reg: float = DEFAULT_EPS_REG,
    cloud_edges: str = "knn",
    normal_weighting: str = "unit",
) -> tuple[np.ndarray, scipy.sparse.csr_matrix, scipy.sparse.csr_matrix]:
    """Normals, frames and gradient operators in one call.

    Args:
        verts: ``[V, 3]``.
        faces: ``[F, 3]``; ``None`` or ``[0, 3]`` for a point cloud.
        k_neighbors: neighbourhood size for point clouds.
        eps_reg: see :func:`gradient_operators`.
        cloud_edges: see :func:`gradient_operators`.
        normal_weighting: mesh normals, see :func:`vertex_normals`.

    Returns:
        ``(frames [V, 3, 3], gradX [V, V], gradY [V, V])``.
    """
    normals = vertex_normals(verts, faces, k_neighbors, weighting=normal_weighting)
    frames = tangent_frames(verts, faces, normals)
    grad_x, grad_y = gradient_operators(verts, faces, frames, k_neighbors, eps_reg, cloud_edges)
    return frames, grad_x, grad_y
