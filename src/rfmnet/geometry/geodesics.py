"""Geodesic distances on meshes and point clouds, computed row by row and cached.

Evaluation needs ``d_N(i, j)`` only for the vertices that a map or a ground truth touches, so
distances are computed one *row* (all distances from one source vertex) at a time, never as a
full ``V x V`` matrix unless every row is asked for.

Methods (``method=``):

* ``"heat"``: the heat method of Crane et al. (potpourri3d ``MeshHeatMethodDistanceSolver``,
  robust intrinsic-Delaunay variant) on meshes, ``PointCloudHeatSolver`` on point clouds. The
  operators are factored once per shape; each row is then two sparse back-substitutions. On a
  unit-radius icosphere with 642 vertices the largest error against the great-circle distance is
  about 0.05 (1.6 % of pi).
* ``"exact"``: first-order fast marching on the triangle mesh (potpourri3d
  ``MeshFastMarchingDistanceSolver``). It is not exact -- it overestimates slightly, with
  errors comparable to the heat method's on fine meshes -- but it is a different, consistent
  algorithm that needs no diffusion time and never smooths sharp features. It needs faces and a
  manifold mesh; point clouds must use ``"heat"`` (or a precomputed ``dist/*.mat``).

Distances between different connected components of a mesh are ``inf`` with either method (the
heat method would otherwise return meaningless finite values there); a warning names the fix.

Notation: ``V`` vertices, ``F`` faces, ``S`` source vertices, ``R`` query pairs.
"""

from __future__ import annotations

import hashlib
import io
import logging
import os
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rfmnet.errors import ConfigError, ShapeError, ShapeReadError
from rfmnet.geometry.io import atomic_write_bytes

log = logging.getLogger(__name__)

METHODS = ("heat", "exact")
_CACHE_FORMAT = "rfmnet-geodesic-rows-v1"


def _check_method(method: str, faces: np.ndarray) -> None:
    if method not in METHODS:
        raise ConfigError(f"unknown geodesic method {method!r}; use one of {', '.join(METHODS)}")
    if method == "exact" and len(faces) == 0:
        raise ConfigError(
            "geodesic method 'exact' (fast marching) needs a triangle mesh, got a point cloud; "
            "use method='heat' for point clouds or provide a precomputed dist/*.mat file"
        )


