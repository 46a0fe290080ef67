"""From a shape file to a cached ``SpectralShape``: validate, normalize, Laplacian, eigenbasis,
gradient operators and optional SHOT, in one place; whole datasets in parallel.
"""

from __future__ import annotations

import logging
import os
import zlib
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from rfmnet.errors import ConfigError, ShapeError, TooFewVerticesError
from rfmnet.geometry.cache import OperatorCache, cache_key
from rfmnet.geometry.checks import clean_shape, has_coincident_vertices
from rfmnet.geometry.eigen import eigendecomposition
from rfmnet.geometry.geodesics.heat import CLOUD_NEIGHBORS, MIN_CLOUD_POINTS
from rfmnet.geometry.io import read_shape
from rfmnet.geometry.laplacian import laplacian_and_mass
from rfmnet.geometry.normalize import normalize, surface_area
from rfmnet.geometry.shape import SpectralShape

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PreprocessConfig:
    """Options of the per-shape preprocessing (all part of the cache key).

    Attributes:
        k: eigenpairs to compute (the model may use fewer).
        components: ``error`` | ``largest`` | ``keep`` (see ``rfmnet.geometry.checks``).
        gradients: build the DiffusionNet gradient operators.
        shot: compute SHOT descriptors (partial-shape backbone).
        shot_radius: SHOT support radius on the unit-area shape.
        cloud_neighbors: neighbourhood size of point-cloud Laplacians and gradients.
        cloud_gradient: the edges of a point cloud's gradient operators: ``knn`` (the
            ``cloud_neighbors`` nearest points, as in DiffusionNet) or ``ring`` (the ring of each
            point's local Delaunay triangulation, the analogue of a mesh's 1-ring).
        mesh_normals: how a mesh's vertex normals (the tangent frames of the gradient
            operators) sum the face normals: ``unit`` (the reference DiffusionNet) or ``area``
            (this project's operators before 2026-12-18, which checkpoints without this option
            were trained with; see :func:`rfmnet.geometry.gradients.vertex_normals`).
        normalize: centre and scale to unit area (SPEC); off only for already normalized data.
        reference_area: with ``normalize``, scale by this area (as read) instead of the shape's
            own: the shape is centred and divided by ``sqrt(reference_area)``. A partial shape
            gets its full shape's area (:class:`rfmnet.data.shapeset.ShapeSet` sets it), so that
            it keeps its area fraction, as the partial ``k_M`` rule and SHOT's radius need (SPEC
            "Partial shapes"); ``None``: the shape's own area. Meshes only: a point cloud's area
            is an estimate from its points, which noise inflates (1.31-1.38 times the full
            shape's area on the partial scans of ``HUMANS_scan``, which keep 88-95 % of it), so
            a cloud is still scaled to unit area on its own.
        noise: robustness studies: Gaussian noise of standard deviation ``noise * sqrt(area)``
            added to every coordinate after normalization (seeded by the shape name and
            ``noise_seed``, so every run perturbs a shape the same way). Ground truth is
            unchanged (the vertices move, their indices do not).
        noise_seed: seed of that noise.
        as_cloud: drop the faces after normalization and treat the vertices as a point cloud
            (point-cloud targets for robustness studies).
    """

    k: int = 128
    components: str = "error"
    gradients: bool = True
    shot: bool = False
    shot_radius: float = 0.06
    cloud_neighbors: int = 30
    cloud_gradient: str = "knn"
    mesh_normals: str = "unit"
    normalize: bool = True
    reference_area: float | None = None
    noise: float = 0.0
    noise_seed: int = 0
    as_cloud: bool = False

    def __post_init__(self) -> None:
        from rfmnet.geometry.gradients import NORMAL_WEIGHTINGS

        for key, allowed in (
            ("cloud_gradient", ("knn", "ring")),
            ("mesh_normals", NORMAL_WEIGHTINGS),
        ):
            if getattr(self, key) not in allowed:
                raise ConfigError(
                    f"data.preprocess.{key}={getattr(self, key)!r}: use one of {allowed}"
                )


