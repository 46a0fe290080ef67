"""Geodesic distances of one shape for evaluation: computed in batches, cached, or read from
``dist/*.mat``.

Evaluation needs ``d_N(i, j)`` only for the vertices that a map or a ground truth touches, so
distances are computed as *rows* (all distances from one source vertex), as many rows at once as
are missing, never as a full ``V x V`` matrix unless every row is asked for.

Methods (``method=``):

* ``"heat"``: the heat method of Crane et al. with geometry-central's constants, many sources
  per solve (:mod:`rfmnet.geometry.geodesics.heat`): on meshes on their intrinsic Delaunay
  triangulation (the robust variant of potpourri3d's ``MeshHeatMethodDistanceSolver``, equal to
  it to 1e-14), on point clouds on the tufted cover of their local triangulations (potpourri3d's
  ``PointCloudHeatSolver``). On a unit-radius icosphere with 642 vertices the largest error
  against the great-circle distance is about 0.05 (1.6 % of pi).
* ``"exact"``: first-order fast marching on the triangle mesh (potpourri3d
  ``MeshFastMarchingDistanceSolver``), one source at a time. It is not exact -- it overestimates
  slightly, with errors comparable to the heat method's on fine meshes -- but it is a different,
  consistent algorithm that needs no diffusion time and never smooths sharp features. It needs
  faces and a manifold mesh; point clouds must use ``"heat"`` (or a precomputed ``dist/*.mat``).

Distances between different connected components of a mesh are ``inf`` with either method (the
heat method would otherwise return meaningless finite values there); a warning names the fix.

Notation: ``V`` vertices, ``F`` faces, ``S`` source vertices, ``R`` query pairs.
"""

from __future__ import annotations

import hashlib
import io
import logging
import os
import time
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rfmnet.atomic import atomic_write_bytes
from rfmnet.errors import ConfigError, ShapeError
from rfmnet.geometry.geodesics.matfile import load_dist_mat, mesh_components

log = logging.getLogger(__name__)

METHODS = ("heat", "exact")
_CACHE_FORMAT = "rfmnet-geodesic-rows-v2"  # v2: batched heat solver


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


def make_solver(
    verts: np.ndarray, faces: np.ndarray, method: str = "heat"
) -> Callable[[np.ndarray], np.ndarray]:
    """Build the per-shape solver once and return a function ``sources [S] -> rows [S, V]``.

    ``"heat"`` solves its sources in blocks (:class:`~rfmnet.geometry.geodesics.heat.HeatSolver`:
    one factorization, ``[V, block]`` right-hand sides); ``"exact"`` (fast marching) solves them
    one by one.

    Args:
        verts: ``[V, 3]`` coordinates.
        faces: ``[F, 3]`` triangles; empty ``[0, 3]`` for a point cloud.
        method: ``"heat"`` or ``"exact"`` (fast marching; meshes only).

    Returns:
        ``solve(sources, dtype=float64) -> [S, V]`` distances; ``inf`` across mesh components.

    Raises:
        ConfigError: unknown method, or ``"exact"`` on a point cloud.
        ShapeError: the solver cannot be built on this shape (for example a non-manifold mesh
            with fast marching).
    """
    verts, faces = _as_inputs(verts, faces)
    _check_method(method, faces)
    n = len(verts)
    hint = " (try method='heat', which tolerates non-manifold meshes)" * (method == "exact")
    raw = _raw_solver(verts, faces, method, hint)
    labels = _component_labels(n, faces)

    def solve(sources: np.ndarray, dtype: np.dtype = np.float64) -> np.ndarray:
        sources = np.asarray(sources, dtype=np.int64)
        try:
            d = np.asarray(raw(sources, dtype), dtype=dtype).reshape(len(sources), n)
        except RuntimeError as exc:  # e.g. fast marching on a non-manifold mesh
            raise ShapeError(f"the {method!r} geodesic solver failed: {exc}{hint}") from exc
        if labels is not None:
            d[labels[sources][:, None] != labels[None, :]] = np.inf
        bad = np.isnan(d).any(axis=1)
        if bad.any():
            raise ShapeError(
                f"the {method!r} geodesic solver returned NaN distances from vertex "
                f"{int(sources[np.argmax(bad)])}; the shape may have degenerate faces or "
                "duplicate points -- clean it first"
            )
        return d

    return solve