def _as_inputs(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    verts = np.ascontiguousarray(verts, dtype=np.float64)
    faces = np.ascontiguousarray(np.asarray(faces, dtype=np.int64).reshape(-1, 3))
    if verts.ndim != 2 or verts.shape[1] != 3 or len(verts) == 0:
        raise ShapeError(f"expected vertices of shape [V, 3] with V > 0, got {verts.shape}")
    if not np.isfinite(verts).all():
        raise ShapeError("vertices contain NaN or inf; clean the shape before computing geodesics")
    if len(faces) and (faces.min() < 0 or faces.max() >= len(verts)):
        raise ShapeError(
            f"face indices range over [{faces.min()}, {faces.max()}] but there are {len(verts)} "
            "vertices (indices must be 0-based)"
        )
    return verts, faces


def _as_sources(sources: np.ndarray, n_verts: int) -> np.ndarray:
    sources = np.asarray(sources)
    if sources.ndim != 1:
        raise ValueError(f"sources must be a 1-D array of vertex indices, got {sources.shape}")
    if sources.size and not np.issubdtype(sources.dtype, np.integer):
        raise ValueError(f"sources must be integer vertex indices, got dtype {sources.dtype}")
    sources = sources.astype(np.int64)
    if sources.size and (sources.min() < 0 or sources.max() >= n_verts):
        raise ValueError(
            f"source indices range over [{sources.min()}, {sources.max()}] but the shape has "
            f"{n_verts} vertices (indices must be 0-based and < {n_verts})"
        )
    return sources


def mesh_components(n_verts: int, faces: np.ndarray) -> np.ndarray:
    """Connected-component label of every vertex (a vertex in no face is its own component).

    Args:
        n_verts: number of vertices ``V``.
        faces: ``[F, 3]`` triangle indices.

    Returns:
        ``[V]`` int labels in ``0 .. n_components - 1``.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    i = faces[:, [0, 1, 2]].ravel()
    j = faces[:, [1, 2, 0]].ravel()
    adj = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n_verts, n_verts))
    _, labels = connected_components(adj, directed=False)
    return labels.astype(np.int64)


def make_row_solver(
    verts: np.ndarray, faces: np.ndarray, method: str = "heat"
) -> Callable[[int], np.ndarray]:
    """Build the per-shape solver once and return a function ``source -> row [V]``.

    Args:
        verts: ``[V, 3]`` coordinates.
        faces: ``[F, 3]`` triangles; empty ``[0, 3]`` for a point cloud.
        method: ``"heat"`` or ``"exact"`` (fast marching; meshes only).

    Returns:
        ``row(source: int) -> [V]`` float64 distances from ``source``; ``inf`` across mesh
        components.

    Raises:
        ConfigError: unknown method, or ``"exact"`` on a point cloud.
        ShapeError: the solver cannot be built on this mesh (for example a non-manifold mesh with
            fast marching).
    """
    import potpourri3d as pp3d

    verts, faces = _as_inputs(verts, faces)
    _check_method(method, faces)
    n = len(verts)
    hint = " (try method='heat', which tolerates non-manifold meshes)" * (method == "exact")
    try:
        if len(faces) == 0:
            solver = pp3d.PointCloudHeatSolver(verts)

            def raw(s: int) -> np.ndarray:
                return solver.compute_distance(s)

        elif method == "heat":
            solver = pp3d.MeshHeatMethodDistanceSolver(verts, faces)

            def raw(s: int) -> np.ndarray:
                return solver.compute_distance(s)

        else:
            solver = pp3d.MeshFastMarchingDistanceSolver(verts, faces)

            def raw(s: int) -> np.ndarray:
                return solver.compute_distance([[(s, [])]])

    except (RuntimeError, ValueError) as exc:
        raise ShapeError(
            f"cannot build the {method!r} geodesic solver on this shape: {exc}{hint}"
        ) from exc

    labels = None
    if len(faces):
        labels = mesh_components(n, faces)
        n_comp = int(labels.max()) + 1
        if n_comp > 1:
            log.warning(
                "mesh has %d connected components (or unreferenced vertices); geodesic distances "
                "between them are set to inf. Pass preprocess.largest_component=true to keep one.",
                n_comp,
            )
        else:
            labels = None

    def row(source: int) -> np.ndarray:
        try:
            d = np.asarray(raw(int(source)), dtype=np.float64).reshape(n)
        except RuntimeError as exc:  # e.g. fast marching on a non-manifold mesh
            raise ShapeError(
                f"the {method!r} geodesic solver failed from vertex {source}: {exc}{hint}"
            ) from exc
        if labels is not None:
            d = np.where(labels == labels[source], d, np.inf)
        if np.isnan(d).any():
            raise ShapeError(
                f"the {method!r} geodesic solver returned NaN distances from vertex {source}; "
                "the shape may have degenerate faces or duplicate points -- clean it first"
            )
        return d

    return row


def geodesic_rows(
    verts: np.ndarray, faces: np.ndarray, sources: np.ndarray, method: str = "heat"
) -> np.ndarray:
    """Geodesic distances from a few source vertices to every vertex.

    The solver is built once and reused for all sources; only ``S`` rows are computed.

    Args:
        verts: ``[V, 3]`` coordinates.
        faces: ``[F, 3]`` triangles; empty ``[0, 3]`` for a point cloud.
        sources: ``[S]`` 0-based vertex indices.
        method: ``"heat"`` or ``"exact"`` (see the module docstring).

    Returns:
        ``[S, V]`` float64; row ``s`` holds ``d(sources[s], v)`` for every vertex ``v``.
    """
    verts, faces = _as_inputs(verts, faces)
    sources = _as_sources(sources, len(verts))
    _check_method(method, faces)
    out = np.empty((len(sources), len(verts)), dtype=np.float64)
    if len(sources) == 0:
        return out
    row = make_row_solver(verts, faces, method)
    for k, s in enumerate(sources):
        out[k] = row(int(s))
    return out


def shape_cache_key(verts: np.ndarray, faces: np.ndarray, method: str) -> str:
    """Hex digest identifying a shape's geometry and a geodesic method (the cache file key)."""
    verts, faces = _as_inputs(verts, faces)
    h = hashlib.sha256()
    h.update(_CACHE_FORMAT.encode())
    h.update(method.encode())
    h.update(np.asarray(verts.shape, np.int64).tobytes())
    h.update(verts.tobytes())
    h.update(np.asarray(faces.shape, np.int64).tobytes())
    h.update(faces.tobytes())
    return h.hexdigest()


def load_dist_mat(path: str | os.PathLike, n_verts: int | None = None) -> np.ndarray:
    """Load a precomputed geodesic matrix (``dist/NAME.mat``, key ``dist``).

    Args:
        path: MATLAB ``.mat`` file (v4 to v7; v7.3/HDF5 is not supported).
        n_verts: expected ``V``; the matrix must be ``[V, V]``.

    Returns:
        ``[V, V]`` matrix in the file's float dtype (float32 files stay float32).

    Raises:
        ShapeReadError: missing/unreadable file, v7.3 file, no ``dist`` key, or wrong size.
    """
    import scipy.io

    path = Path(path)
    if not path.is_file():
        raise ShapeReadError(f"geodesic matrix file {path} does not exist")
    with open(path, "rb") as fh:
        head = fh.read(128)
    v73 = (
        f"{path}: MATLAB v7.3 (HDF5) files are not supported; delete it (distances are then "
        "computed on the fly) or re-save it as v7 in MATLAB: save(f, 'dist', '-v7')"
    )
    if head.startswith(b"\x89HDF") or b"MATLAB 7.3" in head:
        raise ShapeReadError(v73)
    try:
        data = scipy.io.loadmat(path, variable_names=["dist"])
    except NotImplementedError as exc:  # scipy's message for v7.3 files
        raise ShapeReadError(v73) from exc
    except Exception as exc:  # scipy raises several types for truncated/corrupt files
        raise ShapeReadError(
            f"{path}: cannot read as a MATLAB .mat file ({exc}); delete or regenerate it"
        ) from exc
    if "dist" not in data:
        raise ShapeReadError(
            f"{path}: no variable named 'dist' in the .mat file; the geodesic matrix must be "
            "saved under the key 'dist'"
        )
    dist = np.asarray(data["dist"])
    if dist.dtype.kind not in "fiu":
        raise ShapeReadError(f"{path}: 'dist' has dtype {dist.dtype}; expected real numbers")
    if dist.dtype.kind != "f":
        dist = dist.astype(np.float64)
    if dist.ndim != 2 or dist.shape[0] != dist.shape[1]:
        raise ShapeReadError(f"{path}: 'dist' must be a square [V, V] matrix, got {dist.shape}")
    if n_verts is not None and dist.shape[0] != n_verts:
        raise ShapeReadError(
            f"{path}: geodesic matrix is {dist.shape[0]}x{dist.shape[1]} but the shape has "
            f"{n_verts} vertices; the file belongs to a different mesh (e.g. the original instead "
            "of the remeshed shape) -- delete or regenerate it"
        )
    return dist


class GeodesicOracle:
    """Geodesic distances on one shape, computed on demand and cached.

    Rows come from a precomputed ``dist/*.mat`` matrix when one is given, otherwise from
    :func:`make_row_solver`. Computed rows are kept in memory and, with ``cache_dir``, in one
    ``.npz`` file per shape (named by :func:`shape_cache_key`, so a changed mesh or method never
    reuses stale rows). Rows are stored on disk as float32 (relative rounding ~6e-8, far below
    the discretization error). The disk file is rewritten atomically, merged with what another
    process may have written meanwhile, whenever new rows were computed. A truncated or corrupt
    cache file is ignored with a warning and overwritten.

    Pass the unit-area shape: the ``.mat`` files of the benchmarks hold distances of the
    unit-area shape, and computed rows must agree with them.

    Args:
        verts: ``[V, 3]`` coordinates.
        faces: ``[F, 3]`` triangles; empty ``[0, 3]`` for a point cloud.
        dist_mat_path: optional ``.mat`` file with key ``dist`` holding the full ``[V, V]`` matrix.
        cache_dir: optional folder for the on-disk row cache.
        method: ``"heat"`` or ``"exact"``.
    """

    def __init__(
        self,
        verts: np.ndarray,
        faces: np.ndarray,
        dist_mat_path: str | os.PathLike | None = None,
        cache_dir: str | os.PathLike | None = None,
        method: str = "heat",
    ) -> None:
        self.verts, self.faces = _as_inputs(verts, faces)
        self.n_verts = len(self.verts)
        self.method = method
        self._dist: np.ndarray | None = None
        if dist_mat_path is not None:
            self._dist = load_dist_mat(dist_mat_path, self.n_verts)
        else:
            _check_method(method, self.faces)
        self.cache_dir = None if cache_dir is None else Path(cache_dir)
        self._rows: dict[int, np.ndarray] = {}
        self._solver: Callable[[int], np.ndarray] | None = None
        self._disk_loaded = False
        self._diameter: float | None = None
        self._key: str | None = None
        self.n_computed = 0  # rows computed by the solver (not loaded), for diagnostics

    @property
    def cache_path(self) -> Path | None:
        """The ``.npz`` file of this shape's rows, or ``None`` without ``cache_dir``."""
        if self.cache_dir is None or self._dist is not None:
            return None
        if self._key is None:
            self._key = shape_cache_key(self.verts, self.faces, self.method)
        return self.cache_dir / f"geodesics_{self.method}_{self._key[:24]}.npz"

    def _read_disk(self) -> dict[int, np.ndarray]:
        path = self.cache_path
        if path is None or not path.is_file():
            return {}
        try:
            with np.load(path, allow_pickle=False) as z:
                sources = np.asarray(z["sources"], dtype=np.int64)
                rows = np.asarray(z["rows"], dtype=np.float64)
                fmt = str(z["format"])
            ok = (
                fmt == _CACHE_FORMAT
                and sources.ndim == 1
                and rows.shape == (len(sources), self.n_verts)
                and (len(sources) == 0 or (sources.min() >= 0 and sources.max() < self.n_verts))
                and not np.isnan(rows).any()
            )
            if not ok:
                raise ValueError(f"unexpected contents (rows {rows.shape}, V={self.n_verts})")
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            log.warning("geodesic cache %s is corrupt (%s); recomputing its rows", path, exc)
            return {}
        return {int(s): r for s, r in zip(sources, rows, strict=True)}

    def _load_disk_once(self) -> None:
        if self._disk_loaded:
            return
        self._disk_loaded = True
        for s, r in self._read_disk().items():
            self._rows.setdefault(s, r)

    def _write_disk(self) -> None:
        path = self.cache_path
        if path is None:
            return
        for s, r in self._read_disk().items():  # keep rows another process added meanwhile
            self._rows.setdefault(s, r)
        sources = np.fromiter(sorted(self._rows), dtype=np.int64, count=len(self._rows))
        rows = np.stack([self._rows[int(s)] for s in sources]).astype(np.float32)
        buf = io.BytesIO()
        np.savez(buf, sources=sources, rows=rows, format=np.array(_CACHE_FORMAT))
        atomic_write_bytes(path, buf.getvalue())

    def cached_sources(self) -> set[int]:
        """Source vertices whose rows are available without solving."""
        if self._dist is not None:
            return set(range(self.n_verts))
        self._load_disk_once()
        return set(self._rows)

    def rows(self, sources: np.ndarray) -> np.ndarray:
        """Distance rows from the given source vertices.

        Args:
            sources: ``[S]`` 0-based vertex indices (repeats allowed).

        Returns:
            ``[S, V]`` float64.
        """
        sources = _as_sources(sources, self.n_verts)
        if self._dist is not None:
            return np.asarray(self._dist[sources], dtype=np.float64)
        self._ensure(sources)
        out = np.empty((len(sources), self.n_verts), dtype=np.float64)
        for k, s in enumerate(sources):
            out[k] = self._rows[int(s)]
        return out

    def _ensure(self, sources: np.ndarray) -> None:
        """Compute (and cache) the rows of ``sources [S]`` that are not cached yet."""
        self._load_disk_once()
        missing = [int(s) for s in np.unique(sources) if int(s) not in self._rows]
        if not missing:
            return
        if self._solver is None:
            self._solver = make_row_solver(self.verts, self.faces, self.method)
        for s in missing:
            self._rows[s] = self._solver(s)
        self.n_computed += len(missing)
        self._write_disk()

    def _gather(self, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
        """``d(src[r], dst[r])`` read from cached rows of ``src`` (all must be cached)."""
        out = np.empty(len(src), dtype=np.float64)
        order = np.argsort(src, kind="stable")
        uniq, starts = np.unique(src[order], return_index=True)
        for s, idx in zip(uniq, np.split(order, starts[1:]), strict=True):
            out[idx] = self._rows[int(s)][dst[idx]]
        return out

    def distances(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Pairwise distances ``d(i[r], j[r])``.

        Distances are taken as symmetric: rows are computed for the side with fewer rows still
        missing from the cache (ties: fewer unique values, then ``j``), so repeated queries
        against a fixed ground-truth set reuse the same rows. Neither method is exactly
        symmetric: ``|d(a, b) - d(b, a)|`` reaches about 0.7 % of the diameter on a bumpy
        642-vertex sphere, and shrinks with resolution.

        Args:
            i: ``[R]`` vertex indices.
            j: ``[R]`` vertex indices.

        Returns:
            ``[R]`` float64.
        """
        i = _as_sources(np.asarray(i).reshape(-1), self.n_verts)
        j = _as_sources(np.asarray(j).reshape(-1), self.n_verts)
        if i.shape != j.shape:
            raise ValueError(f"i and j must have the same length, got {len(i)} and {len(j)}")
        if len(i) == 0:
            return np.zeros(0, dtype=np.float64)
        if self._dist is not None:
            return np.asarray(self._dist[i, j], dtype=np.float64)
        ui, uj = np.unique(i), np.unique(j)
        cached = self.cached_sources()
        miss_i = sum(int(s) not in cached for s in ui)
        miss_j = sum(int(s) not in cached for s in uj)
        src, dst = (i, j) if (miss_i, len(ui)) < (miss_j, len(uj)) else (j, i)
        self._ensure(src)
        return self._gather(src, dst)

    def diameter(self, n_sweeps: int = 3) -> float:
        """Approximate geodesic diameter ``max_{a,b} d(a, b)`` (a lower bound, usually tight).

        With a ``.mat`` matrix this is its exact maximum. Otherwise it is found by repeated
        farthest-point sweeps: start at the vertex farthest (in space) from the centroid, jump to
        the vertex farthest in geodesic distance, and repeat ``n_sweeps`` times, keeping the
        largest distance seen. Each sweep costs one row. Infinite distances (across components)
        are ignored. The result is cached.

        Args:
            n_sweeps: number of farthest-point jumps (>= 1).

        Returns:
            The diameter estimate.
        """
        if self._diameter is not None:
            return self._diameter
        if self._dist is not None:
            d = self._dist[np.isfinite(self._dist)]
            self._diameter = float(d.max())
            return self._diameter
        center = self.verts.mean(axis=0)
        cur = int(np.argmax(np.linalg.norm(self.verts - center, axis=1)))
        best = 0.0
        for _ in range(max(1, int(n_sweeps))):
            row = self.rows(np.array([cur]))[0]
            row = np.where(np.isfinite(row), row, -np.inf)
            far = int(np.argmax(row))
            best = max(best, float(row[far]))
            if far == cur:
                break
            cur = far
        self._diameter = best
        return best