def preprocess_arrays(
    verts: np.ndarray, faces: np.ndarray, cfg: PreprocessConfig, name: str = "shape"
) -> SpectralShape:
    """Preprocess in-memory geometry (no caching).

    Args:
        verts: ``[V, 3]`` as read.
        faces: ``[F, 3]`` (empty for a point cloud).
        cfg: options.
        name: used in messages and stored in the shape.

    Returns:
        The preprocessed shape; its ``vertex_map`` relates input vertices to its vertices.

    Raises:
        ShapeError: the shape fails validation (see ``rfmnet.geometry.checks``), has no more
            vertices than ``cfg.k``, or its operators cannot be built.
    """
    clean = clean_shape(verts, faces, name=name, components=cfg.components)
    v, f = clean.verts, clean.faces
    _check_vertex_count(name, v, f, cfg)
    v, area = _placed(name, v, f, cfg)
    if cfg.as_cloud:
        f = np.zeros((0, 3), np.int64)
    L, mass = laplacian_and_mass(v, f, robust=clean.nonmanifold, n_neighbors=cfg.cloud_neighbors)
    evals, evecs = eigendecomposition(L, mass, cfg.k, name=name)
    grad_x, grad_y = _gradients(v, f, cfg)
    features = _features(v, f, cfg)
    return SpectralShape(
        name=name,
        verts=v.astype(np.float32),
        faces=f.astype(np.int64),
        mass=mass.astype(np.float32),
        evals=evals.astype(np.float32),
        evecs=evecs.astype(np.float32),
        gradX=grad_x,
        gradY=grad_y,
        area=float(area),
        vertex_map=clean.vertex_map,
        features=features,
        repairs=list(clean.notes),
    )


def _check_vertex_count(name: str, v: np.ndarray, f: np.ndarray, cfg: PreprocessConfig) -> None:
    """Raise unless the validated ``v [V, 3]`` are enough: a point cloud (no faces ``f``, or
    ``cfg.as_cloud``) needs ``MIN_CLOUD_POINTS``, and any shape more than ``cfg.k``."""
    if (len(f) == 0 or cfg.as_cloud) and len(v) < MIN_CLOUD_POINTS:
        need = max(MIN_CLOUD_POINTS, cfg.k + 1)
        raise TooFewVerticesError(
            f"{name}: point cloud of {len(v)} vertices (points) after validation; at least "
            f"{need} are needed: geodesic distances on a cloud use potpourri3d's "
            f"{CLOUD_NEIGHBORS} nearest neighbours per point (a fixed count, which "
            f"data.preprocess.cloud_neighbors={cfg.cloud_neighbors}, the Laplacian's, does not "
            f"change) and k={cfg.k} eigenpairs need more points than k (k=N sets "
            "data.preprocess.k); use a denser cloud or a mesh (a file with faces)",
            len(v),
            cfg.k,
        )
    if cfg.k >= len(v):  # before any operator: tiny inputs crash the Laplacian libraries
        raise TooFewVerticesError(
            f"{name}: has {len(v)} vertices after validation but k={cfg.k} eigenpairs were "
            f"requested; use k <= {len(v) - 1} (k=N, which sets data.preprocess.k) or a finer "
            "mesh",
            len(v),
            cfg.k,
        )


def _placed(
    name: str, v: np.ndarray, f: np.ndarray, cfg: PreprocessConfig
) -> tuple[np.ndarray, float]:
    """``(verts [V, 3], area)``: the vertices centred and scaled to unit area (with
    ``cfg.normalize``; ``area``: the area before, else 1; with ``cfg.reference_area``, scaled by
    that area instead), then with the seeded noise of ``cfg.noise``."""
    area = 1.0
    if cfg.normalize:
        v, area, _ = normalize(v, f, n_neighbors=cfg.cloud_neighbors)
        if cfg.reference_area is not None and len(f) > 0:  # a cloud's area is an estimate
            if not np.isfinite(cfg.reference_area) or cfg.reference_area <= 0:
                raise ShapeError(
                    f"{name}: reference_area={cfg.reference_area} must be a positive area"
                )
            v = v * np.sqrt(area / cfg.reference_area)
    if cfg.noise < 0:
        raise ShapeError(f"data.preprocess.noise={cfg.noise}: must be >= 0")
    if cfg.noise > 0:
        rng = np.random.default_rng([zlib.crc32(name.encode()), int(cfg.noise_seed)])
        scale = 1.0 if cfg.normalize else np.sqrt(surface_area(v, f))
        v = v + cfg.noise * scale * rng.standard_normal(v.shape)
    return v, area


