"""The heat method for geodesic distance, many sources per solve.

Crane, Weischedel & Wardetzky, "Geodesics in Heat" (2013): for a source vertex ``s``

1. diffuse heat for a short time ``t``: ``(M + t L) u = delta_s`` (one backward Euler step);
2. normalize its gradient in every face: ``X = -grad u / |grad u|``;
3. integrate: ``L phi = div X``, then ``d = phi - phi[s]``.

``L`` is the cotan Laplacian (positive semidefinite), ``M`` the lumped mass matrix,
``t = t_coef * h^2`` with ``h`` the mean edge length, and the Poisson system is shifted by
``1e-6 I`` so that a Cholesky-type factorization exists; these are geometry-central's constants,
so the distances equal potpourri3d's per-source solvers (``MeshHeatMethodDistanceSolver``,
``PointCloudHeatSolver``) to solver rounding on the same triangulation.

Everything is intrinsic (it needs only edge lengths), which is what lets the robust variant run
on an intrinsic Delaunay triangulation or on the tufted cover of a point cloud
(:mod:`rfmnet.geometry.geodesics.intrinsic`).

What makes it fast is that steps 1 and 3 are linear: both matrices are factored once per shape,
``S`` sources are solved as one ``[V, S]`` right-hand side (CHOLMOD's supernodal Cholesky through
cholespy, on the CPU or a GPU), and the per-face gradient and the divergence are two sparse
matrices applied to the whole block. Only the normalization in step 2 is nonlinear, and it is
elementwise. Sources are processed in blocks of ``block`` columns, which bounds the work arrays
at about ``(3 V + 3 F) * block * 8`` bytes.

Notation: ``V`` vertices, ``F`` faces of the triangulation, ``S`` sources.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp
import torch

from rfmnet.errors import ShapeError
from rfmnet.geometry.geodesics.intrinsic import (
    Triangulation,
    _cot_weights,
    cloud_triangulation,
    face_areas_from_lengths,
    from_mesh,
    robust_mesh,
)
from rfmnet.geometry.sparse import to_torch_sparse

#: potpourri3d (geometry-central) triangulates each point of a cloud with its 30 nearest
#: neighbours, a fixed count: geodesics on a point cloud need more points than that
CLOUD_NEIGHBORS = 30
MIN_CLOUD_POINTS = CLOUD_NEIGHBORS + 1

log = logging.getLogger(__name__)

POISSON_SHIFT = 1e-6  # geometry-central: L + 1e-6 I, so the factorization exists
DEFAULT_BLOCK = 128


def _layout(lc: np.ndarray) -> np.ndarray:
    """``[F, 3, 2]`` planar corner positions of each face from its ``[F, 3]`` edge lengths."""
    l0, l1, l2 = lc[:, 0], lc[:, 1], lc[:, 2]  # |p0p1|, |p1p2|, |p2p0|
    safe = np.where(l0 > 0, l0, 1.0)
    x = (l0**2 + l2**2 - l1**2) / (2.0 * safe)
    y = np.sqrt(np.maximum(l2**2 - x**2, 0.0))
    p = np.zeros((len(lc), 3, 2))
    p[:, 1, 0] = l0
    p[:, 2, 0] = x
    p[:, 2, 1] = y
    return p


def merge_duplicate_faces(
    faces: np.ndarray, lc: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge faces that are the same triangle (same three vertices, same three edge lengths).

    The tufted cover of a point cloud holds every triangle of its local triangulations up to six
    times (three neighbourhoods, two sides); every copy contributes the same gradient and
    divergence, so one copy with a multiplicity does the work of all of them.

    Args:
        faces: ``[F, 3]`` corner vertices.
        lc: ``[F, 3]`` edge lengths (column ``c``: from corner ``c`` to ``c + 1``).

    Returns:
        ``faces [F', 3]`` with ascending corners, their lengths ``[F', 3]`` and ``count [F']``.
    """
    p = np.argsort(faces, axis=1, kind="stable")  # corners by vertex id
    rows = np.arange(len(faces))[:, None]
    fs = faces[rows, p]
    # length of the edge between corners i and j: lc[min] if j == min + 1 else lc[2] (0-2 edge)
    edge_of = np.array([[-1, 0, 2], [0, -1, 1], [2, 1, -1]])
    ls = np.stack(
        [lc[rows[:, 0], edge_of[p[:, a], p[:, b]]] for a, b in ((0, 1), (1, 2), (2, 0))], axis=1
    )
    key = np.concatenate([fs.astype(np.float64), ls], axis=1)
    _, first, count = np.unique(key, axis=0, return_index=True, return_counts=True)
    return fs[first], ls[first], count.astype(np.float64)


