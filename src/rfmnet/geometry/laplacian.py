"""Laplace-Beltrami discretizations: cotan Laplacian + lumped mass for meshes, the robust
Laplacian (Sharp & Crane 2020) for non-manifold meshes and point clouds.

Convention: ``L`` is the positive semi-definite stiffness matrix (weak Laplacian) and ``mass``
the lumped (diagonal) vertex areas, so the generalized eigenproblem is ``L φ = λ diag(mass) φ``.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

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
        import robust_laplacian

        k = int(min(n_neighbors, len(verts) - 1))
        L, M = robust_laplacian.point_cloud_laplacian(verts, n_neighbors=k)
        mass = np.asarray(M.diagonal(), dtype=np.float64)
    elif robust:
        import robust_laplacian

        L, M = robust_laplacian.mesh_laplacian(verts, np.ascontiguousarray(faces, dtype=np.int64))
        mass = np.asarray(M.diagonal(), dtype=np.float64)
    else:
        import potpourri3d as pp3d

        faces = np.ascontiguousarray(faces, dtype=np.int64)
        L = pp3d.cotan_laplacian(verts, faces, denom_eps=1e-10)
        mass = np.asarray(pp3d.vertex_areas(verts, faces), dtype=np.float64)
    mass = mass + MASS_EPS * float(mass.mean())
    L = sp.csc_matrix(L, dtype=np.float64)
    return L, mass