def _gradients(v: np.ndarray, f: np.ndarray, cfg: PreprocessConfig) -> tuple:
    """``(gradX, gradY)``: the sparse ``[V, V]`` gradient operators (``cfg.gradients``), else
    ``(None, None)``."""
    if not cfg.gradients:
        return None, None
    from rfmnet.geometry.gradients import frames_and_gradients

    _, grad_x, grad_y = frames_and_gradients(
        v,
        f,
        k_neighbors=cfg.cloud_neighbors,
        cloud_edges=cfg.cloud_gradient,
        normal_weighting=cfg.mesh_normals,
    )
    return grad_x, grad_y


def _features(v: np.ndarray, f: np.ndarray, cfg: PreprocessConfig) -> dict:
    """The optional per-vertex features: ``{"shot": [V, D] float32}`` with ``cfg.shot``."""
    features = {}
    if cfg.shot:
        from rfmnet.geometry.shot import shot_descriptors

        features["shot"] = shot_descriptors(v, f, radius=cfg.shot_radius).astype(np.float32)
    return features


#: options added after cache format 2, with the value that reproduces the operators made before
#: them: left out of the key at that value, so the entries cached before stay valid
_KEYLESS_DEFAULTS = {"cloud_gradient": "knn", "mesh_normals": "area", "reference_area": None}

#: options that change nothing on a point cloud (left out of a cloud's key)
_MESH_ONLY = ("mesh_normals",)

#: options that change nothing on a file without faces (a mesh read ``as_cloud`` still has its
#: exact area when it is placed, so only a faceless file ignores them)
_FACES_ONLY = ("reference_area",)


def key_options(cfg: PreprocessConfig, cloud: bool = False, faceless: bool = False) -> dict:
    """The options that make a shape's cache key (:func:`rfmnet.geometry.cache.cache_key`).

    Args:
        cfg: options.
        cloud: the shape is a point cloud (no faces, or ``cfg.as_cloud``): mesh-only options
            are left out, so clouds share their cache entries across them.
        faceless: the file has no faces: ``reference_area`` is left out too.
    """
    opts = asdict(cfg)
    for name, value in _KEYLESS_DEFAULTS.items():
        dropped = (cloud and name in _MESH_ONLY) or (faceless and name in _FACES_ONLY)
        if name in opts and (opts[name] == value or dropped):
            del opts[name]
    return opts


def load_shape(
    path: str | os.PathLike, cfg: PreprocessConfig, cache: OperatorCache | None = None
) -> SpectralShape:
    """Read a shape file and preprocess it, through the cache when given.

    Args:
        path: ``.off`` / ``.ply`` / ``.obj`` file.
        cfg: options.
        cache: operator cache (``None``: no caching).
    """
    path = Path(path)
    verts, faces = read_shape(path)
    return preprocess_cached(verts, faces, cfg, cache, name=path.stem)


def preprocess_cached(
    verts: np.ndarray,
    faces: np.ndarray,
    cfg: PreprocessConfig,
    cache: OperatorCache | None = None,
    name: str = "shape",
) -> SpectralShape:
    """:func:`preprocess_arrays` through the operator cache (keyed by the raw geometry and
    ``cfg``).

    Args:
        verts: ``[V, 3]`` as read.
        faces: ``[F, 3]`` (empty for a point cloud).
        cfg: options.
        cache: operator cache (``None``: no caching).
        name: used in messages and stored in the shape (also on a cache hit).
    """
    cloud = cfg.as_cloud or len(faces) == 0
    options = key_options(cfg, cloud=cloud, faceless=len(faces) == 0)
    if len(faces) and has_coincident_vertices(verts):
        # before 2026-12-25 every coincident vertex of a mesh was merged: such a mesh's entries
        # from then hold other operators and must not be found
        options["coincident"] = "seams"
    key = cache_key(verts, faces, options)
    if cache is not None:
        shape = cache.load(key)
        if shape is not None:
            shape.name = name
            return shape
    shape = preprocess_arrays(verts, faces, cfg, name=name)
    if cache is not None:
        cache.save(key, shape)
    return shape


