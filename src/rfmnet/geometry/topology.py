"""Edges of a triangle mesh as keys: shared by validation, orientation and the heat method."""

from __future__ import annotations

import numpy as np


def undirected_edge_keys(faces: np.ndarray, n_verts: int) -> np.ndarray:
    """``[3F]`` key of the undirected edge of every halfedge (``h = 3 f + c`` runs from corner
    ``c`` of face ``f`` to corner ``c + 1``): ``min(a, b) * V + max(a, b)``."""
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    tail, tip = faces.reshape(-1), faces[:, [1, 2, 0]].reshape(-1)
    return np.minimum(tail, tip) * n_verts + np.maximum(tail, tip)


def has_nonmanifold_edges(faces: np.ndarray, n_verts: int) -> bool:
    """Does an edge belong to more than two faces?"""
    _, counts = np.unique(undirected_edge_keys(faces, n_verts), return_counts=True)
    return bool((counts > 2).any())
