"""``SpectralShape``: one preprocessed shape with its operators, as named fields.

Array fields are numpy (float32 for the large ones) so shapes pickle cheaply into DataLoader
workers; ``tensors()`` turns the fields a backbone needs into torch tensors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import torch

from rfmnet.geometry.descriptors import hks, wks


@dataclass
class SpectralShape:
    """A normalized shape and its spectral / differential operators.

    Attributes:
        name: shape identifier (file stem).
        verts: ``[V, 3]`` float32, centred at the area-weighted centroid, unit total area.
        faces: ``[F, 3]`` int64 (``F = 0`` for a point cloud).
        mass: ``[V]`` float32 lumped vertex areas.
        evals: ``[K]`` float32 ascending eigenvalues of ``L φ = λ diag(mass) φ``.
        evecs: ``[V, K]`` float32, mass-orthonormal.
        gradX: ``[V, V]`` sparse tangent-plane gradient (x component), or ``None``.
        gradY: ``[V, V]`` sparse gradient (y component), or ``None``.
        area: area of the shape as read, before normalization.
        vertex_map: ``[V_in]`` int64, index of every input-file vertex in ``verts`` (-1: dropped).
        features: extra per-vertex descriptors computed at preprocessing (e.g. ``"shot"``
            ``[V, 352]``).
        corres: ``[R]`` int64 ground-truth template correspondence (0-based, -1: unavailable).
        corres_sym: ``[R]`` the same rows mirrored left-right (``corres_sym/*.sym.vts``), or
            ``None``.
        repairs: the repairs validation made to the file's geometry (empty: read as given; see
            :mod:`rfmnet.geometry.checks`).
    """

    name: str
    verts: np.ndarray
    faces: np.ndarray
    mass: np.ndarray
    evals: np.ndarray
    evecs: np.ndarray
    gradX: sp.csr_matrix | None = None
    gradY: sp.csr_matrix | None = None
    area: float = 1.0
    vertex_map: np.ndarray | None = None
    features: dict[str, np.ndarray] = field(default_factory=dict)
    corres: np.ndarray | None = None
    corres_sym: np.ndarray | None = None
    repairs: list[str] = field(default_factory=list)

    @property
    def n_verts(self) -> int:
        return len(self.verts)

    @property
    def k(self) -> int:
        return len(self.evals)

    @property
    def is_cloud(self) -> bool:
        return len(self.faces) == 0

    def descriptor(self, kind: str, k: int | None = None) -> np.ndarray:
        """Input features for a backbone: ``hks`` ``[V, 16]``, ``wks`` ``[V, 100]``, ``xyz``
        ``[V, 3]``, or any name stored in ``features`` (e.g. ``shot``).

        Args:
            kind: descriptor name.
            k: use only the first ``k`` eigenpairs for spectral descriptors (default all).
        """
        if kind in self.features:
            return self.features[kind]
        if kind == "xyz":
            return self.verts
        kk = self.k if k is None else k
        ev = torch.from_numpy(self.evals[:kk].astype(np.float64))
        vec = torch.from_numpy(self.evecs[:, :kk].astype(np.float64))
        if kind == "hks":
            return hks(ev, vec).float().numpy()
        if kind == "wks":
            return wks(ev, vec).float().numpy()
        raise KeyError(
            f"unknown descriptor {kind!r}; available: hks, wks, xyz"
            + "".join(f", {name}" for name in self.features)
        )

    def truncated(self, k: int) -> SpectralShape:
        """A view of this shape with only the first ``k`` eigenpairs."""
        if k > self.k:
            raise ValueError(f"{self.name}: has {self.k} eigenpairs, {k} requested")
        out = SpectralShape(**{**self.__dict__})
        out.evals = self.evals[:k]
        out.evecs = self.evecs[:, :k]
        return out
