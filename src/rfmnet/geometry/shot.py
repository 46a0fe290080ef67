"""SHOT descriptors (Signature of Histograms of OrienTations), vectorized with numpy.

Implements Tombari, Salti and Di Stefano, "Unique signatures of histograms for local surface
description", ECCV 2010. For every vertex ``p`` (a *centre*) with neighbours ``p_i`` within the
support radius ``R``:

1. **Local reference frame (LRF).** The weighted covariance

   ``M = 1 / Σ_i (R - d_i) · Σ_i (R - d_i) (p_i - p)(p_i - p)ᵀ``,  ``d_i = ‖p_i - p‖``

   is built around the centre itself (not the neighbourhood mean). Its eigenvectors sorted by
   decreasing eigenvalue give ``x``, ``y``, ``z``. The signs of ``x`` and ``z`` are chosen so that
   the majority of the offsets ``p_i - p`` project non-negatively on them (a tie is broken by the
   sign of the weighted sum ``Σ (R - d_i) (p_i - p)·axis``); then ``y = z × x``.
2. **Histogram.** The ball is split into 32 sectors: 8 azimuth (around ``z``) × 2 elevation
   (above / below the ``xy`` plane) × 2 radial (inside / outside ``R / 2``). In each sector,
   ``n_cos_bins`` bins histogram ``cos θ_i = n_i · z`` (``n_i`` the neighbour's unit normal).
   Every neighbour is spread over the adjacent bins by quadrilinear interpolation, along cosine,
   azimuth, elevation and radius: along each dimension it gives weight ``1 - t`` to the bin whose
   centre is nearest and ``t`` to the next one, ``t`` being its distance from that centre in bin
   widths. Azimuth is circular (it wraps); the other three are clamped (a value beyond the outermost
   bin centre goes wholly to that bin), so every neighbour adds total weight 1.
3. **Normalization.** The ``32 · n_cos_bins`` values (352 for the default 11 bins) are scaled to
   unit Euclidean norm.

Notation: ``V`` vertices, ``F`` faces, ``P`` (centre, neighbour) pairs in a chunk, ``C`` centres
in a chunk, ``D = 32 · n_cos_bins``.

Conventions and edge cases:

- ``radius`` is in the shape's own units. The SPEC uses ``0.06 · sqrt(area)``, i.e. ``0.06`` on the
  unit-area shapes produced by :func:`rfmnet.geometry.normalize.normalize`.
- The centre itself and neighbours that coincide with it (``d_i = 0``) are ignored.
- A vertex with fewer than ``min_neighbors`` neighbours in its ball gets an all-zero descriptor
  (its LRF would be meaningless); no NaN is ever returned.
- Normals, when not given, are area-weighted vertex normals for meshes (vertices that touch no face
  fall back to PCA normals), and PCA normals of the ``k`` nearest neighbours for point clouds, each
  oriented to point away from the shape's centroid. That orientation is right for star-shaped
  (e.g. sphere-like) clouds and may flip on deep concavities; pass ``normals`` when a better
  orientation is known. The descriptor depends on the normal orientation only through the sign
  of ``cos θ``.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from rfmnet.errors import ShapeError

log = logging.getLogger(__name__)

N_AZIMUTH = 8
N_ELEVATION = 2
N_RADIAL = 2
N_SECTORS = N_AZIMUTH * N_ELEVATION * N_RADIAL  # 32
N_COS_BINS = 11  # cosine bins per sector (the SHOT default)
SHOT_DIM = N_SECTORS * N_COS_BINS  # 352: the size of the default descriptor


def shot_descriptors(
    verts: np.ndarray,
    faces: np.ndarray | None = None,
    radius: float = 0.06,
    normals: np.ndarray | None = None,
    n_cos_bins: int = N_COS_BINS,
    chunk_size: int = 1024,
    min_neighbors: int = 5,
) -> np.ndarray:
    """SHOT descriptor of every vertex of a mesh or point cloud.

    Args:
        verts: ``[V, 3]`` vertex positions.
        faces: ``[F, 3]`` triangle indices; empty (``[0, 3]``) or ``None`` for a point cloud.
        radius: support radius ``R`` in the shape's units (``0.06`` for unit-area shapes).
        normals: ``[V, 3]`` vertex normals (normalized here); computed when ``None``.
        n_cos_bins: cosine bins per spatial sector (``>= 2``); the output has ``32 * n_cos_bins``
            dimensions (352 for the default 11).
        chunk_size: centres processed at once. Peak memory is about 1 KB per (centre,
            neighbour) pair of a chunk: about 250 MB for 1024 centres with 250 neighbours each
            (a 20K-vertex unit-area mesh at ``radius=0.06``); speed hardly depends on it.
        min_neighbors: vertices with fewer neighbours (excluding themselves) within ``radius``
            get a zero descriptor.

    Returns:
        ``[V, 32 * n_cos_bins]`` float32 descriptors, each of unit Euclidean norm or all zero.

    Raises:
        ShapeError: malformed or non-finite vertices, faces or normals, or bad parameters.
    """
    verts, faces = _check_shape(verts, faces)
    n_cos_bins, chunk_size = _check_params(radius, n_cos_bins, chunk_size)
    normals = _shot_normals(verts, faces, normals)
    out = np.zeros((len(verts), N_SECTORS * n_cos_bins), dtype=np.float32)
    if len(verts) == 0:
        return out
    n_sparse = _fill_descriptors(
        out, verts, normals, float(radius), n_cos_bins, chunk_size, min_neighbors
    )
    if n_sparse:
        log.warning(
            "SHOT: %d of %d vertices have fewer than %d neighbours within radius %.4g and get a "
            "zero descriptor; increase the radius if this is many",
            n_sparse,
            len(verts),
            min_neighbors,
            radius,
        )
    return out


def _check_params(radius: float, n_cos_bins: int, chunk_size: int) -> tuple[int, int]:
    """Validate the SHOT parameters; returns ``(n_cos_bins, chunk_size)`` as ints."""
    if not (np.isfinite(radius) and radius > 0):
        raise ShapeError(f"SHOT radius must be a positive number, got {radius}")
    if int(n_cos_bins) < 2:
        raise ShapeError(f"n_cos_bins must be >= 2 for interpolation, got {n_cos_bins}")
    if int(chunk_size) < 1:
        raise ShapeError(f"chunk_size must be >= 1, got {chunk_size}")
    return int(n_cos_bins), int(chunk_size)


def _shot_normals(verts: np.ndarray, faces: np.ndarray, normals: np.ndarray | None) -> np.ndarray:
    """``[V, 3]`` unit normals: the given ones (checked, normalized) or computed ones."""
    if normals is None:
        return _vertex_normals(verts, faces) if len(faces) else _pca_normals(verts)
    normals = np.asarray(normals, dtype=np.float64)
    if normals.shape != verts.shape or not np.all(np.isfinite(normals)):
        raise ShapeError(
            f"normals must be a finite [V, 3] = {list(verts.shape)} array, "
            f"got shape {list(normals.shape)}"
        )
    return _unit(normals)


def _fill_descriptors(
    out: np.ndarray,
    verts: np.ndarray,
    normals: np.ndarray,
    radius: float,
    n_cos_bins: int,
    chunk_size: int,
    min_neighbors: int,
) -> int:
    """Write the descriptors into ``out [V, D]`` (float32), ``chunk_size`` centres at a time,
    zeroing those of vertices with fewer than ``min_neighbors`` neighbours.

    Returns:
        The number of such sparse vertices.
    """
    n_verts = len(verts)
    tree = cKDTree(verts)
    n_sparse = 0
    for start in range(0, n_verts, chunk_size):
        centres = np.arange(start, min(start + chunk_size, n_verts))
        desc, n_nbrs = _shot_chunk(verts, normals, tree, centres, radius, n_cos_bins)
        sparse = n_nbrs < min_neighbors
        desc[sparse] = 0.0
        n_sparse += int(sparse.sum())
        out[centres] = desc.astype(np.float32)
    return n_sparse


def _shot_chunk(
    verts: np.ndarray,
    normals: np.ndarray,
    tree: cKDTree,
    centres: np.ndarray,
    radius: float,
    n_cos_bins: int,
) -> tuple[np.ndarray, np.ndarray]:
    """SHOT of a chunk of centres.

    Args:
        verts: ``[V, 3]``.
        normals: ``[V, 3]`` unit normals.
        tree: k-d tree over ``verts``.
        centres: ``[C]`` vertex indices.
        radius: support radius.
        n_cos_bins: cosine bins per sector.

    Returns:
        ``(descriptors [C, D] float64 of unit norm or zero, neighbour counts [C])``.
    """
    n_c = len(centres)
    dim = N_SECTORS * n_cos_bins
    pairs = cKDTree(verts[centres]).sparse_distance_matrix(tree, radius, output_type="ndarray")
    seg, nbr, dist = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64), pairs["v"]
    keep = dist > 0  # drop the centre itself and duplicates of it
    seg, nbr, dist = seg[keep], nbr[keep], dist[keep]
    n_nbrs = np.bincount(seg, minlength=n_c)
    if len(seg) == 0:
        return np.zeros((n_c, dim)), n_nbrs

    # Segment-sum operator: S @ values[P, K] sums the rows of each centre -> [C, K].
    n_pairs = len(seg)
    seg_sum = sp.csr_matrix((np.ones(n_pairs), (seg, np.arange(n_pairs))), shape=(n_c, n_pairs))

    delta = verts[nbr] - verts[centres][seg]  # [P, 3]
    w = radius - dist  # [P]
    outer = (w[:, None, None] * delta[:, :, None] * delta[:, None, :]).reshape(n_pairs, 9)
    cov = (seg_sum @ outer).reshape(n_c, 3, 3)  # [C, 3, 3]
    w_sum = seg_sum @ w  # [C]
    cov /= np.maximum(w_sum, np.finfo(np.float64).tiny)[:, None, None]
    lrf = _lrf_from_covariance(cov, delta, w, seg, seg_sum)  # [C, 3, 3], rows x, y, z

    local = np.einsum("pij,pj->pi", lrf[seg], delta)  # [P, 3] offsets in the LRF
    cos_theta = np.einsum("pj,pj->p", normals[nbr], lrf[seg, 2])  # [P]
    hist = _interpolated_histogram(local, dist, cos_theta, seg, n_c, radius, n_cos_bins)
    norm = np.linalg.norm(hist, axis=1, keepdims=True)
    hist = np.divide(hist, norm, out=np.zeros_like(hist), where=norm > 0)
    return hist, n_nbrs


def _lrf_from_covariance(
    cov: np.ndarray,
    delta: np.ndarray,
    w: np.ndarray,
    seg: np.ndarray,
    seg_sum: sp.csr_matrix,
) -> np.ndarray:
    """Sign-disambiguated local reference frames from the SHOT covariance.

    Args:
        cov: ``[C, 3, 3]`` weighted covariances.
        delta: ``[P, 3]`` offsets ``p_i - p`` of every pair.
        w: ``[P]`` weights ``R - d_i``.
        seg: ``[P]`` centre (row of ``cov``) of every pair.
        seg_sum: ``[C, P]`` sparse matrix that sums pair values per centre.

    Returns:
        ``[C, 3, 3]`` orthonormal frames whose rows are ``x``, ``y``, ``z``.
    """
    _, evecs = np.linalg.eigh(cov)  # ascending eigenvalues; columns are eigenvectors
    x_axis = _disambiguate(evecs[:, :, 2], delta, w, seg, seg_sum)  # largest eigenvalue
    z_axis = _disambiguate(evecs[:, :, 0], delta, w, seg, seg_sum)  # smallest eigenvalue
    y_axis = np.cross(z_axis, x_axis)
    return np.stack([x_axis, y_axis, z_axis], axis=1)


def _disambiguate(
    axis: np.ndarray, delta: np.ndarray, w: np.ndarray, seg: np.ndarray, seg_sum: sp.csr_matrix
) -> np.ndarray:
    """Flip each ``[C, 3]`` axis so most offsets ``delta [P, 3]`` point along it (see module)."""
    proj = np.einsum("pj,pj->p", delta, axis[seg])  # [P]
    votes = seg_sum @ np.sign(proj)  # [C]: (#positive - #negative)
    tie_break = seg_sum @ (w * proj)  # [C]
    flip = (votes < 0) | ((votes == 0) & (tie_break < 0))
    return np.where(flip[:, None], -axis, axis)


def _interpolated_histogram(
    local: np.ndarray,
    dist: np.ndarray,
    cos_theta: np.ndarray,
    seg: np.ndarray,
    n_centres: int,
    radius: float,
    n_cos_bins: int,
) -> np.ndarray:
    """Accumulate the quadrilinearly interpolated SHOT histograms.

    Args:
        local: ``[P, 3]`` neighbour offsets in the centre's LRF.
        dist: ``[P]`` neighbour distances (``> 0``).
        cos_theta: ``[P]`` cosine between neighbour normal and the centre's LRF ``z``.
        seg: ``[P]`` centre of every pair, in ``[0, n_centres)``.
        n_centres: number of centres ``C``.
        radius: support radius.
        n_cos_bins: cosine bins per sector.

    Returns:
        ``[C, 32 * n_cos_bins]`` unnormalized histograms; sector index is
        ``(radial * 2 + elevation) * 8 + azimuth`` and the cosine bin is the fastest index.
    """
    # Cosine in [-1, 1] -> bin coordinate whose integers are bin centres (clamped ends).
    cos_bins = _clamped_linear(
        (np.clip(cos_theta, -1.0, 1.0) + 1.0) / 2.0 * n_cos_bins - 0.5, n_cos_bins
    )
    # Azimuth in [0, 2π) -> circular bins, centres at (k + 1/2) · 2π / 8.
    azimuth = np.mod(np.arctan2(local[:, 1], local[:, 0]), 2.0 * np.pi)
    az_coord = azimuth / (2.0 * np.pi / N_AZIMUTH) - 0.5
    az_lo = np.floor(az_coord)
    az_frac = az_coord - az_lo
    az_lo = az_lo.astype(np.int64) % N_AZIMUTH
    az_bins = (az_lo, (az_lo + 1) % N_AZIMUTH, 1.0 - az_frac, az_frac)
    # Elevation in [-π/2, π/2] -> two bins centred at ∓π/4.
    elevation = np.arcsin(np.clip(local[:, 2] / dist, -1.0, 1.0))
    el_bins = _clamped_linear((elevation + np.pi / 2.0) / (np.pi / 2.0) - 0.5, N_ELEVATION)
    # Radius in (0, R] -> two shells centred at R/4 and 3R/4.
    rad_bins = _clamped_linear(dist / radius * N_RADIAL - 0.5, N_RADIAL)

    idx_parts, w_parts = [], []
    for r_idx, r_w in ((rad_bins[0], rad_bins[2]), (rad_bins[1], rad_bins[3])):
        for e_idx, e_w in ((el_bins[0], el_bins[2]), (el_bins[1], el_bins[3])):
            for a_idx, a_w in ((az_bins[0], az_bins[2]), (az_bins[1], az_bins[3])):
                sector = (r_idx * N_ELEVATION + e_idx) * N_AZIMUTH + a_idx  # [P]
                spatial_w = r_w * e_w * a_w
                for c_idx, c_w in ((cos_bins[0], cos_bins[2]), (cos_bins[1], cos_bins[3])):
                    idx_parts.append(sector * n_cos_bins + c_idx)
                    w_parts.append(spatial_w * c_w)
    dim = N_SECTORS * n_cos_bins
    flat_idx = (seg[None, :] * dim + np.stack(idx_parts)).ravel()  # [16 P]
    hist = np.bincount(flat_idx, weights=np.stack(w_parts).ravel(), minlength=n_centres * dim)
    return hist.reshape(n_centres, dim)


def _clamped_linear(
    coord: np.ndarray, n_bins: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Linear interpolation weights over ``n_bins`` bins centred at ``0, 1, ..., n_bins - 1``.

    Args:
        coord: ``[P]`` continuous bin coordinates; values outside ``[0, n_bins - 1]`` are clamped.
        n_bins: number of bins (``>= 2``).

    Returns:
        ``(lower bin [P], upper bin [P], lower weight [P], upper weight [P])``.
    """
    coord = np.clip(coord, 0.0, n_bins - 1.0)
    lo = np.minimum(np.floor(coord), n_bins - 2.0)
    frac = coord - lo
    lo = lo.astype(np.int64)
    return lo, lo + 1, 1.0 - frac, frac


