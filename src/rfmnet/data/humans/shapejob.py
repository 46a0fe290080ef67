"""One shape's work unit, run in a worker: remesh the posed template, check the result, compute
the ground truth, normalize and write the shape and its variants
(:func:`process_shape`; the pool and the re-posing of rejected shapes:
:mod:`rfmnet.data.humans.generate`, which re-exports every name here).

A job and its result are plain data (:class:`ShapeJob`, :class:`ShapeResult`): they are pickled
to and from the spawned workers, which never import torch.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rfmnet.atomic import atomic_write_text
from rfmnet.data.humans import remesh as R
from rfmnet.data.humans.config import VariantConfig
from rfmnet.data.humans.manifest import sha256_file
from rfmnet.data.humans.poser import seeded_rng
from rfmnet.errors import ConfigError, ShapeError
from rfmnet.geometry.io import write_off
from rfmnet.geometry.normalize import normalize

# Seed stream of the variants: SeedSequence([seed, VARIANT, ...indices]) (the others: posing).
_VARIANT = 5


@dataclass
class ShapeJob:
    """One shape to remesh and write. Arrays: ``verts [V, 3]`` posed template, ``faces [F, 3]``."""

    name: str
    split: str
    attempt: int
    verts: np.ndarray
    faces: np.ndarray
    seed: int
    index: int
    target_vertices: int
    iterations: int
    max_surface_distance: float
    folders: dict[str, str]  # dataset name -> folder (the base one and, for test shapes, variants)
    base_name: str
    variants: tuple[VariantConfig, ...] = ()


@dataclass
class ShapeResult:
    """What a worker reports: the files written (relative to the data root) and their hashes,
    or the reason the shape was rejected."""

    name: str
    attempt: int
    ok: bool
    reason: str = ""
    files: dict[str, str] = field(default_factory=dict)
    counts: dict[str, int] = field(default_factory=dict)


def _write_shape(
    folder: Path, name: str, verts: np.ndarray, faces: np.ndarray | None, corres: np.ndarray
) -> dict[str, str]:
    """Normalize and write ``off/NAME.off`` and ``corres/NAME.vts`` (1-based); return
    ``{path relative to the data root: sha256}``."""
    vn, _, _ = normalize(verts, np.zeros((0, 3), np.int64) if faces is None else faces)
    off, vts = folder / "off" / f"{name}.off", folder / "corres" / f"{name}.vts"
    write_off(off, vn, faces)
    atomic_write_text(vts, "\n".join(str(int(i) + 1) for i in corres) + "\n")
    root = folder.parent
    return {str(p.relative_to(root)): sha256_file(p) for p in (off, vts)}


def _variant_shape(
    job: ShapeJob, variant: VariantConfig, base: tuple[np.ndarray, np.ndarray], k: int
) -> tuple[np.ndarray, np.ndarray | None]:
    target = variant.target_vertices or job.target_vertices
    rng = seeded_rng(job.seed, _VARIANT, job.index, zlib.crc32(variant.suffix.encode()), k)
    if variant.kind == "iso":
        return _remesh(job, target, k)
    if variant.kind == "dense":
        return R.refine_regions(
            *base, rng, variant.n_regions, variant.region_fraction, variant.refine_levels
        )
    if variant.kind == "qes":
        return R.quadric_simplify(job.verts, job.faces, target + 10 * k)
    if variant.kind == "mc":
        return R.marching_cubes(job.verts, job.faces, target, scale=1.0 + 0.04 * k)
    if variant.kind == "cloud":
        return R.sample_cloud(job.verts, job.faces, target, rng), None
    raise ConfigError(f"unknown variant kind {variant.kind!r}")


def _remesh(job: ShapeJob, target: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Isotropic remeshing; retry ``k`` aims 10 vertices higher per retry (another mesh)."""
    return R.retry_remesh(job.verts, job.faces, target, job.iterations, job.max_surface_distance, k)


def process_shape(job: ShapeJob) -> ShapeResult:
    """Remesh, check, compute ground truth, normalize and write one shape (and its variants).

    Runs in a worker. A remeshing that fails the checks is retried with a slightly different
    target (or grid, or random draw); nothing is written unless the base remeshing and every
    variant pass, else the shape comes back with ``ok=False`` and the reason (and the parent
    re-poses it).
    """
    try:
        base = R.first_valid(lambda k: _remesh(job, job.target_vertices, k), f"{job.name} remeshed")
        outputs = {job.base_name: (base, R.nearest_vertices(job.verts, base[0]))}
        for variant in job.variants:
            shape = R.first_valid(
                lambda k, variant=variant: _variant_shape(job, variant, base, k),
                f"{job.name} {variant.kind} variant",
            )
            outputs[f"{job.base_name}{variant.suffix}"] = (
                shape,
                R.nearest_vertices(job.verts, shape[0]),
            )
    except ShapeError as exc:
        return ShapeResult(job.name, job.attempt, ok=False, reason=str(exc))
    result = ShapeResult(job.name, job.attempt, ok=True)
    for dataset, ((v, f), corres) in outputs.items():
        result.files.update(_write_shape(Path(job.folders[dataset]), job.name, v, f, corres))
        result.counts[dataset] = len(v)
    return result
