"""Writing (and checking) the ``dist/*.mat`` geodesic matrices of a dataset.

The community layout ships optional full geodesic matrices, ``<root>/<NAME>/dist/<shape>.mat``
(key ``dist``, ``[V, V]``, distances on the unit-area shape), but they are too large to
distribute for most datasets. :func:`write_dataset` computes them with the batched heat method
on exactly the shape the data loader evaluates on (the file's vertices, centred and scaled to
unit area, coordinates rounded to float32 as the loader stores them), so a written matrix gives
the same errors as rows computed on the fly.

Files are written atomically (a temp file and a rename), so an interrupted run leaves complete
files only and a second run skips them (``resume``); an existing file that is not a valid matrix
of the right size is reported and left alone unless ``overwrite`` is set. ``check`` compares the
existing files with freshly computed distances and writes nothing.

Command line: ``python -m rfmnet.data.geodesics ROOT/NAME`` (``--help`` for the options).
"""

from __future__ import annotations

import io
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rfmnet.atomic import atomic_write_bytes
from rfmnet.errors import ConfigError, ShapeError, ShapeReadError
from rfmnet.geometry.geodesics.matfile import DIST_SCALE_RTOL, load_dist_mat, scale_ratio
from rfmnet.geometry.geodesics.oracle import make_solver
from rfmnet.geometry.io import read_shape

log = logging.getLogger(__name__)

#: ``check``: a file agrees when the median relative difference of its off-diagonal entries to
#: freshly computed heat distances is below this (the heat method's own error is a few percent;
#: the loader accepts a file's scale with the same tolerance)
CHECK_RTOL = DIST_SCALE_RTOL


class RepairedShapeError(ShapeError):
    """The loader would repair this shape (new vertex indices): its file's matrix is unused."""


@dataclass
class ShapeResult:
    """What happened to one shape (one row of the command's report)."""

    name: str
    status: str  # written | skipped | invalid | repaired | ok | differs | failed
    n_verts: int = 0
    seconds: float = 0.0
    detail: str = ""