def _worker_init() -> None:
    # Ctrl-C reaches the whole process group: the parent stops the workers (preprocess_files
    # terminates its pool), so they ignore it instead of each printing a traceback.
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # One BLAS / torch thread per worker process: oversubscribed OpenBLAS threads spin and make
    # ARPACK several times slower.
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


def _load_one(args):  # (item, cfg, cache root)
    item, cfg, root = args
    if isinstance(item, tuple):  # in-memory geometry: (name, verts, faces)
        name, verts, faces = item
        return preprocess_cached(verts, faces, cfg, OperatorCache(root), name=name)
    return load_shape(item, cfg, OperatorCache(root))


def preprocess_files(
    items: list,
    cfg: PreprocessConfig | list[PreprocessConfig],
    cache: OperatorCache | None = None,
    n_workers: int | None = None,
    progress: bool = True,
    desc: str = "preprocessing",
) -> list[SpectralShape]:
    """Preprocess many shapes, in parallel processes (one per core by default), with a progress
    bar.

    An error in any shape, Ctrl-C, or SIGTERM under :func:`rfmnet.runtime.clean_shutdown`
    terminates the worker processes at once (no queued job runs on).

    Args:
        items: shape files (paths), or in-memory geometry as ``(name, verts [V, 3],
            faces [F, 3])`` tuples, or a mix.
        cfg: options, or one per item (e.g. the partial shapes' ``reference_area``).
        cache: operator cache; workers write entries, the results come back in order.
        n_workers: processes (default: all cores; 0 or 1: in this process).
        progress: show a tqdm bar.
        desc: bar label.

    Returns:
        Shapes in the order of ``items``.
    """
    from tqdm.auto import tqdm

    if n_workers is None:
        n_workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    n_workers = max(1, min(n_workers, len(items)))
    root = None if cache is None else cache.root
    items = [item if isinstance(item, tuple) else Path(item) for item in items]
    cfgs = cfg if isinstance(cfg, list) else [cfg] * len(items)
    if len(cfgs) != len(items):
        raise ValueError(f"{len(cfgs)} preprocessing configs for {len(items)} shapes")
    jobs = [(item, c, root) for item, c in zip(items, cfgs, strict=True)]
    bar = tqdm(total=len(items), desc=desc, disable=not progress or len(items) < 2, leave=False)
    try:
        if n_workers == 1:
            out = []
            for job in jobs:
                out.append(_load_one(job))
                bar.update()
            return out
        return _load_in_processes(jobs, n_workers, bar)
    finally:
        bar.close()


def _load_in_processes(jobs: list, n_workers: int, bar) -> list[SpectralShape]:
    """``_load_one`` over ``jobs`` in ``n_workers`` spawned processes, in order, updating the
    progress ``bar``; any error (or Ctrl-C, SIGTERM) terminates the workers at once."""
    import multiprocessing as mp

    from rfmnet.runtime import terminate_executor

    ctx = mp.get_context("spawn")
    pool = ProcessPoolExecutor(n_workers, mp_context=ctx, initializer=_worker_init)
    try:
        out = []
        for shape in pool.map(_load_one, jobs, chunksize=1):
            out.append(shape)
            bar.update()
    except BaseException:
        # an invalid shape, Ctrl-C or SIGTERM (rfmnet.runtime.clean_shutdown): stop the
        # workers now (a `with` block would wait for every job already queued)
        terminate_executor(pool)
        raise
    pool.shutdown()
    return out
