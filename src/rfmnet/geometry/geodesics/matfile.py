"""Precomputed geodesic matrices, ``dist/<shape>.mat``: reading them, checking that one fits
its shape (size, symmetry, diagonal, scale against a few computed rows), and the connected
components that make distances between them infinite. Used by
:class:`~rfmnet.geometry.geodesics.oracle.GeodesicOracle` and by the writer,
:mod:`rfmnet.data.geodesics`.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rfmnet.errors import ShapeReadError

log = logging.getLogger(__name__)

#: A ``dist/*.mat`` matrix ``D`` is accepted as symmetric when ``max |D - D^T| <= DIST_SYM_RTOL
#: * max D + DIST_ATOL`` and ``mean |D - D^T| <= DIST_SYM_MEAN_RTOL * max D + DIST_ATOL``: the
#: heat method is itself asymmetric, shrinking with resolution (measured on the test blobs, max
#: / mean of ``|D - D^T| / max D``: 8.8 % / 1.7 % at 42 vertices, 6.0 % / 0.9 % at 162, 2.3 % /
#: 0.3 % at 2,562), while a matrix of permuted or foreign rows is off by tens of percent. Its
#: diagonal must be zero: ``max |D_ii| <= DIST_DIAG_RTOL * max D + DIST_ATOL``. ``DIST_ATOL`` is
#: float32 rounding slack.
DIST_SYM_RTOL = 0.1

DIST_SYM_MEAN_RTOL = 0.02

DIST_DIAG_RTOL = 1e-3

DIST_ATOL = 1e-6

#: Relative tolerance of a stored matrix's scale against distances computed here (the median
#: ratio of its rows to heat-method rows: the heat method's own error is a few percent).
DIST_SCALE_RTOL = 0.05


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


def dist_mat_hint(path: str | os.PathLike) -> str:
    """What to do about a bad ``dist/NAME.mat``: the command that rewrites it, or deleting it."""
    path = Path(path)
    if path.parent.name == "dist":
        return (
            f"regenerate it with `python -m rfmnet.data.geodesics {path.parent.parent} "
            f"--in-place --overwrite --shapes {path.stem}`, or delete it (distances are then "
            "computed on the fly)"
        )
    return "regenerate or delete it (distances are then computed on the fly)"


def load_dist_mat(
    path: str | os.PathLike,
    n_verts: int | None = None,
    faces: np.ndarray | None = None,
) -> np.ndarray:
    """Load a precomputed geodesic matrix (``dist/NAME.mat``, key ``dist``) and validate it.

    The matrix must be square (``[V, V]`` when ``n_verts`` is given) and look like geodesic
    distances (:func:`check_dist_matrix`: no NaN, non-negative, symmetric within the heat
    method's own asymmetry, zero diagonal); its *scale* is judged against computed distances by
    :func:`dist_mat_scale`, which needs the shape.

    Args:
        path: MATLAB ``.mat`` file (v4 to v7; v7.3/HDF5 is not supported).
        n_verts: expected ``V``; the matrix must be ``[V, V]``.
        faces: the shape's ``[F, 3]`` triangles (empty for a point cloud), when known: then
            ``inf`` is accepted only between different connected components of the mesh.

    Returns:
        ``[V, V]`` matrix in the file's float dtype (float32 files stay float32).

    Raises:
        ShapeReadError: missing/unreadable file, v7.3 file, no ``dist`` key, wrong size, or
            values that are not geodesic distances; the message names the file and the fix.
    """
    path = Path(path)
    dist = _dist_variable(_loadmat(path), path)
    _check_size(dist, path, n_verts)
    labels = None if faces is None else _vertex_labels(len(dist), faces)
    check_dist_matrix(dist, path, labels)
    return dist


def _loadmat(path: Path) -> dict:
    """The variables of a ``.mat`` file (only ``dist`` read), or a :class:`ShapeReadError` for a
    missing, v7.3 (HDF5) or unreadable file."""
    import scipy.io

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
        return scipy.io.loadmat(path, variable_names=["dist"])
    except NotImplementedError as exc:  # scipy's message for v7.3 files
        raise ShapeReadError(v73) from exc
    except Exception as exc:  # scipy raises several types for truncated/corrupt files
        raise ShapeReadError(
            f"{path}: cannot read as a MATLAB .mat file ({exc}); {dist_mat_hint(path)}"
        ) from exc


def _dist_variable(data: dict, path: Path) -> np.ndarray:
    """The real-valued ``dist`` variable of a loaded ``.mat`` file (integers as float64)."""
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
    return dist


def _check_size(dist: np.ndarray, path: Path, n_verts: int | None) -> None:
    """Raise unless ``dist`` is square, ``[V, V]`` with ``V = n_verts`` when given."""
    if dist.ndim != 2 or dist.shape[0] != dist.shape[1]:
        raise ShapeReadError(f"{path}: 'dist' must be a square [V, V] matrix, got {dist.shape}")
    if n_verts is not None and dist.shape[0] != n_verts:
        raise ShapeReadError(
            f"{path}: geodesic matrix is {dist.shape[0]}x{dist.shape[1]} but the shape has "
            f"{n_verts} vertices; the file belongs to a different mesh (e.g. the original instead "
            f"of the remeshed shape): {dist_mat_hint(path)}"
        )


def _vertex_labels(n_verts: int, faces: np.ndarray) -> np.ndarray:
    """``[V]`` connected-component label of every vertex; all ``0`` for a point cloud."""
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    return mesh_components(n_verts, faces) if len(faces) else np.zeros(n_verts, np.int64)


def check_dist_matrix(
    dist: np.ndarray,
    path: str | os.PathLike = "dist matrix",
    labels: np.ndarray | None = None,
    block: int = 512,
) -> None:
    """Raise unless ``dist`` can be a geodesic distance matrix.

    Checks, in blocks of rows (no ``V x V`` temporary): no NaN; no negative entry; ``inf`` only
    symmetric and, with ``labels``, only between different components (the writer stores
    ``inf`` there); ``max |D - D^T| <= DIST_SYM_RTOL * max D + DIST_ATOL`` over the finite
    entries (and the same for the mean); ``max |D_ii| <= DIST_DIAG_RTOL * max D + DIST_ATOL``;
    some positive entry.

    Args:
        dist: ``[V, V]`` matrix.
        path: the file, for the messages.
        labels: ``[V]`` connected-component label of every vertex, when known.
        block: rows per block.

    Raises:
        ShapeReadError: one line naming the file, the first offending entry and the fix.
    """
    n = len(dist)
    hint = dist_mat_hint(path)
    stats = _DistStats()
    for r0 in range(0, n, block):
        a = np.asarray(dist[r0 : r0 + block], dtype=np.float64)  # [b, V] rows
        at = np.asarray(dist[:, r0 : r0 + block], dtype=np.float64).T  # [b, V] columns
        _check_entries(dist, a, at, r0, labels, path, hint)
        stats.add(a, at, r0)
    stats.check(n, path, hint)


def _first(mask: np.ndarray, a: np.ndarray, r0: int) -> str:
    """``(first: D[i, j] = value)`` of the first ``True`` of ``mask [b, V]`` in the block
    ``a [b, V]`` of rows ``r0 ..``."""
    i, j = np.argwhere(mask)[0]
    return f"(first: D[{r0 + i}, {j}] = {a[i, j]:g})"


def _check_entries(
    dist: np.ndarray,
    a: np.ndarray,
    at: np.ndarray,
    r0: int,
    labels: np.ndarray | None,
    path: str | os.PathLike,
    hint: str,
) -> None:
    """Raise for a NaN, a negative entry, an ``inf`` without its mirror, or (with ``labels``)
    an ``inf`` within one component, in the rows ``a [b, V]`` (from ``r0``) of ``dist [V, V]``
    and the matching columns ``at [b, V]``."""
    if np.isnan(a).any():
        raise ShapeReadError(
            f"{path}: {int(np.isnan(dist).sum())} NaN distances {_first(np.isnan(a), a, r0)}; "
            f"not a valid geodesic matrix: {hint}"
        )
    if (a < 0).any():
        raise ShapeReadError(
            f"{path}: negative distances {_first(a < 0, a, r0)}; not a valid geodesic matrix: "
            f"{hint}"
        )
    inf = np.isinf(a)
    if (inf != np.isinf(at)).any():
        raise ShapeReadError(
            f"{path}: inf at D[i, j] but not at D[j, i] {_first(inf != np.isinf(at), a, r0)}; "
            f"not a valid geodesic matrix: {hint}"
        )
    if labels is not None:
        rows = r0 + np.arange(len(a))
        same = labels[rows][:, None] == labels[None, :]  # [b, V]
        if (inf & same).any():
            raise ShapeReadError(
                f"{path}: infinite distances between vertices of one connected component "
                f"{_first(inf & same, a, r0)}; not a valid geodesic matrix: {hint}"
            )


@dataclass
class _DistStats:
    """Running statistics of a distance matrix read in blocks of rows: the largest finite
    distance, the largest ``|D - D^T|`` (and where), the sum of ``|D - D^T|``, the largest
    ``|D_ii|`` (and where)."""

    d_max: float = 0.0
    asym: float = 0.0
    asym_at: tuple[int, int] = (0, 0)
    diag: float = 0.0
    diag_at: int = 0
    gap_sum: float = 0.0

    def add(self, a: np.ndarray, at: np.ndarray, r0: int) -> None:
        """Take in the rows ``a [b, V]`` (from ``r0``) and the matching columns ``at [b, V]``."""
        rows = r0 + np.arange(len(a))
        inf = np.isinf(a)
        if (~inf).any():
            self.d_max = max(self.d_max, float(a[~inf].max()))
        with np.errstate(invalid="ignore"):  # inf - inf where both are inf
            gap = np.where(inf, 0.0, np.abs(a - at))
        self.gap_sum += float(gap.sum())
        k = np.unravel_index(np.argmax(gap), gap.shape)
        if gap[k] > self.asym:
            self.asym, self.asym_at = float(gap[k]), (int(r0 + k[0]), int(k[1]))
        on_diag = np.abs(a[np.arange(len(a)), rows])  # [b]
        if on_diag.size and on_diag.max() > self.diag:
            self.diag, self.diag_at = float(on_diag.max()), int(rows[np.argmax(on_diag)])

    def check(self, n: int, path: str | os.PathLike, hint: str) -> None:
        """Raise for an all-zero matrix (``n > 1`` vertices), too large an asymmetry (largest or
        mean) or a nonzero diagonal."""
        d_max = self.d_max
        if n > 1 and d_max == 0:
            raise ShapeReadError(
                f"{path}: every distance is 0; not a valid geodesic matrix: {hint}"
            )
        if self.asym > DIST_SYM_RTOL * d_max + DIST_ATOL:
            i, j = self.asym_at
            raise ShapeReadError(
                f"{path}: not symmetric: |D[{i}, {j}] - D[{j}, {i}]| = {self.asym:.4g} is "
                f"{self.asym / d_max:.2%} of the largest distance {d_max:.4g} (at most "
                f"{DIST_SYM_RTOL:.0%} allowed): {hint}"
            )
        gap_mean = self.gap_sum / max(n * n, 1)
        if gap_mean > DIST_SYM_MEAN_RTOL * d_max + DIST_ATOL:
            raise ShapeReadError(
                f"{path}: not symmetric: mean |D - D^T| = {gap_mean:.4g} is "
                f"{gap_mean / d_max:.2%} of the largest distance {d_max:.4g} (at most "
                f"{DIST_SYM_MEAN_RTOL:.0%} allowed): {hint}"
            )
        if self.diag > DIST_DIAG_RTOL * d_max + DIST_ATOL:
            raise ShapeReadError(
                f"{path}: nonzero diagonal: D[{self.diag_at}, {self.diag_at}] = {self.diag:.4g} "
                f"({self.diag / d_max:.2%} of the largest distance {d_max:.4g}); the distance of "
                f"a vertex to itself must be 0: {hint}"
            )


def scale_ratio(given: np.ndarray, ours: np.ndarray) -> float:
    """Scale of stored distances against distances computed here: the median of
    ``given / ours`` over the entries where both are finite and ``ours`` is not tiny (above
    1e-3 of its largest value, which leaves out the diagonal).

    Args:
        given: ``[S, V]`` (or ``[V, V]``) stored distances.
        ours: the same entries, computed (e.g. by the heat method).
    """
    given, ours = np.asarray(given, np.float64), np.asarray(ours, np.float64)
    fin = np.isfinite(ours) & np.isfinite(given)
    if not fin.any():
        return float("nan")
    ok = fin & (ours > 1e-3 * ours[fin].max())
    if not ok.any():
        return float("nan")
    return float(np.median(given[ok] / ours[ok]))


#: the least correlation of a stored row with the computed one (geodesics of one shape by two
#: methods correlate above 0.99; another vertex order gives far less)
MIN_ROW_CORRELATION = 0.9


def _check_vertex_order(given, ours, sources, path) -> None:
    """Raise unless each row of ``given [S, V]`` is zero at its own vertex ``sources[r]`` and
    correlates with the computed row ``ours[r]``."""
    for r, s in enumerate(np.asarray(sources, np.int64)):
        row, ref = given[r], ours[r]
        fin = np.isfinite(row) & np.isfinite(ref)
        if not fin.any():
            continue
        at_source = row[s]
        if np.isfinite(at_source) and at_source > 1e-3 * np.nanmax(row[fin]):
            raise ShapeReadError(
                f"{path}: row {s} is not the distances from vertex {s} (it is "
                f"{at_source:.4g} there, not 0): its rows are in another vertex order than the "
                f"shape file's (permuted, or of another mesh): {dist_mat_hint(path)}"
            )
        corr = float(np.corrcoef(row[fin], ref[fin])[0, 1]) if fin.sum() > 2 else 1.0
        if not corr >= MIN_ROW_CORRELATION:
            raise ShapeReadError(
                f"{path}: row {s} does not follow the distances computed from vertex {s} "
                f"(correlation {corr:.2f}): its columns are in another vertex order than the "
                f"shape file's (permuted, or of another mesh): {dist_mat_hint(path)}"
            )


def dist_mat_scale(
    given: np.ndarray,
    ours: np.ndarray,
    area: float,
    path: str | os.PathLike,
    sources: np.ndarray | None = None,
) -> float:
    """The factor that brings a stored matrix's distances to the unit-area shape.

    A ``dist/*.mat`` holds distances on the unit-area shape (factor 1) or, in some datasets, on
    the shape at its file's scale (factor ``sqrt(area)``, with ``area`` the file's surface
    area). Its :func:`scale_ratio` against computed distances must be within
    ``DIST_SCALE_RTOL`` of one of the two (the nearer one is taken); anything else (a matrix of
    another shape or scale) is an error, never silently rescaled.

    Args:
        given: ``[S, V]`` rows of the stored matrix.
        ours: the same rows computed on the unit-area shape.
        area: the shape's area as read (before normalization).
        path: the file, for the message.
        sources: ``[S]`` the vertex of each row: a row must be zero there and follow the
            computed row's shape (a matrix whose rows or columns are in another vertex order is
            an order error, not a scale error).

    Returns:
        ``1.0`` or ``sqrt(area)``.

    Raises:
        ShapeReadError: the rows are not those of their vertices, or the ratio matches neither.
    """
    if sources is not None:
        _check_vertex_order(
            np.asarray(given, np.float64), np.asarray(ours, np.float64), sources, path
        )
    ratio = scale_ratio(given, ours)
    expected = (1.0, float(np.sqrt(area)))
    factor = min(expected, key=lambda e: abs(ratio / e - 1))  # the nearer one (area near 1)
    if abs(ratio / factor - 1) <= DIST_SCALE_RTOL:
        return factor
    raise ShapeReadError(
        f"{path}: its distances are {ratio:.4g} times those computed on the unit-area shape; "
        f"expected 1 (distances on the unit-area shape) or {expected[1]:.4g} (on the shape at "
        f"its file's scale, area {area:.4g}) within {DIST_SCALE_RTOL:.0%}, so it belongs to "
        f"another shape or scale: {dist_mat_hint(path)}"
    )
