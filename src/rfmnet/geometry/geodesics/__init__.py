"""Geodesic distances: the batched heat method, intrinsic triangulations, the evaluation oracle
and the ``dist/*.mat`` writer (``python -m rfmnet.geometry.geodesics ROOT/NAME``).

* :mod:`.heat` -- the heat method, many sources per solve (``HeatSolver``).
* :mod:`.intrinsic` -- tufted cover, mollification, intrinsic Delaunay flips.
* :mod:`.oracle` -- ``GeodesicOracle``: rows on demand, cached; ``.mat`` reader and checks.
* :mod:`.writer` -- full matrices of a dataset into ``dist/*.mat``.
"""

from rfmnet.geometry.geodesics.oracle import (
    METHODS,
    GeodesicOracle,
    check_dist_matrix,
    dist_mat_scale,
    geodesic_rows,
    load_dist_mat,
    make_solver,
    mesh_components,
    shape_cache_key,
)

__all__ = [
    "METHODS",
    "GeodesicOracle",
    "check_dist_matrix",
    "dist_mat_scale",
    "geodesic_rows",
    "load_dist_mat",
    "make_solver",
    "mesh_components",
    "shape_cache_key",
]
