"""Reading and writing meshes and point clouds (OFF, PLY, OBJ; OFF and colored PLY written).

A file with vertices and no faces is a point cloud: ``faces`` is then an empty ``[0, 3]`` array.
Polygons with more than three corners are fan-triangulated. PLY and OBJ go through trimesh,
keeping the file's vertex order and unreferenced vertices (ground-truth ``.vts`` files index
them); a PLY whose body is shorter than its header announces is refused as truncated (an OBJ has
no header, so its truncation cannot be detected). Writes are atomic (temp file + rename), so an
interrupted write never leaves a half-written shape behind.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rfmnet.atomic import atomic_write_text
from rfmnet.errors import ShapeReadError

SUPPORTED_SUFFIXES = (".off", ".ply", ".obj")


def read_shape(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a mesh or point cloud.

    Args:
        path: an ``.off``, ``.ply`` or ``.obj`` file.

    Returns:
        ``verts [V, 3]`` float64 and ``faces [F, 3]`` int64 (``F = 0`` for a point cloud).

    Raises:
        ShapeReadError: the file is missing, unreadable, truncated or of an unknown format.
    """
    path = Path(path)
    if path.is_dir():
        raise ShapeReadError(
            f"shape file {path} is a folder, not a file; pass a mesh or point-cloud file "
            "(.off, .ply, .obj)"
        )
    if not path.is_file():
        raise ShapeReadError(f"shape file {path} does not exist")
    suffix = path.suffix.lower()
    if suffix == ".off":
        verts, faces = _read_off(path)
    elif suffix in (".ply", ".obj"):
        verts, faces = _read_trimesh(path)
    else:
        raise ShapeReadError(
            f"{path}: unsupported shape format {suffix!r}; "
            f"use one of {', '.join(SUPPORTED_SUFFIXES)}"
        )
    if verts.ndim != 2 or verts.shape[1] != 3 or len(verts) == 0:
        raise ShapeReadError(
            f"{path}: expected vertices of shape [V, 3] with V > 0, got {verts.shape}"
        )
    if len(faces) and (faces.min() < 0 or faces.max() >= len(verts)):
        raise ShapeReadError(
            f"{path}: face indices range over [{faces.min()}, {faces.max()}] but the file has "
            f"{len(verts)} vertices (indices must be 0-based and < {len(verts)})"
        )
    return verts, faces


def _read_off(path: Path) -> tuple[np.ndarray, np.ndarray]:
    try:
        text = path.read_text(encoding="utf-8", errors="strict")
    except (OSError, UnicodeDecodeError) as exc:
        raise ShapeReadError(f"{path}: cannot read as a text OFF file ({exc})") from exc
    lines = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if line:
            lines.append(line)
    if not lines:
        raise ShapeReadError(f"{path}: empty OFF file")
    head = lines[0].split()
    keyword = head[0].upper()
    if not keyword.endswith("OFF"):
        raise ShapeReadError(f"{path}: first line must start with 'OFF', got {lines[0][:40]!r}")
    if "4" in keyword or head[0].startswith("n"):  # 4OFF / nOFF: not 3D
        raise ShapeReadError(f"{path}: OFF variant {head[0]!r} is not supported (3D only)")
    counts_tokens = head[1:]
    body = 1
    if len(counts_tokens) < 2:
        if len(lines) < 2:
            raise ShapeReadError(f"{path}: truncated OFF header (no vertex/face counts)")
        counts_tokens = lines[1].split()
        body = 2
    try:
        n_verts, n_faces = int(counts_tokens[0]), int(counts_tokens[1])
    except (ValueError, IndexError) as exc:
        raise ShapeReadError(f"{path}: cannot parse OFF counts from {counts_tokens!r}") from exc
    if n_verts <= 0 or n_faces < 0:
        raise ShapeReadError(f"{path}: OFF header announces {n_verts} vertices, {n_faces} faces")
    vert_lines = lines[body : body + n_verts]
    face_lines = lines[body + n_verts : body + n_verts + n_faces]
    if len(vert_lines) < n_verts or len(face_lines) < n_faces:
        raise ShapeReadError(
            f"{path}: truncated OFF file: header announces {n_verts} vertices and {n_faces} faces, "
            f"found {len(vert_lines)} vertex lines and {len(face_lines)} face lines"
        )
    try:
        first = vert_lines[0].split()
        width = len(first)
        if width < 3:
            raise ValueError("fewer than 3 coordinates")
        flat = np.array(" ".join(vert_lines).split(), dtype=np.float64)
        if flat.size != width * n_verts:
            raise ValueError("vertex lines have different numbers of values")
        verts = flat.reshape(n_verts, width)[:, :3].copy()
    except ValueError as exc:
        raise ShapeReadError(f"{path}: malformed vertex line in OFF file ({exc})") from exc
    faces = _parse_faces(path, face_lines)
    return verts, faces


