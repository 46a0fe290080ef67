"""A PNG grid of generated bodies, to check by eye that poses are plausible.

Each body is drawn with an orthographic projection: faces sorted back to front (painter's
algorithm) in a matplotlib ``PolyCollection``, Lambert-shaded with a light near the viewer.
That keeps the aspect ratio exact and the drawing fast (a 3D axes would add perspective-free
but box-distorted axes and slow depth sorting). Bodies use anny's frame: +z up, -y the front.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from rfmnet.geometry.io import read_shape

logger = logging.getLogger(__name__)

#: view name -> (screen x axis, screen y axis, towards-viewer axis), in the body's frame.
VIEWS: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {
    "front": (np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, -1.0, 0])),
    "side": (np.array([0, -1.0, 0]), np.array([0, 0, 1.0]), np.array([-1.0, 0, 0])),
    "back": (np.array([-1.0, 0, 0]), np.array([0, 0, 1.0]), np.array([0, 1.0, 0])),
    "top": (np.array([1.0, 0, 0]), np.array([0, -1.0, 0]), np.array([0, 0, 1.0])),
}
_SKIN = np.array([0.86, 0.68, 0.56])


def draw_mesh(
    ax,
    verts: np.ndarray,
    faces: np.ndarray,
    view: str = "front",
    half_size: tuple[float, float] | None = None,
) -> None:
    """Draw one shaded mesh (or point cloud when ``faces`` is empty) on a 2D matplotlib axes.

    Args:
        ax: matplotlib axes.
        verts: ``[V, 3]``.
        faces: ``[F, 3]``.
        view: a key of ``VIEWS``.
        half_size: half width and half height of the window around the shape's center (the
            same values in every cell give a common scale); ``None`` fits the shape.
    """
    from matplotlib.collections import PolyCollection

    sx, sy, toward = VIEWS[view]
    xy = np.stack([verts @ sx, verts @ sy], axis=1)  # [V, 2]
    depth = verts @ toward  # [V], larger is nearer
    if len(faces) == 0:
        order = np.argsort(depth)
        shade = (depth[order] - depth.min()) / max(np.ptp(depth), 1e-12)
        ax.scatter(xy[order, 0], xy[order, 1], s=0.6, c=shade, cmap="copper", linewidths=0)
    else:
        tri = verts[faces]  # [F, 3, 3]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-18)
        light = toward + 0.4 * sy + 0.3 * sx
        light /= np.linalg.norm(light)
        lambert = np.abs(normals @ light)  # two-sided
        order = np.argsort(depth[faces].mean(axis=1))  # back to front
        colors = np.clip(_SKIN[None] * (0.25 + 0.75 * lambert[order, None]), 0, 1)
        ax.add_collection(  # edges in the face colour hide anti-aliasing seams
            PolyCollection(xy[faces[order]], facecolors=colors, edgecolors=colors, linewidths=0.2)
        )
    center = 0.5 * (xy.min(axis=0) + xy.max(axis=0))
    hx, hy = 0.51 * np.ptp(xy, axis=0) if half_size is None else half_size
    ax.set_xlim(center[0] - hx, center[0] + hx)
    ax.set_ylim(center[1] - hy, center[1] + hy)
    ax.set_aspect("equal")
    ax.axis("off")


def render_grid(
    shapes: Sequence[tuple[np.ndarray, np.ndarray, str]],
    out: Path,
    views: Sequence[str] = ("front", "side"),
    cols: int = 6,
    dpi: int = 110,
) -> Path:
    """Render bodies in a grid: each body takes ``len(views)`` neighbouring cells.

    Args:
        shapes: ``(verts [V, 3], faces [F, 3], title)`` per body.
        out: PNG path (parent folders are created).
        views: views of each body (keys of ``VIEWS``).
        cols: bodies per row.
        dpi: resolution.

    Returns:
        ``out``.
    """
    from matplotlib.figure import Figure  # no pyplot: no global backend or figure state

    n = len(shapes)
    if n == 0:
        raise ValueError("render_grid needs at least one shape")
    cols = max(1, min(cols, n))
    rows = int(np.ceil(n / cols))
    ncols = cols * len(views)
    # One scale for every cell: per view, the largest width; overall, the largest height.
    half_w = {w: 0.51 * max(np.ptp(v @ VIEWS[w][0]) for v, _, _ in shapes) for w in views}
    half_h = 0.51 * max(np.ptp(v @ VIEWS[w][1]) for v, _, _ in shapes for w in views)
    widths = [half_w[w] for _ in range(cols) for w in views]
    inch = 2.6 / (2 * half_h)  # a body's height is 2.6 inches
    fig = Figure(figsize=(inch * 2 * sum(widths) + 0.2, (2.6 + 0.25) * rows), dpi=dpi)
    axes = fig.subplots(rows, ncols, squeeze=False, gridspec_kw={"width_ratios": widths})
    for ax in axes.ravel():
        ax.axis("off")
    for k, (verts, faces, title) in enumerate(shapes):
        r, c = divmod(k, cols)
        for j, view in enumerate(views):
            ax = axes[r, c * len(views) + j]
            draw_mesh(ax, verts, faces, view, (half_w[view], half_h))
            if j == 0:
                ax.set_title(title, fontsize=7, loc="left")
    fig.subplots_adjust(left=0.005, right=0.995, bottom=0.005, top=0.97, wspace=0.02, hspace=0.1)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    logger.info("wrote %s (%d bodies)", out, n)
    return out


_NAME = re.compile(r"^s(\d+)_p(\d+)$")


def preview_shapes(folder: Path, max_shapes: int = 18) -> list[str]:
    """Shape names to show from a generated folder: every pose once, each worn by another
    subject (cycling), training poses first, then test poses on test subjects."""
    names = sorted(p.stem for p in (Path(folder) / "off").glob("*.off") if _NAME.match(p.stem))
    by_pose: dict[int, list[str]] = {}
    for name in names:
        s, p = map(int, _NAME.match(name).groups())
        by_pose.setdefault(p, []).append(name)
    picked = []
    for k, pose in enumerate(sorted(by_pose)):
        options = by_pose[pose]
        picked.append(options[k % len(options)])
    for name in names:  # fill up with other subjects if there are few poses
        if len(picked) >= max_shapes:
            break
        if name not in picked:
            picked.append(name)
    return picked[:max_shapes]


def preview_dataset(
    folder: Path,
    out: Path,
    max_shapes: int = 18,
    views: Sequence[str] = ("front", "side"),
    cols: int = 6,
) -> Path:
    """Render some shapes of a generated dataset folder to a PNG grid.

    Args:
        folder: dataset folder (``off/*.off``).
        out: PNG path.
        max_shapes: number of bodies.
        views: views per body.
        cols: bodies per row.

    Returns:
        ``out``.
    """
    import json

    folder = Path(folder)
    families = {}
    manifest = folder / "manifest.json"
    if manifest.is_file():
        data = json.loads(manifest.read_text())
        families = {s["name"]: s["family"] for s in data.get("shapes", [])}
    shapes = []
    for name in preview_shapes(folder, max_shapes):
        verts, faces = read_shape(folder / "off" / f"{name}.off")
        title = f"{name} {families.get(name, '')}".strip()
        shapes.append((verts, faces, title))
    if not shapes:
        raise FileNotFoundError(f"no s??_p??.off shapes in {folder / 'off'}")
    return render_grid(shapes, out, views=views, cols=cols)
