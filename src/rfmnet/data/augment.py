"""Point-cloud augmentation of the training shapes: DiffusionNet trained on meshes alone sees
other operators on a point cloud (PCA normals, k-nearest-neighbour gradients, the robust
Laplacian), and its maps of clouds fail where those of the same bodies as meshes do not.

:class:`CloudTwins` gives every training mesh ``copies`` point-cloud twins: as many points as the
mesh has vertices, sampled uniformly by area on its surface (seeded by the shape's name, the
copy and ``seed``), preprocessed as a test cloud would be (normalized again from the cloud's
own area estimate) and cached like any shape. Their ground truth comes from the mesh's: each
row's point is the cloud point nearest to the mesh's ground-truth vertex, the rule the embedded
``HUMANS_cloud`` variant is written with. :class:`~rfmnet.data.pairs.PairDataset` swaps a
training pair's shapes for twins with a probability (``data.cloud_augment``).

With ``scan`` (``data.cloud_scan``), every twin is a scan-like cloud instead, made as the
embedded scan benchmark makes its scans (:class:`~rfmnet.data.humans.ScanConfig`): missing
geodesic patches cut out of the mesh (:func:`rfmnet.data.humans.partial.draw_holes`), points
sampled uniformly by area on what is left (the mesh's density: ``kept area fraction x V``
points), and isotropic Gaussian noise of ``scan.noise`` times the mesh's bounding-box diagonal.
Mesh vertices inside a patch get no ground truth on the twin (-1).
"""

from __future__ import annotations

import dataclasses
import zlib
from typing import TYPE_CHECKING

import numpy as np
import scipy.spatial

from rfmnet.geometry.cache import OperatorCache
from rfmnet.geometry.preprocess import PreprocessConfig, preprocess_files
from rfmnet.geometry.sampling import sample_surface
from rfmnet.geometry.shape import SpectralShape

if TYPE_CHECKING:  # the generator's settings; imported where a scan twin is made
    from rfmnet.data.humans.benchmark_config import ScanConfig


class CloudTwins:
    """Point-cloud twins of the meshes of a shape set (see the module docstring).

    Twin ``c * n + i`` is copy ``c`` of shape ``i`` (``n = len(base)``); a shape that is a point
    cloud already is its own twin. Like a ``ShapeSet`` it has ``names``, ``shapes``,
    ``len()``, indexing and :meth:`pair_corres`.

    Args:
        base: the training ``ShapeSet`` (not a partial one).
        preprocess: its preprocessing options (``as_cloud`` is ignored).
        copies: twins per shape.
        seed: sampling seed.
        cache: operator cache of the twins.
        n_workers: preprocessing processes (default all cores).
        progress: progress bar.
        scan: make scan-like twins (missing patches and noise, see the module docstring) with
            these settings (``ScanConfig.MAKING`` and ``max_draws``; the benchmark's layout
            fields are not used); ``None``: clean clouds.
    """

    def __init__(
        self,
        base,
        preprocess: PreprocessConfig,
        copies: int = 1,
        seed: int = 0,
        cache: OperatorCache | None = None,
        n_workers: int | None = None,
        progress: bool = True,
        scan: ScanConfig | None = None,
    ):
        self.n_base, self.copies = len(base), int(copies)
        cfg = dataclasses.replace(preprocess, as_cloud=False)
        items, nearest = [], []
        for c in range(self.copies):
            for name, shape in zip(base.names, base.shapes, strict=True):
                if shape.is_cloud:
                    items.append(None)
                    nearest.append(None)
                    continue
                rng = np.random.default_rng([zlib.crc32(name.encode()), int(seed), c])
                if scan is None:
                    points, _, _ = sample_surface(shape.verts, shape.faces, shape.n_verts, rng)
                    kept = np.ones(shape.n_verts, bool)
                    tag = "cloud"
                else:
                    points, kept = scan_like(shape.verts, shape.faces, rng, scan, name)
                    tag = "scan"
                items.append((f"{name}~{tag}{c}", points, np.zeros((0, 3), np.int64)))
                # the cloud point nearest to every mesh vertex (ground truth carried over)
                near = scipy.spatial.cKDTree(points).query(shape.verts)[1]
                nearest.append(np.where(kept, near, -1))
        todo = [i for i, item in enumerate(items) if item is not None]
        made = preprocess_files(
            [items[i] for i in todo], cfg, cache, n_workers, progress, desc="cloud twins"
        )
        self.shapes: list[SpectralShape] = []
        self.names: list[str] = []
        done = dict(zip(todo, made, strict=True))
        for t in range(len(items)):
            mesh = base.shapes[t % self.n_base]
            twin = done.get(t, mesh)
            if t in done and mesh.corres is not None:
                twin.corres = _carry(mesh.corres, nearest[t], twin.vertex_map)
            self.shapes.append(twin)
            self.names.append(twin.name if t in done else base.names[t % self.n_base])

    def __len__(self) -> int:
        return len(self.shapes)

    def __getitem__(self, i: int) -> SpectralShape:
        return self.shapes[i]

    def twin(self, i: int, copy: int) -> int:
        """Index of copy ``copy`` of base shape ``i``."""
        return copy * self.n_base + i

    def pair_corres(self, i: int, other, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Ground-truth rows of the pair ``(self[i], other[j])`` (as ``ShapeSet.pair_corres``)."""
        return self.shapes[i].corres, other.shapes[j].corres


def scan_like(
    verts: np.ndarray,
    faces: np.ndarray,
    rng: np.random.Generator,
    scan: ScanConfig,
    name: str = "shape",
) -> tuple[np.ndarray, np.ndarray]:
    """A scan-like cloud of a mesh (see the module docstring): ``(points [n, 3], kept [V])``,
    ``kept`` the mesh vertices outside every missing patch.

    Raises:
        ShapeError: no draw of the patches is accepted in ``scan.max_draws`` (e.g. a mesh of
            many small components, whose discs detach parts).
    """
    from rfmnet.data.humans import scan as SC
    from rfmnet.data.humans.partial import face_areas

    verts = np.asarray(verts, np.float64)
    faces = np.asarray(faces, np.int64)
    full = float(face_areas(verts, faces).sum())
    piece, _, _ = SC.draw_patches_until_accepted(
        verts, faces, rng, scan,
        what=f"{name} (scan twin)",
        fix="lower data.cloud_scan.max_holes or max_hole_area, or raise max_draws",
    )  # fmt: skip
    n = SC.scan_point_count(scan, len(verts), piece.area / full)
    points, _, _ = sample_surface(piece.verts, piece.faces, n, rng)
    points = SC.add_noise(points, scan.noise * SC.bbox_diagonal(verts), rng)
    # a kept mesh vertex is copied into the piece exactly; a removed one is not in it
    gap = scipy.spatial.cKDTree(piece.verts).query(verts)[0]
    return points, gap <= 1e-12 * np.sqrt(full)


def _carry(corres: np.ndarray, nearest: np.ndarray, vertex_map: np.ndarray | None) -> np.ndarray:
    """A mesh's ground-truth rows ``[R]`` moved to its twin: ``nearest [V]`` is the raw cloud
    point of each mesh vertex, ``vertex_map`` the twin's raw-to-preprocessed map (-1 kept)."""
    out = np.full(len(corres), -1, np.int64)
    ok = corres >= 0
    ok[ok] = nearest[corres[ok]] >= 0  # rows whose vertex the twin lost (a missing patch)
    raw = nearest[corres[ok]]
    out[ok] = raw if vertex_map is None else vertex_map[raw]
    return out