def _cholesky(matrix: sp.spmatrix, device: torch.device):
    """Supernodal sparse Cholesky factor of an SPD matrix (CHOLMOD, through cholespy; on a GPU
    its solves run there). ``solve(b, x)`` takes ``[V, S]`` float64 tensors on ``device``.

    Raises:
        ValueError: the matrix is not positive definite.
    """
    from cholespy import CholeskySolverD, MatrixType

    m = sp.coo_matrix(matrix)
    m.sum_duplicates()
    return CholeskySolverD(
        m.shape[0],
        torch.from_numpy(m.row.astype(np.int32)).to(device),
        torch.from_numpy(m.col.astype(np.int32)).to(device),
        torch.from_numpy(m.data.astype(np.float64)).to(device),
        MatrixType.COO,
    )


def _torch_csr(vals, rows, cols, shape, device) -> torch.Tensor:
    """A float64 torch CSR matrix (its products with dense blocks use every core)."""
    m = sp.csr_matrix((vals, (rows, cols)), shape=shape)
    return to_torch_sparse(m, dtype=torch.float64, layout="csr").to(device)


def _locality_rank(faces: np.ndarray, n: int) -> np.ndarray:
    """``[V]`` new index of every vertex along a reverse Cuthill-McKee order: neighbouring faces
    then read neighbouring rows of the ``[V, S]`` blocks (a cloud's points come in any order)."""
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    i = faces.reshape(-1)
    j = faces[:, [1, 2, 0]].reshape(-1)
    adj = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()
    order = np.asarray(reverse_cuthill_mckee(adj + adj.T, symmetric_mode=True), dtype=np.int64)
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    return rank


def _cotan_stiffness(faces: np.ndarray, w: np.ndarray, n: int) -> sp.csr_matrix:
    """``[n, n]`` cotan stiffness matrix from the half-cotangent ``w [F, 3]`` of each halfedge."""
    tail, tip = faces.reshape(-1), faces[:, [1, 2, 0]].reshape(-1)
    wv = w.reshape(-1)
    return sp.coo_matrix(
        (
            np.concatenate([-wv, -wv, wv, wv]),
            (np.concatenate([tail, tip, tail, tip]), np.concatenate([tip, tail, tail, tip])),
        ),
        shape=(n, n),
    ).tocsr()