def unit_area_shape(path: Path, cloud_neighbors: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """The file's shape as the loader evaluates it: unit area, float32-rounded coordinates.

    Raises:
        ShapeError: the file cannot be read or fails validation.
        RepairedShapeError: the loader would repair it (then its vertex indices change and a
            matrix of the file's vertices is not used: fix the file first).
    """
    from rfmnet.geometry.checks import clean_shape
    from rfmnet.geometry.normalize import normalize

    verts, faces = read_shape(path)
    clean = clean_shape(verts, faces, name=path.stem, components="keep")
    if len(clean.verts) != len(verts) or not np.array_equal(
        clean.vertex_map, np.arange(len(verts))
    ):
        raise RepairedShapeError(
            f"{path}: the loader repairs this shape ({'; '.join(clean.notes)}), which changes "
            "its vertex indices, so a dist/*.mat of the file's vertices would be ignored; fix "
            "the file (or evaluate with distances computed on the fly)"
        )
    v, _, _ = normalize(clean.verts, clean.faces, n_neighbors=cloud_neighbors)
    return v.astype(np.float32).astype(np.float64), clean.faces


def full_matrix(verts: np.ndarray, faces: np.ndarray, method: str = "heat") -> np.ndarray:
    """``[V, V]`` float32 geodesic matrix, row ``i`` = distances from vertex ``i``."""
    return make_solver(verts, faces, method)(np.arange(len(verts)), np.float32)


def mat_bytes(dist: np.ndarray) -> bytes:
    """A MATLAB v5 file holding ``dist`` under the key ``dist``."""
    import scipy.io

    buf = io.BytesIO()
    scipy.io.savemat(buf, {"dist": np.asarray(dist, dtype=np.float32)}, do_compression=False)
    return buf.getvalue()


def compare(given: np.ndarray, ours: np.ndarray) -> tuple[bool, str]:
    """Does a stored matrix agree with computed distances? ``(ok, one-line detail)``."""
    off = ~np.eye(len(ours), dtype=bool) & np.isfinite(ours) & (ours > 0)
    if not np.isfinite(given[off]).all():
        bad = int((~np.isfinite(given[off])).sum())
        return False, f"{bad} entries are NaN/inf where the shape is connected"
    rel = np.abs(given[off] - ours[off]) / ours[off]
    ratio = scale_ratio(given, ours)
    med, p99 = float(np.median(rel)), float(np.quantile(rel, 0.99))
    detail = f"median relative difference {med:.2%}, 99th percentile {p99:.2%}, scale {ratio:.4g}"
    return med < CHECK_RTOL, detail


def _process(
    path: Path,
    target: Path,
    method: str,
    check: bool,
    overwrite: bool,
    cloud_neighbors: int,
) -> ShapeResult:
    name = path.stem
    t0 = time.perf_counter()
    if check and not target.exists():
        return ShapeResult(name, "skipped", detail="no file to check")
    try:
        verts, faces = unit_area_shape(path, cloud_neighbors)
    except RepairedShapeError as exc:
        return ShapeResult(name, "repaired", detail=str(exc))
    except (ValueError, OSError) as exc:
        return ShapeResult(name, "failed", detail=str(exc))
    n = len(verts)
    existing = None
    if target.exists():
        try:  # the loader's own checks: size, NaN, sign, symmetry, diagonal
            existing = load_dist_mat(target, n, faces)
        except ShapeReadError as exc:
            if check or not overwrite:
                return ShapeResult(
                    name, "invalid", n, detail=f"{exc} (left as it is; --overwrite replaces it)"
                )
    if existing is not None and not check and not overwrite:
        return ShapeResult(name, "skipped", n, detail="complete file exists")
    try:
        dist = full_matrix(verts, faces, method)
    except ValueError as exc:
        return ShapeResult(name, "failed", n, time.perf_counter() - t0, str(exc))
    if check:
        ok, detail = compare(np.asarray(existing, np.float64), dist.astype(np.float64))
        return ShapeResult(name, "ok" if ok else "differs", n, time.perf_counter() - t0, detail)
    atomic_write_bytes(target, mat_bytes(dist))
    return ShapeResult(name, "written", n, time.perf_counter() - t0)


def write_dataset(
    folder: str | os.PathLike,
    out: str | os.PathLike | None = None,
    method: str = "heat",
    check: bool = False,
    overwrite: bool = False,
    names: list[str] | None = None,
    cloud_neighbors: int = 30,
    progress: bool = True,
) -> list[ShapeResult]:
    """Write (or check) ``dist/<shape>.mat`` for every shape of a dataset folder.

    Args:
        folder: the dataset folder ``<root>/<NAME>`` (community or authors' layout).
        out: folder for the ``.mat`` files (default ``<folder>/dist``).
        method: ``heat`` (meshes and clouds) or ``exact`` (fast marching, meshes).
        check: compare existing files with computed distances; write nothing.
        overwrite: replace existing files (default: skip valid ones, report invalid ones).
        names: only these shapes (default: all).
        cloud_neighbors: neighbourhood size of a cloud's area (``data.preprocess.cloud_neighbors``).
        progress: progress bar.

    Returns:
        One :class:`ShapeResult` per shape, in name order.
    """
    from tqdm.auto import tqdm

    from rfmnet.data.layout import locate_dataset

    folder = Path(folder).expanduser()
    files = locate_dataset(folder.parent, folder.name)
    out_dir = Path(out) if out is not None else files.folder / "dist"
    shapes = files.shapes
    if names:
        unknown = sorted(set(names) - set(shapes))
        if unknown:
            raise ConfigError(f"{folder}: no shape named {', '.join(unknown)}")
        shapes = {n: shapes[n] for n in names}
    if not check:
        out_dir.mkdir(parents=True, exist_ok=True)
    results = []
    bar = tqdm(shapes.items(), desc="dist/*.mat" if not check else "checking", disable=not progress)
    for name, path in bar:
        bar.set_postfix_str(name)
        res = _process(path, out_dir / f"{name}.mat", method, check, overwrite, cloud_neighbors)
        results.append(res)
        level = (
            logging.WARNING
            if res.status in ("invalid", "repaired", "failed", "differs")
            else (logging.INFO)
        )
        log.log(
            level,
            "%s: %s%s%s",
            name,
            res.status,
            f" ({res.n_verts} vertices, {res.seconds:.1f} s)" if res.seconds else "",
            f": {res.detail}" if res.detail else "",
        )
    return results
