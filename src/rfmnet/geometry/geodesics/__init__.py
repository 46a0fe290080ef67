"""Geodesic distances: the batched heat method, intrinsic triangulations and the evaluation
oracle.

* :mod:`.heat` -- the heat method, many sources per solve (``HeatSolver``).
* :mod:`.intrinsic` -- tufted cover, mollification, intrinsic Delaunay flips.
* :mod:`.oracle` -- ``GeodesicOracle``: rows on demand, cached.
* :mod:`.matfile` -- the ``dist/*.mat`` reader and its checks, connected components.

Writing a dataset's full matrices into ``dist/*.mat`` needs its layout, so it is
:mod:`rfmnet.data.geodesics` (``python -m rfmnet.data.geodesics ROOT/NAME``).
"""

from rfmnet.geometry.geodesics.matfile import (
    check_dist_matrix,
    dist_mat_scale,
    load_dist_mat,
    mesh_components,
)
from rfmnet.geometry.geodesics.oracle import (
    METHODS,
    GeodesicOracle,
    geodesic_rows,
    make_solver,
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
