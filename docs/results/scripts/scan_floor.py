"""The error floor of a scan-like benchmark: the best geodesic error a matcher can reach when it
knows the clean surface exactly but, like every matcher, sees only the noisy points.

For each scan of ``<root>/<name>_scan`` (point ``i`` of the scan; its ground truth, line ``i``
of ``corres/<scan>.vts``, a vertex of the null shape), the *position oracle* sends the point to
the vertex of the clean posed mesh nearest to it (``<name>_scan_ref/off/<scan>.off``, the same
pose of the same body), carried to the null shape by the reference's own ground truth. Its
error is what is left when everything but the noise is solved: the noise moves a point along
the surface as well as off it, and no map can know where along the surface the point was drawn.
Errors are geodesic on the null shape (the evaluation's heat method), divided by the square
root of its area, x100, the unit of ``eval.py``.

    python docs/results/scripts/scan_floor.py data            # HUMANS, val and test splits
    python docs/results/scripts/scan_floor.py data --name HUMANS --split test
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from rfmnet.data.vts import read_vts
from rfmnet.geometry.geodesics import make_solver
from rfmnet.geometry.io import read_shape
from rfmnet.geometry.normalize import surface_area


def position_oracle(points: np.ndarray, ref_verts: np.ndarray, ref_to_null: np.ndarray):
    """``[P]`` null-shape vertices: each point's nearest vertex of the clean posed mesh
    ``ref_verts [V, 3]``, through ``ref_to_null [V]`` (0-based)."""
    _, nearest = cKDTree(ref_verts).query(points)
    return ref_to_null[nearest]


def pair_floor(
    points: np.ndarray,
    gt: np.ndarray,
    ref_verts: np.ndarray,
    ref_to_null: np.ndarray,
    null_verts: np.ndarray,
    null_faces: np.ndarray,
    solver=None,
) -> np.ndarray:
    """``[P]`` geodesic errors (x100, per sqrt of the null shape's area) of the position
    oracle for one scan: ``points [P, 3]`` with ground truth ``gt [P]`` on the null shape
    (``solver``: its heat solver, :func:`make_solver`, built here when not given)."""
    guess = position_oracle(points, ref_verts, ref_to_null)
    sources, inverse = np.unique(gt, return_inverse=True)
    solver = solver or make_solver(null_verts, null_faces, "heat")
    rows = solver(sources)  # [S, V]
    err = rows[inverse, guess]
    return 100.0 * err / np.sqrt(surface_area(null_verts, null_faces))


def split_floor(root: Path, name: str, split: str) -> list[tuple[str, float]]:
    """``[(scan, mean error)]`` for every scan of ``<name>_scan/<split>.txt``."""
    scans = (root / f"{name}_scan" / f"{split}.txt").read_text().split()
    out, nulls = [], {}  # one null shape and solver per subject, shared by its scans
    for scan in scans:
        subject = scan.split("_")[0]
        if subject not in nulls:
            v, f = read_shape(root / f"{name}_scan_null" / "off" / f"{subject}.off")
            nulls[subject] = (v, f, make_solver(v, f, "heat"))
        null_verts, null_faces, solver = nulls[subject]
        points, _ = read_shape(root / f"{name}_scan" / "off" / f"{scan}.off")
        gt = read_vts(root / f"{name}_scan" / "corres" / f"{scan}.vts", len(null_verts))
        ref_verts, _ = read_shape(root / f"{name}_scan_ref" / "off" / f"{scan}.off")
        ref_to_null = read_vts(
            root / f"{name}_scan_ref" / "corres" / f"{scan}.vts", len(null_verts)
        )
        err = pair_floor(points, gt, ref_verts, ref_to_null, null_verts, null_faces, solver)
        out.append((scan, float(err.mean())))
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("root", type=Path, help="data root holding <name>_scan{,_ref,_null}")
    parser.add_argument("--name", default="HUMANS")
    parser.add_argument("--split", nargs="+", default=["val", "test"])
    args = parser.parse_args(argv)
    for split in args.split:
        rows = split_floor(args.root, args.name, split)
        means = np.array([m for _, m in rows])
        print(
            f"{args.name}_scan {split}: {len(rows)} scans, position-oracle error "
            f"{means.mean():.2f} (per scan {means.min():.2f}-{means.max():.2f})"
        )


if __name__ == "__main__":
    main()
