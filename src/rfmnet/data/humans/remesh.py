"""Re-discretizing a posed body: isotropic remeshing, local refinement, quadric simplification,
marching cubes, area-uniform point sampling; mesh checks; nearest-vertex ground truth.

Pure functions of numpy arrays (no torch), run in worker processes. Every pymeshlab filter is
called with all its parameters: pymeshlab remembers the last value of an omitted parameter
across calls, which would make a result depend on what ran before it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rfmnet.errors import ShapeError
from rfmnet.geometry.sampling import sample_surface

#: Equilateral-triangle meshes have about twice as many faces as vertices; a triangle of edge
#: ``L`` has area ``sqrt(3)/4 L^2``, hence ``area ~ 2 V sqrt(3)/4 L^2``.
_AREA_PER_VERTEX_FACTOR = np.sqrt(3.0) / 2.0


#: The remeshing ends about 6% below the equilateral estimate on bodies (measured from 1k to
#: 8k vertices), so it aims that much higher.
_ISO_COUNT_CORRECTION = 1.06


def edge_length_for(area: float, n_vertices: int) -> float:
    """Edge length of an equilateral mesh with ``n_vertices`` vertices covering ``area``."""
    return float(np.sqrt(area / (_AREA_PER_VERTEX_FACTOR * n_vertices)))


def mesh_area(verts: np.ndarray, faces: np.ndarray) -> float:
    """Total area of a triangle mesh (``verts [V, 3]``, ``faces [F, 3]``)."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    return float(0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum())


def _meshset(verts: np.ndarray, faces: np.ndarray, face_quality: np.ndarray | None = None):
    import pymeshlab

    ms = pymeshlab.MeshSet()
    v = np.ascontiguousarray(verts, dtype=np.float64)
    f = np.ascontiguousarray(faces, dtype=np.int32)
    if face_quality is None:
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=v, face_matrix=f))
    else:
        q = np.ascontiguousarray(face_quality, dtype=np.float64)
        ms.add_mesh(pymeshlab.Mesh(vertex_matrix=v, face_matrix=f, f_scalar_array=q))
    return ms


def _current(ms) -> tuple[np.ndarray, np.ndarray]:
    m = ms.current_mesh()
    return (
        np.asarray(m.vertex_matrix(), dtype=np.float64),
        np.asarray(m.face_matrix(), dtype=np.int64),
    )


def isotropic_remesh(
    verts: np.ndarray,
    faces: np.ndarray,
    target_vertices: int,
    iterations: int = 10,
    max_surface_distance: float = 0.5,
    predecimate: float | None = 2.0,
    preserve_boundary: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Isotropic explicit remeshing to about ``target_vertices`` vertices (within ~5%).

    ``featuredeg=180`` disables crease detection: with pymeshlab's default (30 degrees) about a
    fifth of the input vertices stay in place, which would leak the template's vertices (and
    with them the ground truth) into the remeshed shape.

    The surface-distance check makes the remeshing cost grow with the input's density, so an
    input with more than ``predecimate * target_vertices`` vertices is first simplified to that
    many by quadric edge collapse (which moves the vertices too and keeps the surface within a
    small fraction of the target edge length); ``None`` skips this.

    Args:
        verts: ``[V, 3]`` input vertices.
        faces: ``[F, 3]`` input triangles.
        target_vertices: vertex count aimed at (sets the target edge length).
        iterations: remeshing iterations.
        max_surface_distance: edits moving the surface further than this fraction of the target
            edge length are rejected.
        predecimate: simplify denser inputs to this multiple of ``target_vertices`` first.
        preserve_boundary: the simplification keeps the boundary (of an open mesh) in place.

    Returns:
        ``verts [V', 3]``, ``faces [F', 3]``.
    """
    import pymeshlab

    length = edge_length_for(mesh_area(verts, faces), _ISO_COUNT_CORRECTION * target_vertices)
    ms = _meshset(verts, faces)
    if predecimate is not None and len(verts) > predecimate * target_vertices:
        _quadric_collapse(ms, int(predecimate * target_vertices), preserve_boundary)
    ms.meshing_isotropic_explicit_remeshing(
        iterations=int(iterations),
        adaptive=False,
        selectedonly=False,
        targetlen=pymeshlab.PureValue(length),
        featuredeg=180.0,
        checksurfdist=True,
        maxsurfdist=pymeshlab.PureValue(max_surface_distance * length),
        splitflag=True,
        collapseflag=True,
        swapflag=True,
        smoothflag=True,
        reprojectflag=True,
    )
    return _current(ms)


def retry_remesh(
    verts: np.ndarray,
    faces: np.ndarray,
    target_vertices: int,
    iterations: int,
    max_surface_distance: float,
    k: int,
    open_mesh: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Retry ``k`` (0 first) of :func:`isotropic_remesh`: each aims 10 vertices higher (another
    mesh). The full shapes and their partial ones (:mod:`rfmnet.data.humans.partialset`) are
    remeshed through this one call, so the same inputs give the same mesh; ``open_mesh``: keep
    the boundary of a partial shape while simplifying."""
    return isotropic_remesh(
        verts,
        faces,
        target_vertices + 10 * k,
        iterations,
        max_surface_distance,
        preserve_boundary=open_mesh,
    )


