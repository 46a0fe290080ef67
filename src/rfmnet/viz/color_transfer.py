"""Color-transfer figures: a map X -> Y shown by painting Y with smooth colors and pulling them
back to X through the map (``color_x[i] = color_y[p2p[i]]``). A good map shows the same color
pattern on both shapes; flips and patches stand out at a glance.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rfmnet.atomic import atomic_open
from rfmnet.geometry.shape import SpectralShape
from rfmnet.text import printable


def vertex_colors(verts: np.ndarray) -> np.ndarray:
    """Smooth RGB colors ``[V, 3]`` in [0, 1] from the (normalized) coordinates."""
    v = verts - verts.min(0)
    v = v / np.maximum(v.max(0), 1e-12)
    return 0.15 + 0.7 * v


def view_axes(verts: np.ndarray) -> tuple[int, int]:
    """Orthographic view along the axis of least extent: screen axes ``(u, v)``, the longer
    extent vertical."""
    ext = verts.max(0) - verts.min(0)
    depth_axis = int(np.argmin(ext))
    u, v = [a for a in range(3) if a != depth_axis]
    if ext[u] > ext[v]:
        u, v = v, u
    return u, v


def _draw(ax, shape: SpectralShape, colors: np.ndarray, title: str, axes) -> None:
    verts = np.asarray(shape.verts, np.float64)
    u, v = axes
    depth = verts[:, 3 - u - v]
    if shape.is_cloud:
        order = np.argsort(depth)
        ax.scatter(verts[order, u], verts[order, v], c=colors[order], s=4, linewidths=0)
    else:
        from matplotlib.collections import PolyCollection

        faces = shape.faces
        tri = verts[faces]  # [F, 3, 3]
        normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
        depth_axis = 3 - u - v
        shade = 0.45 + 0.55 * np.abs(normals[:, depth_axis])
        face_col = colors[faces].mean(1) * shade[:, None]
        order = np.argsort(depth[faces].mean(1))
        polys = tri[order][:, :, [u, v]]
        ax.add_collection(
            PolyCollection(polys, facecolors=np.clip(face_col[order], 0, 1), edgecolors="none")
        )
    ax.set_xlim(verts[:, u].min(), verts[:, u].max())
    ax.set_ylim(verts[:, v].min(), verts[:, v].max())
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(printable(title), fontsize=10)  # a file name may hold non-UTF-8 bytes


def plot_color_transfer(
    path_png: str | os.PathLike,
    x: SpectralShape,
    y: SpectralShape,
    p2p: np.ndarray,
    title: str | None = None,
    dpi: int = 110,
) -> Path:
    """Write a two-panel PNG: target ``y`` with reference colors, source ``x`` with the colors
    pulled back through ``p2p`` (``[m]``, a vertex of y for each vertex of x).

    Returns:
        The PNG path (written atomically).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    path = Path(path_png)
    path.parent.mkdir(parents=True, exist_ok=True)
    col_y = vertex_colors(np.asarray(y.verts, np.float64))
    col_x = col_y[np.asarray(p2p, np.int64)]
    fig = Figure(figsize=(8, 5))
    FigureCanvasAgg(fig)
    ax_x, ax_y = fig.subplots(1, 2)
    axes = view_axes(np.asarray(y.verts, np.float64))  # one view for both panels
    _draw(ax_x, x, col_x, f"source {x.name} (colors through the map)", axes)
    _draw(ax_y, y, col_y, f"target {y.name} (reference colors)", axes)
    if title:
        fig.suptitle(printable(title), fontsize=11)
    fig.tight_layout()
    with atomic_open(path) as fh:
        fig.savefig(fh, format="png", dpi=dpi)
    return path
