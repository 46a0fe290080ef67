"""The partial benchmark's folders (SHREC'16 layout): one job per subject, the worker that writes
its shapes, and the folders' manifests (the geometry: :mod:`rfmnet.data.humans.partial`; the
pool: :func:`rfmnet.data.humans.generate.generate_humans`)::

    <root>/HUMANS_null/off/s08.off        subject s08 in the null pose (the first test pose): the
                                          full shape HUMANS/off/s08_p10.off, byte for byte
    <root>/HUMANS_cuts/off/s08_p11_c0.off copy 0 of s08 in test pose p11, cut by planes
    <root>/HUMANS_cuts/corres/s08_p11_c0.vts
                                          line i: 1-based vertex of HUMANS_null/off/s08.off at the
                                          body point of partial vertex i
    <root>/HUMANS_holes/...               the same poses and subjects, with holes
    <root>/HUMANS_{null,cuts,holes}/test.txt, manifest.json
    <root>/HUMANS_{null,cuts,holes}/train.txt, val.txt
                                          with ``train_copies``: the same for every training
                                          subject (null shape: its first training pose, partial
                                          shapes: its other training poses) and every validation
                                          subject (likewise in the validation poses)

A null shape's name is its subject's id, a ``_``-separated token of each of its partial shapes'
names and of no other (the rule by which :class:`~rfmnet.data.shapeset.ShapeSet` finds a partial
shape's full shape). A partial shape is written in the frame of its pose's full shape (that
``HUMANS/off/sSS_pPP.off``'s centroid and scale), so it lies on that full shape and its area is
the fraction of the body it keeps; the reader normalizes every shape again.

The jobs are posed in the parent from the dataset's manifest (each shape's recorded attempt), so
the partial folders can be added to a complete dataset without regenerating it; the worker
remeshes the null pose and every other test pose again (the same call as the dataset's, hence
the same meshes: the null shape is checked to be byte-identical) and draws, remeshes and writes
the partial shapes. Every draw derives from ``(seed, stream, subject, pose, kind, copy)``.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rfmnet.atomic import atomic_write_text
from rfmnet.data.humans import partial as PT
from rfmnet.data.humans import remesh as R
from rfmnet.data.humans.config import (
    PARTIAL_KINDS,
    HumansConfig,
    PartialConfig,
)
from rfmnet.data.humans.manifest import read_manifest, sha256_file, write_benchmark_manifests
from rfmnet.data.humans.poser import Poser, seeded_rng, shape_name
from rfmnet.errors import ShapeError
from rfmnet.geometry.io import read_shape, write_off
from rfmnet.geometry.normalize import normalize

logger = logging.getLogger("rfmnet.data.humans.generate")

# Seed stream of the partial shapes: SeedSequence([seed, PARTIAL, subject, pose, kind, copy]).
_PARTIAL = 7

#: Rough CPU cost (seconds on one core, 5k-vertex bodies) of a partial shape, for the log line.
SECONDS_PER_PARTIAL = 4.0


def null_name(subject: int) -> str:
    """The null shape of a subject: ``s08``."""
    return f"s{subject:02d}"


def partial_name(subject: int, pose: int, copy: int) -> str:
    """``s08_p11_c0``."""
    return f"{shape_name(subject, pose)}_c{copy}"


def partial_layout(
    config: HumansConfig, null_pose: int | None = None, split: str = "test"
) -> tuple[list[int], int, list[int]]:
    """``(subjects, null pose, the other poses)`` of a split of the partial benchmark (of the scan
    benchmark with ``null_pose=config.scan.null_pose``); ``null_pose`` indexes the split's poses
    (``None``: the partial config's for the test split, the first pose for the others)."""
    first = {
        "train": (0, config.n_train_subjects, 0, config.n_train_poses),
        "test": (
            config.n_train_subjects,
            config.n_test_subjects,
            config.n_train_poses,
            config.n_test_poses,
        ),
        "val": (
            config.n_train_subjects + config.n_test_subjects,
            config.n_val_subjects,
            config.n_train_poses + config.n_test_poses,
            config.n_val_poses,
        ),
    }
    s0, n_s, p0, n_p = first[split]
    subjects = list(range(s0, s0 + n_s))
    poses = list(range(p0, p0 + n_p))
    if null_pose is None:
        null_pose = config.partial.null_pose if split == "test" else 0
    null = poses.pop(null_pose)
    return subjects, null, poses


def partial_splits(config: HumansConfig) -> list[str]:
    """The splits the partial benchmark writes: the test split first (its shapes, files and
    lists are those of generator version 2), then training and validation with
    ``train_copies``."""
    if not config.partial.train_copies:
        return ["test"]
    return ["test", "train"] + (["val"] if config.n_val_subjects else [])


@dataclass
class BenchmarkJob:
    """One subject's share of a benchmark written beside the dataset (plain data: pickled
    to a worker); the partial and the scan benchmarks' jobs add their settings.

    Arrays: ``posed[name] [V, 3]`` the posed template of each of the subject's test shapes
    (``sSS_pPP``), ``faces [F, 3]`` the template's triangles.
    """

    subject: int
    null_pose: int
    poses: list[int]
    posed: dict[str, np.ndarray]
    faces: np.ndarray
    seed: int
    target_vertices: int
    iterations: int
    max_surface_distance: float
    folders: dict[str, str]  # kind ("null", "cuts", ...) -> folder
    base_folder: str  # the dataset's folder (the null shape must equal its file)
    split: str  # the subject's split: train, test or val (the scan benchmark: test)


@dataclass
class SubjectJob(BenchmarkJob):
    """The partial benchmark of one subject of ``split``."""

    partial: PartialConfig

    @property
    def copies(self) -> int:
        """Partial shapes per kind and other pose."""
        return self.partial.copies_of(self.split)


@dataclass
class SubjectResult:
    """What a worker wrote: ``{path relative to the root: sha256}`` per folder kind, and the
    manifest entries of the shapes."""

    subject: int
    files: dict[str, dict[str, str]] = field(default_factory=dict)
    shapes: dict[str, list[dict]] = field(default_factory=dict)


def subject_jobs(
    config: HumansConfig, poser: Poser, manifest: dict, root: Path, faces: np.ndarray
) -> list[SubjectJob]:
    """One job per subject of each split the benchmark writes (:func:`partial_splits`: the
    test subjects first), posed in the parent at the attempts ``manifest`` (the dataset's)
    records.

    Raises:
        ShapeError: the manifest lacks a shape, or posing does not reproduce its pose.
    """
    return [
        job
        for split in partial_splits(config)
        for job in benchmark_jobs(
            SubjectJob,
            config,
            poser,
            manifest,
            root,
            faces,
            None,
            config.partial_names(),
            split=split,
            partial=config.partial,
        )  # fmt: skip
    ]


def benchmark_jobs(
    job_type: type,
    config: HumansConfig,
    poser: Poser,
    manifest: dict,
    root: Path,
    faces: np.ndarray,
    null_pose: int | None,
    names: dict[str, str],
    split: str = "test",
    **settings,
) -> list:
    """One ``job_type`` (a :class:`BenchmarkJob`) per subject of ``split``, posed in the parent
    at the attempts ``manifest`` records; ``null_pose`` indexes the split's poses (``None``: see
    :func:`partial_layout`), ``names`` maps kinds to folder names, ``settings`` are the job
    type's own fields.

    Raises:
        ShapeError: the manifest lacks a shape, or posing does not reproduce its pose.
    """
    subjects, null, poses = partial_layout(config, null_pose, split)
    return [
        job_type(
            subject=s,
            null_pose=null,
            poses=poses,
            posed=pose_as_recorded(config, poser, manifest, s, [null, *poses]),
            faces=faces,
            seed=config.seed,
            target_vertices=config.target_vertices,
            iterations=config.remesh_iterations,
            max_surface_distance=config.max_surface_distance,
            folders={k: str(Path(root) / n) for k, n in names.items()},
            base_folder=str(Path(root) / config.name),
            split=split,
            **settings,
        )
        for s in subjects
    ]


def posed_jobs(config: HumansConfig, model, root: Path, make_jobs) -> list:
    """``make_jobs(config, poser, manifest, root, faces)`` with the subjects posed in this
    process at one torch thread (restored after) and the dataset's manifest read."""
    torch_threads = model.torch_threads(1)
    try:
        poser = Poser(config, model)
        manifest = read_manifest(Path(root) / config.name) or {}
        return make_jobs(config, poser, manifest, root, model.faces)
    finally:
        model.torch_threads(torch_threads)


def pose_as_recorded(
    config: HumansConfig, poser: Poser, manifest: dict, subject: int, poses: list[int]
) -> dict[str, np.ndarray]:
    """The posed template ``[V, 3]`` of each shape ``sSS_pPP`` of ``subject`` in ``poses``, at
    the attempt the dataset's ``manifest`` records.

    Raises:
        ShapeError: the manifest lacks a shape, or posing does not reproduce its pose.
    """
    recorded = {s["name"]: s for s in manifest.get("shapes", [])}
    posed = {}
    for p in poses:
        name = shape_name(subject, p)
        if name not in recorded:
            raise ShapeError(f"{config.name}'s manifest has no shape {name}; regenerate it")
        attempt = int(recorded[name]["attempt"])
        got, pose, verts = poser.posed(subject, p, attempt)
        if got != attempt or pose.as_dict() != recorded[name]["angles"]:
            raise ShapeError(
                f"{name}: posing again does not give the pose {config.name}'s manifest "
                "records (another anny or generator version?); delete the dataset's folders "
                "and generate them again"
            )
        posed[name] = verts
    return posed


def process_subject(job: SubjectJob) -> SubjectResult:
    """Write one subject's null shape and partial shapes (runs in a worker).

    Raises:
        ShapeError: a remeshing fails its checks three times, or no draw of a partial shape is
            accepted in ``partial.max_draws``.
    """
    result = SubjectResult(job.subject, files={k: {} for k in job.folders})
    null_pose = shape_name(job.subject, job.null_pose)
    null_verts, null_faces = _full_remesh(job, null_pose)  # in the null pose's frame
    name = null_name(job.subject)
    vn, _, _ = normalize(null_verts, null_faces)
    result.files["null"] = _write(Path(job.folders["null"]), name, vn, null_faces, None)
    entry = {"name": name, "subject": name, "pose": f"p{job.null_pose:02d}", "split": job.split}
    entry |= {"full_shape": null_pose, "n_vertices": len(null_verts)}
    entry["same_as_full_shape"] = _same_file(
        Path(job.folders["null"]), Path(job.base_folder), name, null_pose
    )
    result.shapes["null"] = [entry]
    for pose in job.poses:
        full = _full_remesh(job, shape_name(job.subject, pose))  # the frame to write in
        for kind_index, kind in enumerate(PARTIAL_KINDS):
            for copy in range(job.copies):
                files, entry = _partial_shape(
                    job, kind, kind_index, pose, copy, full, job.posed[null_pose], null_verts
                )
                result.files[kind].update(files)
                entry |= {"null_shape": name, "split": job.split}
                result.shapes.setdefault(kind, []).append(entry)
    return result


def _partial_shape(
    job: SubjectJob,
    kind: str,
    kind_index: int,
    pose: int,
    copy: int,
    full: tuple[np.ndarray, np.ndarray],
    null_template: np.ndarray,
    null_verts: np.ndarray,
) -> tuple[dict[str, str], dict]:
    """Draw, remesh and write one partial shape; ``full``: its pose's full shape (remeshed, in
    the posed frame), whose normalization the written shape gets. Returns ``(files, manifest
    entry)``."""
    name = partial_name(job.subject, pose, copy)
    pose_name = shape_name(job.subject, pose)
    verts, faces = job.posed[pose_name], job.faces
    piece, info, draws = _draw(job, kind, kind_index, pose, copy, verts, faces)
    total = float(PT.face_areas(verts, faces).sum())
    target = max(200, round(job.target_vertices * piece.area / total))  # the full shapes' density
    pv, pf = R.first_valid(
        lambda k: R.retry_remesh(
            piece.verts,
            piece.faces,
            target,
            job.iterations,
            job.max_surface_distance,
            k,
            open_mesh=True,
        ),
        f"{name} ({kind}) remeshed",
        problems=PT.partial_problems,
    )
    gt = PT.ground_truth(pv, piece, verts, faces, null_template, null_verts)
    _, area, center = normalize(*full)
    files = _write(Path(job.folders[kind]), name, (pv - center) / np.sqrt(area), pf, gt)
    entry = {
        "name": name,
        "subject": null_name(job.subject),
        "pose": f"p{pose:02d}",
        "copy": copy,
        "full_shape": pose_name,
        **info,
        "remeshed_area_fraction": round(R.mesh_area(pv, pf) / R.mesh_area(*full), 6),
        "draws": draws,
        "n_vertices": len(pv),
        "boundary_loops": PT.boundary_loops(pf),
    }
    return files, entry


def _full_remesh(job: SubjectJob, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The full shape ``name``'s remeshing: the dataset's call, so the dataset's mesh."""
    return R.first_valid(
        lambda k: R.retry_remesh(
            job.posed[name],
            job.faces,
            job.target_vertices,
            job.iterations,
            job.max_surface_distance,
            k,
        ),
        f"{name} remeshed",
    )


def _draw(
    job: SubjectJob, kind: str, kind_index: int, pose: int, copy: int, verts, faces
) -> tuple[PT.Piece, dict, int]:
    """The first accepted draw of a partial shape: ``(piece, info, number of draws)``."""
    rng = seeded_rng(job.seed, _PARTIAL, job.subject, pose, kind_index, copy)
    draw = PT.draw_cut if kind == "cuts" else PT.draw_holes
    for n in range(1, job.partial.max_draws + 1):
        out = draw(verts, faces, rng, job.partial)
        if out is not None:
            return out[0], out[1], n
    raise ShapeError(
        f"{partial_name(job.subject, pose, copy)} ({kind}): no draw accepted in "
        f"{job.partial.max_draws}; widen the area range of HumansConfig.partial or raise max_draws"
    )


def _write(
    folder: Path, name: str, verts: np.ndarray, faces: np.ndarray, corres: np.ndarray | None
) -> dict[str, str]:
    """Write ``off/NAME.off`` (and ``corres/NAME.vts``, 1-based, when ``corres`` is given);
    return ``{path relative to the root: sha256}``."""
    paths = [folder / "off" / f"{name}.off"]
    write_off(paths[0], verts, faces)
    if corres is not None:
        paths.append(folder / "corres" / f"{name}.vts")
        atomic_write_text(paths[1], "\n".join(str(int(i) + 1) for i in corres) + "\n")
    return {str(p.relative_to(folder.parent)): sha256_file(p) for p in paths}


def _same_file(folder: Path, base: Path, name: str, base_name: str) -> bool:
    """Whether the null shape ``folder/off/NAME.off`` is the dataset's ``BASE_NAME.off``."""
    other = base / "off" / f"{base_name}.off"
    mine = folder / "off" / f"{name}.off"
    if other.is_file() and other.read_bytes() == mine.read_bytes():
        return True
    if other.is_file():
        a, b = read_shape(mine)[0], read_shape(other)[0]
        logger.warning(
            "%s differs from %s (largest vertex offset %.3g; another pymeshlab version?); the "
            "partial shapes' ground truth holds for %s",
            mine,
            other,
            float(np.abs(a - b).max()) if a.shape == b.shape else float("nan"),
            mine,
        )
    return False


def write_partial_manifests(
    config: HumansConfig, root: Path, results: list[SubjectResult], versions: dict
) -> None:
    """Each partial folder's split lists (``test.txt``, with ``train_copies`` also ``train.txt``
    and ``val.txt``) and manifest (null first, the partial kinds after)."""
    write_benchmark_manifests(
        root,
        config.partial_names(),
        results,
        parent=config.name,
        kind_key="partial",
        settings=dataclasses.asdict(config.partial),
        config_key=config.partial_key().to_dict(),
        versions=versions,
        layout=lambda kind: _layout_note(config, kind),
    )


def _layout_note(config: HumansConfig, kind: str) -> str:
    null = config.partial_names()["null"]
    if kind == "null":
        return (
            "sSS: subject sSS in the null pose, the full shape each partial shape of sSS maps to "
            "(no corres/: the ground truth is in the partial folders)"
        )
    return (
        f"sSS_pPP_cK: copy K of subject sSS in pose pPP, {kind} (the split: the list file "
        f"that names it); its full shape is "
        f"{null}/off/sSS.off; corres/NAME.vts line i: 1-based vertex of that null shape at the "
        "body point of vertex i; written in the frame of the full shape "
        f"{config.name}/off/sSS_pPP.off"
    )