def _parse_faces(path: Path, face_lines: list[str]) -> np.ndarray:
    if not face_lines:
        return np.zeros((0, 3), dtype=np.int64)
    tokens = [line.split() for line in face_lines]
    try:
        if all(len(t) >= 4 and t[0] == "3" for t in tokens):  # fast path: triangles
            return np.array([t[1:4] for t in tokens], dtype=np.int64)
        tris = []
        for t in tokens:
            n = int(t[0])
            idx = [int(x) for x in t[1 : 1 + n]]
            if n < 3 or len(idx) < n:
                raise ValueError(f"face line {' '.join(t)!r} has fewer than 3 indices")
            tris.extend((idx[0], idx[i], idx[i + 1]) for i in range(1, n - 1))
        return np.array(tris, dtype=np.int64).reshape(-1, 3)
    except (ValueError, OverflowError) as exc:
        raise ShapeReadError(f"{path}: malformed face line in OFF file ({exc})") from exc


def _read_trimesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    suffix = path.suffix.lower()
    try:
        # maintain_order: OBJ vertices stay in file order (no UV/normal splits, no dropping of
        # unreferenced vertices), so .vts indices keep pointing at the right vertices.
        obj = trimesh.load(
            path, process=False, force=None, maintain_order=True, skip_materials=True
        )
    except Exception as exc:  # trimesh raises many types for bad files
        raise ShapeReadError(f"{path}: cannot parse {path.suffix} file ({exc})") from exc
    if isinstance(obj, trimesh.Scene):
        geoms = list(obj.geometry.values())
        if not geoms:
            raise ShapeReadError(f"{path}: no vertices found (empty or not a {suffix} file)")
        if len(geoms) != 1:
            raise ShapeReadError(f"{path}: file holds {len(geoms)} objects; expected one shape")
        obj = geoms[0]
    verts = np.asarray(getattr(obj, "vertices", np.zeros((0, 3))), dtype=np.float64)
    faces = getattr(obj, "faces", None)
    faces = np.zeros((0, 3), np.int64) if faces is None else np.asarray(faces, np.int64)
    faces = faces.reshape(-1, 3)
    if suffix == ".ply":
        # trimesh reads a truncated ASCII PLY without complaint: compare with the header counts
        counts = _ply_header_counts(path)
        n_v, n_f = counts.get("vertex"), counts.get("face", 0)
        if (n_v is not None and len(verts) != n_v) or len(faces) < n_f:
            raise ShapeReadError(
                f"{path}: truncated PLY file: header announces {n_v} vertices and {n_f} faces, "
                f"read {len(verts)} vertices and {len(faces)} triangles"
            )
    return verts, faces


def _ply_header_counts(path: Path) -> dict[str, int]:
    """Element counts (``{"vertex": V, "face": F}``) announced by a PLY header."""
    with open(path, "rb") as fh:
        head = fh.read(1 << 16)
    end = head.find(b"end_header")
    counts: dict[str, int] = {}
    for line in head[: max(end, 0)].decode("ascii", errors="replace").splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == "element" and parts[2].isdigit():
            counts[parts[1]] = int(parts[2])
    return counts


def write_off(path: str | os.PathLike, verts: np.ndarray, faces: np.ndarray | None = None) -> None:
    """Write an OFF file atomically. ``faces`` empty or ``None`` writes a point cloud.

    Args:
        path: destination.
        verts: ``[V, 3]`` coordinates.
        faces: ``[F, 3]`` 0-based triangle indices, or ``None``.
    """
    path = Path(path)
    verts = np.asarray(verts, dtype=np.float64)
    faces = np.zeros((0, 3), np.int64) if faces is None else np.asarray(faces, np.int64)
    lines = ["OFF", f"{len(verts)} {len(faces)} 0"]
    lines += [f"{x:.9g} {y:.9g} {z:.9g}" for x, y, z in verts]
    lines += [f"3 {a} {b} {c}" for a, b, c in faces]
    atomic_write_text(path, "\n".join(lines) + "\n")


def write_ply(
    path: str | os.PathLike,
    verts: np.ndarray,
    faces: np.ndarray | None = None,
    colors: np.ndarray | None = None,
) -> None:
    """Write an ASCII PLY file atomically, with optional per-vertex colors. ``faces`` empty or
    ``None`` writes a point cloud.

    Args:
        path: destination.
        verts: ``[V, 3]`` coordinates.
        faces: ``[F, 3]`` 0-based triangle indices, or ``None``.
        colors: ``[V, 3]`` RGB in ``[0, 1]`` (stored as 8-bit ``red``/``green``/``blue``), or
            ``None``.
    """
    import io

    verts = np.asarray(verts, dtype=np.float64)
    faces = np.zeros((0, 3), np.int64) if faces is None else np.asarray(faces, np.int64)
    header = ["ply", "format ascii 1.0", f"element vertex {len(verts)}"]
    header += [f"property float {axis}" for axis in "xyz"]
    columns, fmt = [verts], ["%.9g"] * 3
    if colors is not None:
        rgb = np.round(255 * np.clip(np.asarray(colors, np.float64), 0, 1)).astype(np.int64)
        header += [f"property uchar {c}" for c in ("red", "green", "blue")]
        columns.append(rgb)
        fmt += ["%d"] * 3
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices"]
    header.append("end_header")
    buf = io.StringIO()
    buf.write("\n".join(header) + "\n")
    if len(verts):
        np.savetxt(buf, np.column_stack(columns).astype(object), fmt=fmt)
    if len(faces):
        np.savetxt(buf, np.column_stack([np.full(len(faces), 3), faces]), fmt="%d")
    atomic_write_text(path, buf.getvalue())