def _check_shape(verts: np.ndarray, faces: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Validate ``verts [V, 3]`` and ``faces [F, 3]`` and return them as float64 / int64."""
    verts = np.asarray(verts, dtype=np.float64)
    if verts.ndim != 2 or verts.shape[1] != 3:
        raise ShapeError(f"verts must have shape [V, 3], got {list(verts.shape)}")
    if not np.all(np.isfinite(verts)):
        raise ShapeError("verts contain NaN or inf; clean the shape before computing SHOT")
    faces = np.zeros((0, 3), np.int64) if faces is None else np.asarray(faces)
    if faces.size == 0:
        return verts, np.zeros((0, 3), np.int64)
    if faces.ndim != 2 or faces.shape[1] != 3:
        raise ShapeError(f"faces must have shape [F, 3] (triangles), got {list(faces.shape)}")
    faces = faces.astype(np.int64)
    if faces.min() < 0 or faces.max() >= len(verts):
        raise ShapeError(
            f"faces index vertices in [{faces.min()}, {faces.max()}] but there are only "
            f"{len(verts)} vertices"
        )
    return verts, faces


def _unit(vectors: np.ndarray) -> np.ndarray:
    """Rows of ``vectors [N, 3]`` scaled to unit length; zero rows stay zero."""
    norm = np.linalg.norm(vectors, axis=1, keepdims=True)
    return np.divide(vectors, norm, out=np.zeros_like(vectors), where=norm > 0)


def _vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals ``[V, 3]`` of a mesh; unreferenced vertices use PCA normals.

    Args:
        verts: ``[V, 3]``.
        faces: ``[F, 3]``, consistently oriented.
    """
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    face_n = np.cross(b - a, c - a)  # [F, 3], length = 2 · area
    vert_n = np.zeros_like(verts)
    for corner in range(3):
        np.add.at(vert_n, faces[:, corner], face_n)
    vert_n = _unit(vert_n)
    missing = ~np.any(vert_n != 0, axis=1)
    if missing.any():
        vert_n[missing] = _pca_normals(verts)[missing]
    return vert_n


def _pca_normals(verts: np.ndarray, k: int = 16) -> np.ndarray:
    """PCA normals ``[V, 3]`` of a point cloud, oriented away from its centroid.

    The normal of a point is the eigenvector of the smallest eigenvalue of the covariance of its
    ``k`` nearest neighbours (itself included) about their mean.

    Args:
        verts: ``[V, 3]``.
        k: neighbourhood size.
    """
    n = len(verts)
    if n < 3:
        return np.zeros_like(verts)
    k = min(k, n)
    _, nn = cKDTree(verts).query(verts, k=k)  # [V, k]
    nbhd = verts[nn]  # [V, k, 3]
    centred = nbhd - nbhd.mean(axis=1, keepdims=True)
    cov = np.einsum("vki,vkj->vij", centred, centred) / k  # [V, 3, 3]
    _, evecs = np.linalg.eigh(cov)
    normal = evecs[:, :, 0]
    inward = np.einsum("vj,vj->v", normal, verts - verts.mean(axis=0)) < 0
    return np.where(inward[:, None], -normal, normal)