def _raw_solver(
    verts: np.ndarray, faces: np.ndarray, method: str, hint: str
) -> Callable[[np.ndarray, np.dtype], np.ndarray]:
    """The unchecked solver of a checked shape: ``raw(sources [S], dtype) -> [S, V]`` (no
    component masking, no NaN check).

    Raises:
        ShapeError: the solver cannot be built on this shape (``hint`` appended).
    """
    import potpourri3d as pp3d

    from rfmnet.geometry.geodesics import heat
    from rfmnet.geometry.topology import has_nonmanifold_edges

    n = len(verts)
    try:
        if method == "heat" and len(faces) and has_nonmanifold_edges(faces, n):
            # an edge with 3+ faces: potpourri3d's per-source solver (its tufted cover glues
            # such edges in another order, and on a fin of obtuse triangles only its result is
            # right: 2.27 against 2.24 along the fin, ours 0.25; tests/geometry)
            per_row = pp3d.MeshHeatMethodDistanceSolver(verts, faces)

            def raw(sources: np.ndarray, dtype) -> np.ndarray:
                return np.stack([per_row.compute_distance(int(s)) for s in sources]).astype(dtype)

        elif method == "heat":
            solver = heat.mesh_solver(verts, faces) if len(faces) else heat.cloud_solver(verts)

            def raw(sources: np.ndarray, dtype) -> np.ndarray:
                return solver.rows(sources, dtype)

        else:
            fmm = pp3d.MeshFastMarchingDistanceSolver(verts, faces)

            def raw(sources: np.ndarray, dtype) -> np.ndarray:
                out = np.empty((len(sources), n), dtype=dtype)
                for k, s in enumerate(sources):
                    out[k] = fmm.compute_distance([[(int(s), [])]])
                return out

    except (RuntimeError, ValueError) as exc:
        raise ShapeError(
            f"cannot build the {method!r} geodesic solver on this shape: {exc}{hint}"
        ) from exc
    return raw


def _component_labels(n: int, faces: np.ndarray) -> np.ndarray | None:
    """``[V]`` connected-component label of every vertex of a mesh with several components
    (a warning names the fix), ``None`` for one component or a point cloud."""
    if not len(faces):
        return None
    labels = mesh_components(n, faces)
    n_comp = int(labels.max()) + 1
    if n_comp <= 1:
        return None
    log.warning(
        "mesh has %d connected components (or unreferenced vertices); geodesic distances "
        "between them are set to inf. Pass data.preprocess.components=largest to keep "
        "the largest one.",
        n_comp,
    )
    return labels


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
    if len(sources) == 0:
        return np.empty((0, len(verts)), dtype=np.float64)
    return make_solver(verts, faces, method)(sources)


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