def refine_regions(
    verts: np.ndarray,
    faces: np.ndarray,
    rng: np.random.Generator,
    n_regions: int = 4,
    region_fraction: float = 0.04,
    levels: int = 2,
) -> tuple[np.ndarray, np.ndarray]:
    """Refine a mesh inside random balls ("dense" discretization): midpoint subdivision of the
    faces within ``n_regions`` balls of area about ``region_fraction`` each; the neighbours of
    split edges are split too, so the mesh stays conforming.

    Args:
        verts: ``[V, 3]``.
        faces: ``[F, 3]``.
        rng: picks the ball centers among the vertices.
        n_regions: number of balls.
        region_fraction: area fraction of each ball (radius ``sqrt(fraction * area / pi)``).
        levels: subdivisions (each splits every face in the balls into four).

    Returns:
        ``verts [V', 3]``, ``faces [F', 3]``.
    """
    import pymeshlab

    radius = np.sqrt(region_fraction * mesh_area(verts, faces) / np.pi)
    centers = verts[rng.choice(len(verts), size=n_regions, replace=False)]  # [R, 3]
    dist = np.linalg.norm(verts[:, None, :] - centers[None], axis=2).min(axis=1)  # [V]
    selected = (dist[faces] < radius).any(axis=1)  # [F]
    ms = _meshset(verts, faces, face_quality=selected.astype(np.float64))
    ms.compute_selection_by_condition_per_face(condselect="fq > 0.5")
    ms.meshing_surface_subdivision_midpoint(
        iterations=int(levels), threshold=pymeshlab.PureValue(0.0), selected=True
    )
    return _current(ms)


def quadric_simplify(
    verts: np.ndarray, faces: np.ndarray, target_vertices: int
) -> tuple[np.ndarray, np.ndarray]:
    """Refine once (midpoint), then quadric-error edge collapse to about ``target_vertices``
    ("qes" discretization: irregular, curvature-adapted triangles).

    Args:
        verts: ``[V, 3]``.
        faces: ``[F, 3]``.
        target_vertices: vertex count aimed at (``2 * target_vertices`` faces).

    Returns:
        ``verts [V', 3]``, ``faces [F', 3]``.
    """
    import pymeshlab

    ms = _meshset(verts, faces)
    ms.meshing_surface_subdivision_midpoint(
        iterations=1, threshold=pymeshlab.PureValue(0.0), selected=False
    )
    _quadric_collapse(ms, target_vertices)
    return _current(ms)


def _quadric_collapse(ms, target_vertices: int, preserve_boundary: bool = False) -> None:
    """Quadric edge collapse of the current mesh of ``ms`` to ``2 * target_vertices - 4``
    faces (a closed genus-0 mesh with that many faces has ``target_vertices`` vertices);
    ``preserve_boundary``: boundary vertices stay."""
    ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=int(2 * target_vertices - 4),
        targetperc=0.0,
        qualitythr=0.3,
        preserveboundary=bool(preserve_boundary),
        boundaryweight=1.0,
        preservenormal=True,
        preservetopology=True,
        optimalplacement=True,
        planarquadric=False,
        planarweight=0.001,
        qualityweight=False,
        autoclean=True,
        selected=False,
    )