def _gradient_divergence(
    faces: np.ndarray, lc: np.ndarray, w: np.ndarray, n: int, device: torch.device
) -> tuple[torch.Tensor, torch.Tensor]:
    """Sparse per-face gradient ``[2F, n]`` and divergence ``[n, 2F]`` operators on ``device``.

    Args:
        faces: ``[F, 3]`` corner vertices.
        lc: ``[F, 3]`` corner lengths (the face's planar layout).
        w: ``[F, 3]`` half-cotangent weight opposite each halfedge.
        n: vertex count.
        device: where the operators live.
    """
    # gradient direction per face (times 2 * area, which normalization removes):
    # g = sum_c u[c] * rot90(p[c + 2] - p[c + 1]), rot90(x, y) = (-y, x); rows 0..F-1 hold
    # the x components, rows F..2F-1 the y components (contiguous halves for the norm)
    p = _layout(lc)
    opp = np.roll(p, -2, axis=1) - np.roll(p, -1, axis=1)  # [F, 3, 2]: edge opposite c
    rot = np.stack([-opp[..., 1], opp[..., 0]])  # [2, F, 3]
    nf = len(faces)
    rows = np.broadcast_to((np.arange(2)[:, None] * nf + np.arange(nf))[:, :, None], rot.shape)
    cols = np.broadcast_to(faces[None], rot.shape)
    grad = _torch_csr(rot.reshape(-1), rows.reshape(-1), cols.reshape(-1), (2 * nf, n), device)
    # divergence of a per-face field X: for halfedge a->b with planar vector e,
    # val = w * <e, X> goes to a with +, to b with - (the integral of <grad hat_a, X>)
    e = np.roll(p, -1, axis=1) - p  # [F, 3, 2] halfedge vectors
    val = np.moveaxis(w[..., None] * e, -1, 0)  # [2, F, 3]
    tails = np.broadcast_to(faces[None], val.shape)
    tips = np.broadcast_to(faces[None][:, :, [1, 2, 0]], val.shape)
    div = _torch_csr(
        np.concatenate([val, -val]).reshape(-1),
        np.concatenate([tails, tips]).reshape(-1),
        np.concatenate([rows, rows]).reshape(-1),
        (n, 2 * nf),
        device,
    )
    return grad, div


class HeatSolver:
    """Heat-method distances on one triangulation: factor once, solve blocks of sources.

    Args:
        tri: the triangulation (e.g. :func:`~rfmnet.geometry.geodesics.intrinsic.robust_mesh`).
        t_coef: diffusion time in units of the squared mean edge length (1 = the paper's).
        block: sources per solve (memory ``~(3V + 3F) * block * 8`` bytes).
        device: where the factors live and the blocks are solved (``"cuda"`` for a GPU); the
            triangulation and the matrices are built on the CPU.

    Raises:
        ValueError: a vertex has no area, or a matrix is not positive definite (a triangulation
            with negative cotan weights: use the intrinsic Delaunay one).
    """

    def __init__(
        self,
        tri: Triangulation,
        t_coef: float = 1.0,
        block: int = DEFAULT_BLOCK,
        device: str | torch.device = "cpu",
    ):
        self.n_verts = n = tri.n_verts
        self.block = max(1, int(block))
        self.device = torch.device(device)
        faces, lc, count = merge_duplicate_faces(tri.faces, tri.corner_lengths())
        self._rank = _locality_rank(faces, n)
        faces = self._rank[faces]
        area = face_areas_from_lengths(lc) * count
        w = _cot_weights(lc) * count[:, None]  # [F, 3] half-cotangent opposite each halfedge
        lap = _cotan_stiffness(faces, w, n)
        mass = np.bincount(faces.reshape(-1), np.repeat(area / 3.0, 3), minlength=n)
        if (mass <= 0).any():
            raise ValueError(
                f"{int((mass <= 0).sum())} vertices have no area (isolated or in degenerate "
                "faces only); remove them before computing geodesics"
            )
        h = tri.mean_edge_length()
        self.t = float(t_coef) * h * h
        self._heat = _cholesky(sp.diags(mass) + self.t * lap, self.device)
        self._poisson = _cholesky(lap + (POISSON_SHIFT / tri.sheets) * sp.identity(n), self.device)

        self._grad, self._div = _gradient_divergence(faces, lc, w, n, self.device)
        self._rank_t = torch.from_numpy(self._rank).to(self.device)
        self._n_faces = len(faces)
        self._work: tuple[torch.Tensor, ...] | None = None

    def _buffers(self, s: int) -> tuple[torch.Tensor, ...]:
        """Work arrays for a block of ``s`` sources, reused from block to block: fresh ones cost
        a page fault per 4 KB, which took longer than the products themselves."""
        if self._work is None or self._work[0].shape[1] != s:
            n, nf = self.n_verts, self._n_faces
            kw = {"dtype": torch.float64, "device": self.device}
            self._work = (
                torch.zeros(n, s, **kw),  # right-hand side (kept zero between blocks)
                torch.empty(n, s, **kw),  # heat, then distance
                torch.empty(2 * nf, s, **kw),  # gradient
                torch.empty(nf, s, **kw),  # its norm
                torch.empty(n, s, **kw),  # divergence
            )
        return self._work

    def _solve_block(self, sources: np.ndarray, out: torch.Tensor) -> None:
        """Distances from ``sources [s]`` into ``out [s, V]`` (a CPU tensor of any float type)."""
        s = len(sources)
        rhs, u, g, norm, b = self._buffers(s)
        cols = torch.arange(s, device=self.device)
        rows = self._rank_t[torch.from_numpy(sources).to(self.device)]
        rhs[rows, cols] = 1.0
        self._heat.solve(rhs, u)  # [V, S]
        rhs[rows, cols] = 0.0
        torch.mm(self._grad, u, out=g)  # [2F, S]
        gxy = g.view(2, self._n_faces, s)  # x and y components
        torch.mul(gxy[0], gxy[0], out=norm)
        norm.addcmul_(gxy[1], gxy[1]).sqrt_().clamp_min_(torch.finfo(torch.float64).tiny)
        gxy.div_(norm)  # a zero gradient stays zero
        torch.mm(self._div, g, out=b)  # [V, S]
        self._poisson.solve(b, u)  # [V, S]
        phi = u.T  # [S, V]
        phi = (phi - phi[cols, rows][:, None]).to(out.dtype)  # 0 at the source
        if self.device.type == "cpu":
            torch.index_select(phi, 1, self._rank_t, out=out)  # the input's vertex order
        else:
            out.copy_(phi[:, self._rank_t])

    def rows(self, sources: np.ndarray, dtype: np.dtype = np.float64) -> np.ndarray:
        """``[S, V]`` distances from every source to every vertex, in ``dtype``."""
        sources = np.asarray(sources, dtype=np.int64)
        out = np.empty((len(sources), self.n_verts), dtype=dtype)
        target = torch.from_numpy(out)
        for start in range(0, len(sources), self.block):
            stop = min(start + self.block, len(sources))
            self._solve_block(sources[start:stop], target[start:stop])
        return out