class GeodesicOracle:
    """Geodesic distances on one shape, computed on demand and cached.

    Rows come from a precomputed ``dist/*.mat`` matrix when one is given, otherwise from
    :func:`make_solver`, all missing rows of a request in one batched solve. Rows are kept as
    float32 (relative rounding ~6e-8, far below the discretization error) in one table, in
    memory and, with ``cache_dir``, in one ``.npz`` file per shape (named by
    :func:`shape_cache_key`, so a changed mesh or method never reuses stale rows). The disk file
    is rewritten atomically, merged with what another process may have written meanwhile,
    whenever new rows were computed. A truncated or corrupt cache file is ignored with a warning
    and overwritten.

    Pass the unit-area shape: the ``.mat`` files of the benchmarks hold distances of the
    unit-area shape, and computed rows must agree with them. A ``.mat`` matrix is validated
    when loaded (:func:`load_dist_mat`, with this shape's components); its scale is judged by
    the caller (:func:`dist_mat_scale`, as ``ShapeSet.oracle`` does).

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
            self._dist = load_dist_mat(dist_mat_path, self.n_verts, self.faces)
        else:
            _check_method(method, self.faces)
        self.cache_dir = None if cache_dir is None else Path(cache_dir)
        self._table = np.zeros((0, self.n_verts), dtype=np.float32)  # [rows, V]
        self._row_of = np.full(self.n_verts, -1, dtype=np.int64)  # [V] row of each source
        self._solver: Callable[[np.ndarray], np.ndarray] | None = None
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

    def _read_disk(self) -> tuple[np.ndarray, np.ndarray]:
        """``(sources [S], rows [S, V] float32)`` of the cache file (empty if none or corrupt)."""
        empty = (np.zeros(0, np.int64), np.zeros((0, self.n_verts), np.float32))
        path = self.cache_path
        if path is None or not path.is_file():
            return empty
        try:
            with np.load(path, allow_pickle=False) as z:
                sources = np.asarray(z["sources"], dtype=np.int64)
                rows = np.asarray(z["rows"], dtype=np.float32)
                fmt = str(z["format"])
            ok = (
                fmt == _CACHE_FORMAT
                and sources.ndim == 1
                and rows.shape == (len(sources), self.n_verts)
                and (len(sources) == 0 or (sources.min() >= 0 and sources.max() < self.n_verts))
                and len(np.unique(sources)) == len(sources)
                and not np.isnan(rows).any()
            )
            if not ok:
                raise ValueError(f"unexpected contents (rows {rows.shape}, V={self.n_verts})")
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            log.warning("geodesic cache %s is corrupt (%s); recomputing its rows", path, exc)
            return empty
        return sources, rows

    def _add(self, sources: np.ndarray, rows: np.ndarray) -> None:
        """Store rows ``[S, V]`` of sources not stored yet (others are ignored)."""
        new = self._row_of[sources] < 0
        if not new.any():
            return
        sources, rows = sources[new], rows[new]
        first = len(self._table)
        self._table = np.concatenate([self._table, rows.astype(np.float32)])
        self._row_of[sources] = first + np.arange(len(sources))

    def _load_disk_once(self) -> None:
        if self._disk_loaded:
            return
        self._disk_loaded = True
        self._add(*self._read_disk())

    def _write_disk(self) -> None:
        path = self.cache_path
        if path is None:
            return
        self._add(*self._read_disk())  # keep rows another process added meanwhile
        sources = np.flatnonzero(self._row_of >= 0)
        buf = io.BytesIO()
        np.savez(
            buf,
            sources=sources,
            rows=self._table[self._row_of[sources]],
            format=np.array(_CACHE_FORMAT),
        )
        atomic_write_bytes(path, buf.getvalue())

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
        return self._table[self._row_of[sources]].astype(np.float64)

    def all_rows(self) -> np.ndarray:
        """The full ``[V, V]`` float32 matrix (every missing row computed in one go)."""
        if self._dist is not None:
            return np.asarray(self._dist, dtype=np.float32)
        everything = np.arange(self.n_verts)
        self._ensure(everything)
        return self._table[self._row_of[everything]]

    def _ensure(self, sources: np.ndarray) -> None:
        """Compute (and cache) the rows of ``sources [S]`` that are not cached yet."""
        self._load_disk_once()
        missing = np.unique(sources[self._row_of[sources] < 0])
        if len(missing) == 0:
            return
        t0 = time.perf_counter()
        if self._solver is None:
            self._solver = make_solver(self.verts, self.faces, self.method)
        self._add(missing, self._solver(missing, np.float32))
        self.n_computed += len(missing)
        log.debug(
            "%d geodesic rows (%s, V=%d) in %.2f s",
            len(missing),
            self.method,
            self.n_verts,
            time.perf_counter() - t0,
        )
        self._write_disk()

    def distances(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Pairwise distances ``d(i[r], j[r])``.

        Distances are read from the rows of ``j`` (``d(j[r], i[r])``), the missing ones computed
        in one batch, unless only the rows of ``i`` are all available. Evaluation passes the
        ground-truth vertices as ``j``, a set that repeats across the pairs of a target shape,
        so every shape's rows are computed once and the cache file written once (choosing the
        side with fewer missing rows made every pair add a few rows and rewrite the whole
        file), and a ``.mat`` matrix is read the same way as computed rows. Neither method is
        exactly symmetric: ``|d(a, b) - d(b, a)|`` reaches about 0.7 % of the diameter on a bumpy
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
            return np.asarray(self._dist[j, i], dtype=np.float64)
        self._load_disk_once()
        only_i = (self._row_of[j] < 0).any() and (self._row_of[i] >= 0).all()
        src, dst = (i, j) if only_i else (j, i)
        self._ensure(src)
        return self._table[self._row_of[src], dst].astype(np.float64)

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
