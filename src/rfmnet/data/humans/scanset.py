"""The scan-like benchmark's folders (the partial benchmark's SHREC'16 layout): one job per test
subject, the worker that writes its shapes, the folders' manifests and the step that writes them
beside a complete dataset (the geometry: :mod:`rfmnet.data.humans.scan`)::

    <root>/HUMANS_scan_null/off/s08.off   subject s08 in the null pose (the first test pose): the
                                          full shape HUMANS/off/s08_p10.off, byte for byte (and
                                          HUMANS_null/off/s08.off of the partial benchmark)
    <root>/HUMANS_scan/off/s08_p11_c0.off copy 0 of s08 in test pose p11 as a scan: a point cloud
                                          (OFF, no faces) with missing patches and noise
    <root>/HUMANS_scan/corres/s08_p11_c0.vts
                                          line i: 1-based vertex of HUMANS_scan_null/off/s08.off
                                          at the body point of point i
    <root>/HUMANS_scan_ref/off/s08_p11_c0.off
                                          the reference of that scan: the clean mesh of s08 in
                                          p11 (HUMANS/off/s08_p11.off, byte for byte), with its
                                          corres/s08_p11_c0.vts on the same null shape
    <root>/HUMANS_scan{,_ref,_null}/test.txt, manifest.json
    <root>/HUMANS_scan{,_ref,_null}/val.txt
                                          with ``val_copies``: the same for every validation
                                          subject (null shape: its first validation pose, scans:
                                          its other validation poses)

``data=humans_scan`` and ``data=humans_scan_ref`` therefore score the same pairs, one with a scan
and one with a mesh as the source. A scan is written in the frame of its pose's full shape (so it
lies on that shape, up to the noise); the reader normalizes every shape again.

The null folder is the scan benchmark's own (not the partial benchmark's ``HUMANS_null``, whose
manifests record the partial settings): the two benchmarks are generated, checked and deleted
independently, and their null shapes are the same files (the manifest records
``same_as_full_shape``).

Every draw derives from ``(seed, SCAN, subject, pose, copy, step)``, ``step`` 0 for the patches,
1 for the sampling and 2 for the noise.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rfmnet.data.humans import partial as PT
from rfmnet.data.humans import partialset as PS
from rfmnet.data.humans import remesh as R
from rfmnet.data.humans import scan as SC
from rfmnet.data.humans.config import HumansConfig, ScanConfig
from rfmnet.data.humans.manifest import (
    package_versions,
    prepare_benchmark_folders,
    write_benchmark_manifests,
)
from rfmnet.data.humans.pool import map_in_pool, progress_bar
from rfmnet.data.humans.poser import Poser, seeded_rng, shape_name
from rfmnet.geometry.normalize import normalize

logger = logging.getLogger("rfmnet.data.humans.generate")

# Seed stream of the scans: SeedSequence([seed, SCAN, subject, pose, copy, step]).
_SCAN = 8
_PATCHES, _SAMPLING, _NOISE = 0, 1, 2

#: Rough CPU cost (seconds on one core, 5k-vertex bodies) of a scan and its reference.
SECONDS_PER_SCAN = 2.0


@dataclass
class ScanJob(PS.BenchmarkJob):
    """The scan benchmark of one subject of ``split`` (``folders``: ``scan``, ``ref``, ``null``;
    the null and reference meshes must equal the dataset's files)."""

    scan: ScanConfig

    @property
    def copies(self) -> int:
        """Scans per other pose."""
        return self.scan.copies_of(self.split)


def scan_splits(config: HumansConfig) -> list[str]:
    """The splits the scan benchmark writes: the test split first (its shapes and lists are
    those written before ``val_copies``), then the validation split with ``val_copies``."""
    return ["test"] + (["val"] if config.scan.val_copies and config.n_val_subjects else [])


def scan_jobs(
    config: HumansConfig, poser: Poser, manifest: dict, root: Path, faces: np.ndarray
) -> list[ScanJob]:
    """One job per subject of each split the benchmark writes (the test subjects first), posed
    in the parent at the attempts ``manifest`` (the dataset's) records."""
    return [
        job
        for split in scan_splits(config)
        for job in PS.benchmark_jobs(
            ScanJob,
            config,
            poser,
            manifest,
            root,
            faces,
            config.scan.null_pose if split == "test" else 0,
            config.scan_names(),
            split=split,
            scan=config.scan,
        )  # fmt: skip
    ]


def process_subject(job: ScanJob) -> PS.SubjectResult:
    """Write one subject's null shape, scans and their references (runs in a worker).

    Raises:
        ShapeError: a remeshing fails its checks three times, or no draw of the patches is
            accepted in ``scan.max_draws``.
    """
    result = PS.SubjectResult(job.subject, files={k: {} for k in job.folders})
    base = Path(job.base_folder)
    null_pose = shape_name(job.subject, job.null_pose)
    null_template = job.posed[null_pose]
    null_verts, null_faces = PS._full_remesh(job, null_pose)  # the dataset's mesh
    name = PS.null_name(job.subject)
    null_folder = Path(job.folders["null"])
    vn, _, _ = normalize(null_verts, null_faces)
    result.files["null"] = PS._write(null_folder, name, vn, null_faces, None)
    entry = {"name": name, "subject": name, "pose": f"p{job.null_pose:02d}", "split": job.split}
    entry |= {"full_shape": null_pose, "n_vertices": len(null_verts)}
    entry["same_as_full_shape"] = PS._same_file(null_folder, base, name, null_pose)
    result.shapes["null"] = [entry]
    for pose in job.poses:
        pose_name = shape_name(job.subject, pose)
        template = job.posed[pose_name]
        fv, ff = PS._full_remesh(job, pose_name)  # the reference mesh, and the scans' frame
        vn, area, center = normalize(fv, ff)
        whole = PT.Piece(template, job.faces, np.arange(len(job.faces)))
        ref_gt = PT.ground_truth(fv, whole, template, job.faces, null_template, null_verts)
        ref_folder = Path(job.folders["ref"])
        for copy in range(job.copies):
            scan_name = PS.partial_name(job.subject, pose, copy)
            points, gt, info = _scan(job, pose, copy, template, null_template, null_verts)
            scan = (points - center) / np.sqrt(area)
            result.files["scan"] |= PS._write(Path(job.folders["scan"]), scan_name, scan, None, gt)
            result.files["ref"] |= PS._write(ref_folder, scan_name, vn, ff, ref_gt)
            common = {
                "name": scan_name,
                "subject": name,
                "pose": f"p{pose:02d}",
                "copy": copy,
                "full_shape": pose_name,
                "null_shape": name,
                "split": job.split,
            }
            result.shapes.setdefault("scan", []).append(common | info)
            same = PS._same_file(ref_folder, base, scan_name, pose_name)
            ref = common | {"n_vertices": len(fv), "same_as_full_shape": same}
            result.shapes.setdefault("ref", []).append(ref)
    return result


def _scan(
    job: ScanJob,
    pose: int,
    copy: int,
    template: np.ndarray,
    null_template: np.ndarray,
    null_verts: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """One scan: ``(points [n, 3] in the posed frame, ground truth [n] on the null shape,
    manifest info)``."""
    cfg = job.scan
    piece, info, draws = _draw_patches(job, pose, copy, template)
    kept = piece.area / float(PT.face_areas(template, job.faces).sum())
    n = SC.scan_point_count(cfg, job.target_vertices, kept)
    rng = seeded_rng(job.seed, _SCAN, job.subject, pose, copy, _SAMPLING)
    points, face, bary = SC.sample_scan(piece, template, job.faces, n, rng)
    gt = SC.scan_ground_truth(face, bary, job.faces, null_template, null_verts)
    diagonal = SC.bbox_diagonal(template)
    edge = R.edge_length_for(R.mesh_area(template, job.faces), job.target_vertices)
    rng = seeded_rng(job.seed, _SCAN, job.subject, pose, copy, _NOISE)
    noisy = SC.add_noise(points, cfg.noise * diagonal, rng)
    info = info | {
        "n_points": n,
        "draws": draws,
        "noise_sigma_bbox": cfg.noise,
        "noise_sigma_edge": round(cfg.noise * diagonal / edge, 6),
    }
    return noisy, gt, info


def _draw_patches(
    job: ScanJob, pose: int, copy: int, template: np.ndarray
) -> tuple[PT.Piece, dict, int]:
    """The first accepted draw of a scan's missing patches: ``(piece, info, number of draws)``."""
    rng = seeded_rng(job.seed, _SCAN, job.subject, pose, copy, _PATCHES)
    return SC.draw_patches_until_accepted(
        template, job.faces, rng, job.scan,
        what=f"{PS.partial_name(job.subject, pose, copy)} (scan)",
        fix="lower HumansConfig.scan.max_holes or max_hole_area, or raise max_draws",
    )  # fmt: skip


def generate_scan(root: Path, config: HumansConfig, model, n_workers: int, progress: bool) -> None:
    """Write the scan benchmark's folders of ``config`` beside its complete dataset (posed from
    the dataset's manifest), the manifests last."""
    start = time.perf_counter()
    names = config.scan_names()
    prepare_benchmark_folders(root, names)
    jobs = PS.posed_jobs(config, model, root, scan_jobs)
    bar = progress_bar(len(jobs), f"{config.name} scans", progress, unit="subject")
    results = map_in_pool(process_subject, jobs, n_workers, bar)
    write_scan_manifests(config, root, results, package_versions())
    logger.info(
        "generated %s: %d null shapes, %d scans and their references in %.0f s with %d worker(s)",
        ", ".join(str(root / n) for n in names.values()),
        len(results),
        sum(len(r.shapes.get("scan", [])) for r in results),
        time.perf_counter() - start,
        n_workers,
    )


def write_scan_manifests(
    config: HumansConfig, root: Path, results: list[PS.SubjectResult], versions: dict
) -> None:
    """Each scan folder's ``test.txt`` and manifest."""
    write_benchmark_manifests(
        root,
        config.scan_names(),
        results,
        parent=config.name,
        kind_key="scan",
        settings=dataclasses.asdict(config.scan),
        config_key=config.scan_key().to_dict(),
        versions=versions,
        layout=lambda kind: _layout_note(config, kind),
    )


def _layout_note(config: HumansConfig, kind: str) -> str:
    null = config.scan_names()["null"]
    if kind == "null":
        return (
            "sSS: subject sSS in the null pose, the full shape each scan of sSS (and its "
            "reference) maps to"
        )
    what = (
        "a point cloud (no faces) with missing patches and noise, written in the frame of the "
        f"full shape {config.name}/off/sSS_pPP.off"
        if kind == "scan"
        else f"the clean mesh {config.name}/off/sSS_pPP.off of that scan's pose"
    )
    return (
        f"sSS_pPP_cK: copy K of subject sSS in test pose pPP: {what}; its full shape is "
        f"{null}/off/sSS.off; corres/NAME.vts line i: 1-based vertex of that null shape at the "
        "body point of vertex i"
    )
