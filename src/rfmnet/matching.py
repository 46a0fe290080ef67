"""Matching two shape files with a trained checkpoint, no dataset folder needed.

The library layer under ``match.py`` (:mod:`rfmnet.cli.match` reads its Hydra config)::

    from rfmnet.matching import match_shapes

    result = match_shapes("a.off", "b.ply", "outputs/.../last.ckpt", "match_out")
    result["p2p"]  # [V_src] 0-based target vertex (target file order) per source-file vertex

The inputs (OFF / PLY / OBJ; a file without faces is a point cloud) are preprocessed with the
checkpoint's own preprocessing (its stored ``data.preprocess``: eigenpairs, point-cloud
neighbours...; the robustness-study perturbations ``noise`` and ``as_cloud`` are switched off),
which centres and scales each shape to unit area, so any placement and scale works. The input
files are only read; operators are cached in ``cache_dir`` (the project's operator cache), never
beside the inputs.

Written into ``out_dir``:

- ``p2p.txt``: one line per vertex of the source file, in its order (all of them, also those that
  validation merged or dropped), the 1-based index of the matched vertex in the target file's
  order. A merged duplicate gets its representative's match; a vertex that validation dropped
  (used by no face, or outside the kept component) gets the match of the nearest kept vertex.
- ``C.txt``: the model's functional map ``C [kx, ky]`` (``np.savetxt``) in the predictor's
  convention: it maps coefficients on the target's eigenbasis to coefficients on the source's,
  ``f_src = C f_tgt`` (so ``Phi_src ~ Pi Phi_tgt C^T``, with ``Pi`` the source-to-target
  pointwise map), the eigenbases of the preprocessed shapes. A refinement (``refine=zoomout``)
  changes ``p2p``, not this ``C``.
- ``transfer.png``: the color-transfer figure of eval.py
  (:func:`rfmnet.viz.color_transfer.plot_color_transfer`).
- ``tgt_colored.ply`` / ``src_colored.ply``: the input geometry as read (coordinates, vertex
  order and faces of the files) colored by a smooth function of the target's normalized
  coordinates (:func:`~rfmnet.viz.color_transfer.vertex_colors`), the source with the colors of
  its matched target vertices.
- ``summary.json``: inputs, vertex counts, checkpoint, per-stage wall times.

Notation: ``V_src`` / ``V_tgt`` vertices in the files, ``m`` / ``n`` after validation.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from rfmnet.atomic import atomic_write_text
from rfmnet.data.rotate import turned, up_rotation
from rfmnet.errors import ConfigError, ShapeError, TooFewVerticesError
from rfmnet.geometry.geodesics.heat import MIN_CLOUD_POINTS
from rfmnet.geometry.preprocess import PreprocessConfig

log = logging.getLogger(__name__)

__all__ = [
    "OUTPUT_FILES",
    "aligned_to",
    "check_out_dir",
    "checkpoint_preprocessing",
    "fill_vertex_map",
    "input_order",
    "load_checkpoint",
    "match_shapes",
]

OUTPUT_FILES = (
    "p2p.txt",
    "C.txt",
    "transfer.png",
    "src_colored.ply",
    "tgt_colored.ply",
    "summary.json",
)
#: preprocessing options of robustness studies: perturbations, never applied to a user's shapes
_STUDY_ONLY = {"noise": 0.0, "as_cloud": False}


def match_shapes(
    src_path: str | os.PathLike,
    tgt_path: str | os.PathLike,
    ckpt_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    refine: str | None = None,
    marginals: str | None = None,
    zoomout: Mapping | None = None,
    tta: Mapping | None = None,
    components: str | None = None,
    cache_dir: str | os.PathLike | None = None,
    own_dir: bool = False,
    up: str = "z",
    orient: Mapping | None = None,
) -> dict:
    """Match ``src_path`` to ``tgt_path`` with a checkpoint and write the result files.

    Args:
        src_path: source shape file (``.off`` / ``.ply`` / ``.obj``).
        tgt_path: target shape file (may be the same file).
        ckpt_path: a Lightning checkpoint of this project, or a shipped name, ``"pretrained"``
            or ``"pretrained_scan"`` (:func:`rfmnet.pretrained.resolve_checkpoint`).
        out_dir: where the files go: a folder that does not exist yet or is empty.
        refine: ``None`` | ``"zoomout"`` | ``"mwp"`` (:func:`rfmnet.fmap.refine.refine_map`), or
            ``"tta"``: adapt a copy of the model to the pair first
            (:mod:`rfmnet.lit.adapt`; the checkpoint is not modified), then refine with
            ``tta["then"]``.
        marginals: the Sinkhorn marginals, ``uniform`` | ``area``; ``None`` or
            ``"checkpoint"``: the checkpoint's own (:func:`rfmnet.lit.predict.set_marginals`).
        zoomout: ``{"k_start", "step"}`` of ``refine="zoomout"``; ``None`` values: the
            checkpoint's.
        tta: :class:`~rfmnet.lit.adapt.TTAConfig` fields of ``refine="tta"`` (``None``: the
            defaults).
        components: meshes with several connected components: ``error`` | ``largest`` |
            ``keep``; ``None``: the checkpoint's setting.
        cache_dir: operator cache folder; ``"default"``: ``$RFMNET_CACHE`` or
            ``~/.cache/rfmnet/operators``; ``None``: no cache.
        own_dir: ``out_dir`` was made for this run (``match.py``'s Hydra run dir, which holds
            Hydra's own files): skip the emptiness check.
        up: the axis both shapes stand along (``x`` | ``y`` | ``z``, or ``-x`` ...): the model
            sees them turned so that it is ``+z``, the training bodies' up
            (:func:`rfmnet.data.rotate.up_rotation`). It matters to models that read the
            coordinates (``pretrained_scan``); HKS, WKS and SHOT do not change.
        orient: ``{"axis", "angles", "frame", "points"}``: turn the source (after ``up``) and
            (``frame``, default true) the target by the best of ``angles`` turns about ``axis``,
            judged by the Eq. 7 loss of their map, on ``points`` points of each shape together
            (missing: 1,000; ``None``: the source first, then both, on every vertex;
            :mod:`rfmnet.lit.orient`), for shapes facing different ways or not the training
            bodies' way; ``None``: off.

    Returns:
        The summary (as written to ``summary.json``) with ``p2p`` ``[V_src]`` int64 (0-based
        target-file vertex per source-file vertex) and ``C`` ``[kx, ky]`` added.

    Raises:
        ShapeError: an input is missing, unreadable or cannot be preprocessed (names the file).
        ConfigError: ``out_dir`` is a non-empty folder, a file, or the checkpoint is unusable.
    """
    from rfmnet.fmap.sinkhorn import check_marginals
    from rfmnet.lit.predict import set_marginals

    tta_cfg = _tta_config(refine, tta)
    turn = up_rotation(up)  # before any work
    if marginals not in (None, "checkpoint"):
        check_marginals(marginals)  # before any work
    out_dir = Path(out_dir)
    if not own_dir:
        check_out_dir(out_dir)
    src, tgt = Path(src_path), Path(tgt_path)
    same = _same_file(src, tgt)
    times: dict[str, float] = {}
    start = time.perf_counter()

    ckpt = _resolve(ckpt_path)  # ckpt_path=pretrained without the file: before any work
    raw_x, raw_y = _read_pair(src, tgt, same, times)
    with _stage(times, "load_checkpoint", "load checkpoint"):
        model = load_checkpoint(ckpt)
        marginals = set_marginals(model, marginals)
        cfg = checkpoint_preprocessing(model, components=components)
    x, y = _preprocess_pair(src, tgt, raw_x, raw_y, cfg, _cache(cache_dir), same, times)
    if not np.array_equal(turn, np.eye(3)):  # the centred shapes, turned so that up is +z
        x = turned(x, turn)
        y = x if same else turned(y, turn)
    searched = inputs = None
    if orient is not None and not same:
        x, y, searched, inputs = _oriented(model, x, y, orient, times)
    model, p2p, C, losses = _predict(model, x, y, same, refine, zoomout, tta_cfg, times, inputs)

    # [V_src] target-file vertex of every source-file vertex
    p2p_files = input_order(y.vertex_map, len(raw_y[0]))[p2p[fill_vertex_map(raw_x, x)]]
    summary = {
        "src": _describe(src, raw_x, x),
        "tgt": _describe(tgt, raw_y, y),
        "same_file": same,
        "ckpt_path": str(ckpt_path),
        "checkpoint": str(Path(ckpt).resolve()),
        "model": {
            "k": model.k,
            "feature": model.feature,
            "fmap": model.fmap_name,
            "marginals": marginals,
        },
        "preprocess": asdict(cfg),
        "up": str(up),
        "orient": searched,
        "refine": "tta" if tta_cfg is not None else refine,
        "C_shape": list(C.shape),
    }
    if tta_cfg is not None:
        summary["tta"] = {**asdict(tta_cfg), "losses": losses}
    created = not out_dir.exists()
    try:
        with _stage(times, "write"):
            out_dir.mkdir(parents=True, exist_ok=True)
            _write_outputs(out_dir, src, tgt, raw_x, raw_y, x, y, p2p, p2p_files, C)
        _write_summary(out_dir, summary, times, time.perf_counter() - start)
    except OSError as exc:  # a full disk, a read-only folder: no half set of results
        _remove_outputs(out_dir, created)
        raise ConfigError(
            f"could not write the results into {out_dir} ({exc.strerror or exc}); nothing was "
            "left there: free space there or pass another out=DIR"
        ) from exc
    return {**summary, "p2p": p2p_files, "C": C}


def _remove_outputs(out_dir: Path, created: bool) -> None:
    """Remove the result files a failed write left in ``out_dir`` (new or empty before, so they
    are all ours), and the folder itself when this run created it."""
    for name in (*OUTPUT_FILES, "summary.json"):
        with contextlib.suppress(OSError):
            (out_dir / name).unlink(missing_ok=True)
    if created:
        with contextlib.suppress(OSError):
            out_dir.rmdir()


def _tta_config(refine: str | None, tta: Mapping | None):
    """The :class:`~rfmnet.lit.adapt.TTAConfig` of ``refine="tta"``, else ``None`` (``refine``
    checked: a :class:`ConfigError` lists the refinements and ``tta``)."""
    from rfmnet.fmap.refine import check_refinement
    from rfmnet.lit.adapt import TTAConfig

    tta_cfg = TTAConfig.from_mapping(tta) if refine == "tta" else None
    if tta_cfg is None:
        try:
            check_refinement(refine)
        except ConfigError as exc:
            raise ConfigError(f"{exc} or tta") from exc
    return tta_cfg


def _predict(
    model, x, y, same: bool, refine, zoomout, tta_cfg, times: dict[str, float], inputs=None
):
    """``(model, p2p [m], C [kx, ky], losses)`` of the pair: the model (adapted to the pair first
    when ``tta_cfg`` is given, then refined with ``tta_cfg.then``; ``losses``: its per-step
    losses, else ``None``), the features of the same file computed once. ``inputs``: the pair's
    tensors with their learned features, as the orientation search scored them (used unless
    the model is adapted, which changes the features)."""
    from rfmnet.lit.predict import shape_inputs

    losses = None
    if tta_cfg is not None:
        with _stage(times, "tta", f"test-time adaptation ({tta_cfg.steps} steps)"):
            model, losses = _adapted(model, x, y, tta_cfg)
        refine, inputs = tta_cfg.then, None
    if inputs is not None:
        tx, ty = inputs
    else:
        with _stage(times, "features"):
            tx = shape_inputs(model, x)
            ty = tx if same else shape_inputs(model, y)
    with _stage(times, "map"):
        p2p, C = model.predict_map({"x": tx, "y": ty, "index": (0, 0)}, refine, dict(zoomout or {}))
    return model, p2p, C, losses


def _oriented(model, x, y, orient: Mapping, times: dict[str, float]) -> tuple:
    """``(x turned, y turned, record, (tx, ty))``: both shapes turned by the orientation search's
    choice (``y`` as given without its frame stage) and their tensors with the learned features
    of the chosen turn (the map is made from them: no forward pass more)."""
    from rfmnet.lit.orient import DEFAULT_POINTS, search_orientation
    from rfmnet.lit.predict import model_tensors, shape_inputs

    n = int(orient.get("angles", 16))
    frame = bool(orient.get("frame", True))
    points = orient.get("points", DEFAULT_POINTS)
    if points is not None:
        stages = f"{n} x {n if frame else 1} turns on {points} points"
    else:
        stages = f"{n} turns" + (f" + {n} for the frame" if frame else "")
    with _stage(times, "orient", f"orientation search ({stages})"):
        # two stages: the target's features once for the first, the source's for every turn
        tx, ty = model_tensors(model, x), shape_inputs(model, y)
        R_x, R_y, record, tx, ty = search_orientation(
            model, tx, ty, orient.get("axis", "z"), n, frame, points
        )
    log.info(
        "orientation search: source turned by %g degrees%s",
        record["angle"],
        f", then both by {record['frame']:g}" if frame else "",
    )
    return turned(x, R_x), (turned(y, R_y) if frame else y), record, (tx, ty)


def _adapted(model, x, y, cfg) -> tuple:
    """``(adapted copy, per-step losses)`` of ``model`` on the pair, both directions in turn."""
    from rfmnet.lit.adapt import adapt
    from rfmnet.lit.predict import model_tensors

    tx = model_tensors(model, x)
    ty = tx if y is x else model_tensors(model, y)
    pairs = [(tx, ty)] if y is x else [(tx, ty), (ty, tx)]
    adapted = adapt(model, pairs, cfg, label="pair", log_steps=True)
    return adapted.model, [round(v, 6) for v in adapted.losses]


# ------------------------------------------------------------------ checkpoint


def load_checkpoint(path: str | os.PathLike):
    """:func:`rfmnet.lit.predict.load_model`: a one-line :class:`ConfigError` for a missing,
    unreadable or refused file."""
    from rfmnet.lit.predict import load_model

    return load_model(path)


def checkpoint_preprocessing(model, components: str | None = None) -> PreprocessConfig:
    """The preprocessing the checkpoint's model was trained with: its stored data config
    through :func:`rfmnet.evaluation.data_for_model` and
    :func:`rfmnet.data.datamodule.preprocess_config` (what evaluating the checkpoint uses),
    without the robustness-study perturbations (``noise``, ``as_cloud``).

    Args:
        model: a loaded ``RFMNetModule``.
        components: overrides the stored ``components`` policy when given.
    """
    from omegaconf import OmegaConf

    from rfmnet.data.datamodule import preprocess_config
    from rfmnet.evaluation import data_for_model

    stored = (model.hparams.get("config") or {}).get("data")
    if stored and "preprocess" in stored:
        data = data_for_model(OmegaConf.create(stored), model)
        pre = OmegaConf.to_container(data.preprocess, resolve=True)
        cfg = preprocess_config(pre, int(data.k), str(data.feature))
    else:
        log.warning(
            "the checkpoint stores no data config; default preprocessing with k=%d", model.k
        )
        cfg = preprocess_config({}, model.k, model.feature)
    changed = {key: value for key, value in _STUDY_ONLY.items() if getattr(cfg, key) != value}
    if changed:
        log.info("the checkpoint's data perturbed its shapes (%s); matching without", changed)
    cfg = replace(cfg, **_STUDY_ONLY)
    return cfg if components is None else replace(cfg, components=str(components))


def _resolve(ckpt_path: str | os.PathLike) -> str:
    from rfmnet.pretrained import resolve_checkpoint

    return resolve_checkpoint(ckpt_path)


# ------------------------------------------------------------------ shapes


def _read(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``verts [V, 3]``, ``faces [F, 3]`` of a file (``ShapeReadError`` naming it)."""
    from rfmnet.geometry.io import read_shape

    verts, faces = read_shape(path)
    kind = f"{len(faces)} faces" if len(faces) else "no faces: a point cloud"
    log.info("%s: %d vertices, %s", path, len(verts), kind)
    return verts, faces


def _read_pair(src: Path, tgt: Path, same: bool, times: dict[str, float]) -> tuple:
    """``(raw_x, raw_y)``: ``(verts [V, 3], faces [F, 3])`` of both files (the same file read
    once)."""
    with _stage(times, "read"):
        raw_x = _read(src)
        raw_y = raw_x if same else _read(tgt)
    return raw_x, raw_y


def _preprocess_pair(src: Path, tgt: Path, raw_x, raw_y, cfg, cache, same: bool, times) -> tuple:
    """``(x, y)``: the preprocessed shapes of both files (the source's reused for the same
    file)."""
    with _stage(times, "preprocess_src", f"preprocess source {src.name}"):
        x = _preprocess(src, raw_x, cfg, cache)
    if same:
        log.info("the target is the source file: its preprocessing and features are reused")
        return x, x
    with _stage(times, "preprocess_tgt", f"preprocess target {tgt.name}"):
        y = _preprocess(tgt, raw_y, cfg, cache)
    return x, y


def _preprocess(path: Path, raw, cfg: PreprocessConfig, cache):
    """The preprocessed shape of a file's geometry; a :class:`ShapeError` names the file."""
    from rfmnet.geometry.preprocess import preprocess_cached

    try:
        shape = preprocess_cached(raw[0], raw[1], cfg, cache, name=str(path))
    except TooFewVerticesError as exc:  # k is the checkpoint's here, not an option
        raise TooFewVerticesError(
            f"{path}: has {exc.n_verts} points after validation, but the checkpoint's model "
            f"uses k={exc.k} eigenpairs and needs more than that (a point cloud: at least "
            f"{MIN_CLOUD_POINTS}): use a finer mesh or a denser cloud, or a checkpoint trained "
            "with a smaller k (python train.py k=N)",
            exc.n_verts,
            exc.k,
        ) from None
    except ShapeError as exc:
        if str(path) in str(exc):
            raise
        raise type(exc)(f"{path}: {exc}") from exc
    shape.name = path.stem
    return shape


def _cache(cache_dir):
    from rfmnet.geometry.cache import OperatorCache, default_cache_dir

    if cache_dir is None:
        return None
    return OperatorCache(default_cache_dir() if str(cache_dir) == "default" else cache_dir)


def _same_file(a: Path, b: Path) -> bool:
    try:
        return a.samefile(b)
    except OSError:  # a missing file: reading it says so
        return False


def fill_vertex_map(raw: tuple[np.ndarray, np.ndarray], shape) -> np.ndarray:
    """``[V_in]`` preprocessed vertex of every input vertex: the shape's ``vertex_map``, with
    each vertex that validation dropped (``-1``) sent to the vertex of its nearest kept input
    vertex (input coordinates).

    Args:
        raw: ``(verts [V_in, 3], faces)`` as read.
        shape: its preprocessed ``SpectralShape``.
    """
    from scipy.spatial import cKDTree

    verts = raw[0]
    vmap = shape.vertex_map
    if vmap is None:
        return np.arange(len(verts), dtype=np.int64)
    vmap = np.asarray(vmap, np.int64).copy()
    dropped = vmap < 0
    if dropped.any():
        kept = np.flatnonzero(~dropped)
        _, nearest = cKDTree(verts[kept]).query(verts[dropped], k=1)
        vmap[dropped] = vmap[kept[nearest]]
    return vmap


def input_order(vertex_map: np.ndarray | None, n_in: int) -> np.ndarray:
    """``[n]`` input-file index of every preprocessed vertex (the first input vertex that maps
    to it, i.e. the representative of merged duplicates).

    Args:
        vertex_map: ``[V_in]`` preprocessed index of every input vertex (``-1``: dropped), or
            ``None`` (identity).
        n_in: input vertices ``V_in``.
    """
    if vertex_map is None:
        return np.arange(n_in, dtype=np.int64)
    vmap = np.asarray(vertex_map, np.int64)
    out = np.full(int(vmap.max()) + 1, -1, np.int64)
    idx = np.flatnonzero(vmap >= 0)[::-1]  # last first: the first occurrence is written last
    out[vmap[idx]] = idx
    return out


def _describe(path: Path, raw, shape) -> dict:
    return {
        "path": str(path.resolve()),
        "vertices": len(raw[0]),
        "faces": len(raw[1]),
        "vertices_used": shape.n_verts,
        "point_cloud": bool(shape.is_cloud),
    }


# ------------------------------------------------------------------ outputs


def check_out_dir(out_dir: str | os.PathLike) -> Path:
    """``out_dir`` as a ``Path`` if it is a new or empty folder (created only when the results
    are written).

    Raises:
        ConfigError: ``out_dir`` is a file, or a folder with anything in it.
    """
    out_dir = Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError(f"out={out_dir} is a file; pass a new or empty folder")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        raise ConfigError(
            f"out={out_dir} is a folder with files in it; matching writes only into a new or "
            "empty folder: pass another out=DIR (or leave out= for a fresh run folder)"
        )
    return out_dir


def _write_outputs(out_dir, src, tgt, raw_x, raw_y, x, y, p2p, p2p_files, C) -> None:
    """The map files, the figure and the colored PLY pair.

    Args:
        p2p: ``[m]`` target vertex (preprocessed) of every preprocessed source vertex.
        p2p_files: ``[V_src]`` the same in the files' vertex orders.
        C: ``[kx, ky]``.
    """
    from rfmnet.geometry.io import write_ply
    from rfmnet.viz.color_transfer import plot_color_transfer, vertex_colors

    atomic_write_text(out_dir / "p2p.txt", "".join(f"{i + 1}\n" for i in p2p_files))
    _savetxt(out_dir / "C.txt", C)
    title = f"{src.name} -> {tgt.name} (color transfer)"
    plot_color_transfer(out_dir / "transfer.png", aligned_to(x, y, p2p), y, p2p, title=title)
    colors_y = vertex_colors(np.asarray(y.verts, np.float64))  # [n, 3]
    full_y = fill_vertex_map(raw_y, y)
    write_ply(out_dir / "tgt_colored.ply", raw_y[0], raw_y[1], colors_y[full_y])
    write_ply(out_dir / "src_colored.ply", raw_x[0], raw_x[1], colors_y[full_y[p2p_files]])


def _write_summary(out_dir: Path, summary: dict, times: dict[str, float], total: float) -> None:
    """Add the stage times, the total and the output list to ``summary`` (in place) and write it
    as ``summary.json``."""
    summary["times_s"] = {key: round(seconds, 4) for key, seconds in times.items()}
    summary["total_s"] = round(total, 4)
    summary["outputs"] = list(OUTPUT_FILES)
    atomic_write_text(out_dir / "summary.json", json.dumps(summary, indent=1) + "\n")
    log.info("%-32s %7.2f s; results in %s", "total", total, out_dir)


def aligned_to(x, y, p2p: np.ndarray):
    """A copy of shape ``x`` rotated onto ``y`` through the map (for figures: inputs in any
    orientation show the same side in both panels).

    The rotation is the mass-weighted Kabsch fit (no reflection) of ``x.verts`` to their matched
    vertices ``y.verts[p2p]``; both shapes are centred by preprocessing.

    Args:
        x: source ``SpectralShape`` (``verts [m, 3]``, ``mass [m]``).
        y: target ``SpectralShape`` (``verts [n, 3]``).
        p2p: ``[m]`` vertex of ``y`` for each vertex of ``x``.
    """
    a = np.asarray(x.verts, np.float64)  # [m, 3]
    b = np.asarray(y.verts, np.float64)[np.asarray(p2p, np.int64)]  # [m, 3]
    w = np.asarray(x.mass, np.float64)[:, None]
    u, _, vt = np.linalg.svd((w * a).T @ b)  # [3, 3]
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    rot = u @ np.diag([1.0, 1.0, d]) @ vt  # a @ rot ~ b
    return replace(x, verts=(a @ rot).astype(np.float32))


def _savetxt(path: Path, array: np.ndarray) -> None:
    import io

    buf = io.StringIO()
    np.savetxt(buf, array)
    atomic_write_text(path, buf.getvalue())


@contextmanager
def _stage(times: dict[str, float], key: str, label: str | None = None) -> Iterator[None]:
    """Record the block's wall time as ``times[key]`` and log one line (not on an error)."""
    start = time.perf_counter()
    yield
    times[key] = time.perf_counter() - start
    log.info("%-32s %7.2f s", label or key, times[key])