def marching_cubes(
    verts: np.ndarray, faces: np.ndarray, target_vertices: int, scale: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Surface of a signed-distance grid, extracted by marching cubes ("mc" discretization).
    The cell size is estimated once, measured, and corrected once towards
    ``target_vertices``; holes the extraction leaves (up to 200 edges around) are closed and
    the largest connected component is kept.

    Args:
        verts: ``[V, 3]``.
        faces: ``[F, 3]``.
        target_vertices: vertex count aimed at.
        scale: multiplies the cell size (a retry with another grid).

    Returns:
        ``verts [V', 3]``, ``faces [F', 3]``.
    """
    area = mesh_area(verts, faces)
    cell = 1.3 * edge_length_for(area, target_vertices)
    v, f = _resample(verts, faces, cell)
    cell *= np.sqrt(len(v) / target_vertices) * scale
    v, f = _resample(verts, faces, cell)
    return largest_component(v, f)


def _resample(verts: np.ndarray, faces: np.ndarray, cell: float) -> tuple[np.ndarray, np.ndarray]:
    import pymeshlab

    ms = _meshset(verts, faces)
    ms.generate_resampled_uniform_mesh(
        cellsize=pymeshlab.PureValue(cell),
        offset=pymeshlab.PureValue(0.0),
        mergeclosevert=False,
        discretize=False,
        multisample=False,
        absdist=False,
    )
    # The extraction leaves holes where two parts of the body are less than a cell apart
    # (ambiguous cells, e.g. a hand on a thigh); the input is closed, so every hole is such
    # an artifact.
    ms.meshing_close_holes(
        maxholesize=200,
        selected=False,
        newfaceselected=False,
        selfintersection=False,
        refinehole=False,
        refineholeedgelen=pymeshlab.PureValue(cell),
    )
    return _current(ms)


def sample_cloud(
    verts: np.ndarray, faces: np.ndarray, n_points: int, rng: np.random.Generator
) -> np.ndarray:
    """``n_points`` independent points ``[n, 3]``, uniform with respect to area on the surface
    (:func:`rfmnet.geometry.sampling.sample_surface`)."""
    return sample_surface(verts, faces, n_points, rng)[0]


def connected_components(n_vertices: int, faces: np.ndarray) -> np.ndarray:
    """Component label ``[V]`` of every vertex (isolated vertices get their own label)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components as cc

    i = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    j = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    graph = coo_matrix((np.ones(len(i)), (i, j)), shape=(n_vertices, n_vertices))
    return cc(graph, directed=False)[1]


def largest_component(verts: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Keep the connected component with the most faces; drop unreferenced vertices."""
    labels = connected_components(len(verts), faces)
    face_labels = labels[faces[:, 0]]
    keep_label = np.bincount(face_labels).argmax()
    kept = faces[face_labels == keep_label]
    used = np.unique(kept)
    remap = np.full(len(verts), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return verts[used], remap[kept]


def mesh_problems(verts: np.ndarray, faces: np.ndarray) -> list[str]:
    """Reasons why a mesh is not one watertight, manifold, consistently oriented surface.

    Args:
        verts: ``[V, 3]``.
        faces: ``[F, 3]``.

    Returns:
        Human-readable problems; empty when the mesh is fine.
    """
    import trimesh

    problems = []
    if len(faces) == 0:
        return ["no faces"]
    mesh = trimesh.Trimesh(verts, faces, process=False)
    if not mesh.is_watertight:
        problems.append("not watertight")
    if not mesh.is_winding_consistent:
        problems.append("inconsistent face orientation")
    labels = connected_components(len(verts), faces)
    n_comp = len(np.unique(labels))
    if n_comp != 1:
        problems.append(f"{n_comp} connected components")
    if len(np.unique(faces)) != len(verts):
        problems.append("unreferenced vertices")
    if np.any(mesh.area_faces <= 0):
        problems.append("degenerate faces")
    return problems


#: Remeshings per shape (each slightly different) before the pose is re-drawn.
TRIES = 3


def first_valid(
    make: Callable[[int], tuple[np.ndarray, np.ndarray | None]],
    what: str,
    tries: int = TRIES,
    problems: Callable[[np.ndarray, np.ndarray], list[str]] | None = None,
) -> tuple[np.ndarray, np.ndarray | None]:
    """``make(k)`` for ``k = 0, 1, ...`` until the mesh passes ``problems`` (default
    :func:`mesh_problems`; clouds, ``faces is None``, always pass); raise ``ShapeError`` naming
    ``what`` after ``tries``."""
    problems = mesh_problems if problems is None else problems
    found: list[str] = []
    for k in range(tries):
        v, f = make(k)
        found = [] if f is None else problems(v, f)
        if not found:
            return v, f
    raise ShapeError(f"{what}: {', '.join(found)} (after {tries} tries)")


def nearest_vertices(points: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """Index ``[P]`` of the nearest row of ``verts [V, 3]`` for each of ``points [P, 3]``."""
    from scipy.spatial import cKDTree

    return np.asarray(cKDTree(verts).query(points)[1], dtype=np.int64)


def check_mesh(verts: np.ndarray, faces: np.ndarray, what: str) -> None:
    """Raise ``ShapeError`` naming ``what`` when ``mesh_problems`` finds anything."""
    problems = mesh_problems(verts, faces)
    if problems:
        raise ShapeError(f"{what}: {', '.join(problems)}")