def mesh_solver(verts: np.ndarray, faces: np.ndarray, robust: bool = True, **kw) -> HeatSolver:
    """:class:`HeatSolver` on a mesh: intrinsic Delaunay (``robust``) or its own triangles."""
    tri = robust_mesh(verts, faces) if robust else from_mesh(verts, faces)
    return HeatSolver(tri, **kw)


def cloud_solver(points: np.ndarray, **kw) -> HeatSolver:
    """:class:`HeatSolver` on a point cloud: the tufted cover of its local triangulations.

    Raises:
        ShapeError: fewer than ``MIN_CLOUD_POINTS`` points (potpourri3d's own message blames
            its neighbour count "k").
    """
    import potpourri3d as pp3d

    points = np.ascontiguousarray(points, dtype=np.float64)
    if len(points) < MIN_CLOUD_POINTS:
        raise ShapeError(
            f"point cloud of {len(points)} points: geodesic distances on a point cloud need at "
            f"least {MIN_CLOUD_POINTS} (potpourri3d triangulates each point with its "
            f"{CLOUD_NEIGHBORS} nearest neighbours, a fixed count); use a denser cloud, a mesh, "
            "or a precomputed dist/*.mat"
        )
    local = pp3d.PointCloudLocalTriangulation(points, True).get_local_triangulation()
    tris = local.reshape(-1, 3)
    tris = tris[(tris >= 0).all(axis=1)]
    return HeatSolver(cloud_triangulation(points, tris), **kw)
