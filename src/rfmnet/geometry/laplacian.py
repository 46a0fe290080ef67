"""Laplace-Beltrami discretizations: cotan Laplacian + lumped mass for meshes, the robust
Laplacian (Sharp & Crane 2020) for non-manifold meshes and point clouds.

Convention: ``L`` is the positive semi-definite stiffness matrix (weak Laplacian) and ``mass``
the lumped (diagonal) vertex areas, so the generalized eigenproblem is ``L φ = λ diag(mass) φ``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from rfmnet.errors import ShapeError

MASS_EPS = 1e-8  # relative to the mean mass, added to every vertex (SPEC)


def laplacian_and_mass(
    verts: np.ndarray,
    faces: np.ndarray,
    *,
    robust: bool = False,
    n_neighbors: int = 30,
) -> tuple[sp.csc_matrix, np.ndarray]:
    """Stiffness matrix and lumped mass.

    Args:
        verts: ``[V, 3]`` float64.
        faces: ``[F, 3]`` int64; empty for a point cloud.
        robust: use the robust (tufted intrinsic Delaunay) mesh Laplacian, for non-manifold meshes.
        n_neighbors: neighbourhood size of the point-cloud Laplacian.

    Returns:
        ``L [V, V]`` (csc, symmetric PSD) and ``mass [V]`` (positive).
    """
    verts = np.ascontiguousarray(verts, dtype=np.float64)
    if len(faces) == 0:
        L, mass = point_cloud_laplacian(verts, n_neighbors)
    else:
        faces = np.ascontiguousarray(faces, dtype=np.int64)
        try:
            if robust:
                import robust_laplacian

                L, M = robust_laplacian.mesh_laplacian(verts, faces)
                mass = np.asarray(M.diagonal(), dtype=np.float64)
            else:
                import potpourri3d as pp3d

                L = pp3d.cotan_laplacian(verts, faces, denom_eps=1e-10)
                mass = np.asarray(pp3d.vertex_areas(verts, faces), dtype=np.float64)
        except RuntimeError as exc:  # geometry-central assertions on meshes it cannot handle
            raise ShapeError(
                f"cannot build the {'robust' if robust else 'cotan'} Laplacian of this mesh "
                f"({len(verts)} vertices, {len(faces)} faces): {exc}; validate it with "
                "rfmnet.geometry.checks.clean_shape first"
            ) from exc
    mass = mass + MASS_EPS * float(mass.mean())
    L = sp.csc_matrix(L, dtype=np.float64)
    return L, mass


def point_cloud_laplacian(
    verts: np.ndarray, n_neighbors: int = 30
) -> tuple[sp.spmatrix, np.ndarray]:
    """The robust point-cloud Laplacian (Sharp & Crane 2020) and its lumped mass.

    Args:
        verts: ``[V, 3]`` float64, ``V >= 3``.
        n_neighbors: neighbourhood size of the local triangulations (capped at ``V - 1``).

    Returns:
        ``L [V, V]`` sparse stiffness matrix and ``mass [V]`` (without ``MASS_EPS``).

    Raises:
        ShapeError: fewer than 3 points, or points whose local triangulation fails (e.g. all on
            one line).
    """
    import robust_laplacian

    verts = np.asarray(verts, dtype=np.float64)
    if len(verts) < 3:  # robust_laplacian crashes the process below 2 neighbours
        raise ShapeError(f"a point cloud needs at least 3 points, got {len(verts)}")
    k = int(min(n_neighbors, len(verts) - 1))
    # robust_laplacian's result depends on where the origin is (the total mass of a cloud moves
    # by ~0.3 % for an offset of a third of its size, 5 % for 30 sizes): centre it first, so
    # that the operators are translation invariant.
    centred = np.ascontiguousarray(verts - verts.mean(axis=0))
    try:
        L, M = robust_laplacian.point_cloud_laplacian(centred, n_neighbors=k)
    except RuntimeError as exc:  # geometry-central assertion, e.g. "unreferenced vertex"
        raise ShapeError(
            f"cannot build the Laplacian of this point cloud ({len(verts)} points): {exc}; the "
            "points may lie on a line or be too few around some point"
        ) from exc
    return L, np.asarray(M.diagonal(), dtype=np.float64)
