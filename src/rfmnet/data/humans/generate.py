"""Generating the dataset: subjects x poses, remeshing in worker processes, the manifest
(posing: :mod:`rfmnet.data.humans.poser`; one shape's work in a worker:
:mod:`rfmnet.data.humans.shapejob`; manifests and completeness:
:mod:`rfmnet.data.humans.manifest`).

Pipeline (``generate_humans``):

1. The parent builds (or loads) the anny model once, draws the subjects and the poses.
2. For every shape it poses the template (cheap torch) and rejects self-intersecting poses
   (anny's ``SelfInterpenetrationModule``), re-drawing the pose with more spread limbs.
3. Workers (``concurrent.futures``, spawn start method: they never import torch) remesh each
   posed template independently, check that the result is one watertight component, compute the
   ground truth (nearest remeshed vertex of every template vertex), normalize (area-weighted
   centroid at the origin, unit area) and write ``off/NAME.off`` and ``corres/NAME.vts``. Test
   shapes also get their re-discretizations (sibling datasets ``<name><suffix>``). A failed
   check sends the shape back to step 2 with the next attempt (bounded by ``max_attempts``).
4. ``train.txt``, ``test.txt``, ``val.txt``, one manifest per variant folder, then the main
   manifest (config, versions, every file with its SHA-256), written last and atomically: a
   folder counts as complete only when its manifest matches the requested config and its files
   exist.
5. With ``config.partial``: the partial benchmark of the test split (``<name>_null``,
   ``<name>_cuts``, ``<name>_holes``), one worker job per test subject, posed again from the
   dataset's manifest (:mod:`rfmnet.data.humans.partialset`). The dataset does not depend on
   it (its manifest records the config without ``partial``), so adding the partial folders to a
   complete dataset runs this step alone.
6. With ``config.scan``: the scan-like benchmark of the test split (``<name>_scan``,
   ``<name>_scan_ref``, ``<name>_scan_null``) in the same way
   (:mod:`rfmnet.data.humans.scanset`), independent of the dataset and of step 5.

The generator writes only into folders it owns: a folder it creates gets a placeholder manifest
before anything else, and an existing folder without one of its manifests (a user's dataset) is
an error before any file is touched (``check_owned``).

Every random draw derives from ``(config.seed, what, indices)`` through
``numpy.random.SeedSequence``, never from the order in which workers finish, so the same config
gives byte-identical files whatever the number of workers.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import os
import time
from pathlib import Path

from rfmnet.data.humans import partialset as PS
from rfmnet.data.humans import poses as P
from rfmnet.data.humans import scanset as SS
from rfmnet.data.humans.config import PARTIAL_KINDS, HumansConfig
from rfmnet.data.humans.manifest import (
    check_owned,
    claim_folder,
    clear_generated,
    dataset_names,
    is_complete,
    package_versions,
    partial_complete,
    prepare_benchmark_folders,
    scan_complete,
    split_of,
    write_splits_and_manifests,
)
from rfmnet.data.humans.pool import map_in_pool, pool, progress_bar
from rfmnet.data.humans.poser import Poser, split_names, val_names
from rfmnet.data.humans.shapejob import (  # re-exported: imported from here too
    ShapeJob,
    ShapeResult,
    process_shape,
)
from rfmnet.errors import ConfigError, ShapeError

logger = logging.getLogger(__name__)


#: Rough CPU costs (seconds on one core; measured on 5k-vertex bodies) for the log line only.
_SECONDS_PER_SHAPE = 0.35  # posing, ground truth, writing
_SECONDS_PER_1K_ISO = 0.55  # isotropic remeshing, per 1,000 target vertices
_SECONDS_PER_VARIANT = {"dense": 0.2, "qes": 1.6, "mc": 1.0, "cloud": 0.1}
_SECONDS_MODEL_BUILD = 180.0


# ------------------------------------------------------------------------------------------
# Time estimates (for the log line only).


def estimate_seconds(config: HumansConfig, n_workers: int, model_cached: bool) -> float:
    """Rough wall time of a generation on idle cores (for the log line only)."""
    train, test = split_names(config)
    test = test + val_names(config)  # validation shapes get the variants too
    per_shape = _SECONDS_PER_SHAPE + _SECONDS_PER_1K_ISO * config.target_vertices / 1000
    per_test = sum(
        _SECONDS_PER_1K_ISO * (v.target_vertices or config.target_vertices) / 1000
        if v.kind == "iso"
        else _SECONDS_PER_VARIANT[v.kind]
        for v in config.variants
    )
    work = per_shape * (len(train) + len(test)) + per_test * len(test)
    if config.partial is not None:
        work += partial_seconds(config)
    if config.scan is not None:
        work += scan_seconds(config)
    seconds = work / max(n_workers, 1) + 15.0  # + model loading and worker start-up
    return seconds + (0.0 if model_cached else _SECONDS_MODEL_BUILD)


def partial_seconds(config: HumansConfig) -> float:
    """Rough CPU seconds of the partial benchmark (remeshing every shape of a subject again, and
    its partial shapes), over the splits it writes."""
    remesh = _SECONDS_PER_1K_ISO * config.target_vertices / 1000
    per_partial = PS.SECONDS_PER_PARTIAL * config.target_vertices / 5000
    total = 0.0
    for split in PS.partial_splits(config):
        subjects, _, others = PS.partial_layout(config, split=split)
        n_partial = len(others) * len(PARTIAL_KINDS) * config.partial.copies_of(split)
        total += len(subjects) * ((len(others) + 1) * remesh + n_partial * per_partial)
    return total


def scan_seconds(config: HumansConfig) -> float:
    """Rough CPU seconds of the scan benchmark (remeshing every shape of a subject again, its
    scans and their references), over the splits it writes."""
    remesh = _SECONDS_PER_1K_ISO * config.target_vertices / 1000
    total = 0.0
    for split in SS.scan_splits(config):
        subjects, _, others = PS.partial_layout(config, 0, split)
        n_scans = len(others) * config.scan.copies_of(split)
        total += len(subjects) * ((len(others) + 1) * remesh + n_scans * SS.SECONDS_PER_SCAN)
    return total


# ------------------------------------------------------------------------------------------
# Entry points.


def generate_humans(
    root: Path,
    config: HumansConfig | None = None,
    n_workers: int | None = None,
    progress: bool = True,
) -> Path:
    """Generate (or regenerate) a human dataset and its variants under ``root``.

    Skips all work when ``root/<config.name>`` is already complete for ``config``.

    Args:
        root: data root (the dataset goes to ``root/<config.name>``, variants beside it).
        config: what to generate (default ``HumansConfig()``).
        n_workers: remeshing processes (default ``min(2, cpu count)``; 0 runs in this process).
        progress: show a progress bar.

    Returns:
        The dataset folder ``root/<config.name>``.
    """
    config = HumansConfig() if config is None else config
    config.validate()
    root = Path(root)
    folder = root / config.name
    if is_complete(folder, config):
        logger.info("%s is complete for this config; nothing to generate", folder)
        return folder
    check_owned(root, config)
    if n_workers is None:
        n_workers = min(2, os.cpu_count() or 1)
    if n_workers < 0:
        raise ConfigError(f"n_workers={n_workers} must be >= 0 (--workers / data.n_workers)")

    from rfmnet.data.humans.model import load_body_model

    model = load_body_model(config.topology)
    full = config.without_partial()  # the dataset and its variants do not depend on partial
    if not is_complete(folder, full):
        _generate_full(root, full, model, n_workers, progress)
    if config.partial is not None and not partial_complete(root, config):
        _generate_partial(root, config, model, n_workers, progress)
    if config.scan is not None and not scan_complete(root, config):
        SS.generate_scan(root, config, model, n_workers, progress)
    return folder


def _generate_full(root: Path, config: HumansConfig, model, n_workers: int, progress: bool) -> None:
    """Write the dataset ``root/<config.name>`` and its variants (``config`` without
    ``partial``), the manifest last."""
    start = time.perf_counter()
    folder = root / config.name
    folders = {name: root / name for name in dataset_names(config)}
    for f in folders.values():
        claim_folder(f)
        clear_generated(f)
        (f / "off").mkdir(exist_ok=True)
        (f / "corres").mkdir(exist_ok=True)

    # One torch thread: posing sums in a fixed order (so the bytes written do not depend on
    # the machine's core count) and leaves the cores to the remeshing workers.
    torch_threads = model.torch_threads(1)
    try:
        poser = Poser(config, model)
        train, test = split_names(config)
        val = val_names(config)
        used, results, failures = _run(config, model, poser, folders, n_workers, progress)
    finally:
        model.torch_threads(torch_threads)
    write_splits_and_manifests(config, root, folders, poser, used, results, train, test, val)
    logger.info(
        "generated %s: %d shapes (+%d variant datasets) in %.0f s with %d worker(s); "
        "%d self-intersecting poses and %d failed remeshings re-drawn",
        folder,
        len(train) + len(test) + len(val),
        len(config.variants),
        time.perf_counter() - start,
        n_workers,
        poser.rejected,
        failures,
    )


def _generate_partial(
    root: Path, config: HumansConfig, model, n_workers: int, progress: bool
) -> None:
    """Write the partial benchmark's folders of ``config`` beside its complete dataset (posed
    from the dataset's manifest; :mod:`rfmnet.data.humans.partialset`), the manifests last."""
    start = time.perf_counter()
    names = config.partial_names()
    prepare_benchmark_folders(root, names)
    jobs = PS.posed_jobs(config, model, root, PS.subject_jobs)
    bar = progress_bar(len(jobs), f"{config.name} partial", progress, unit="subject")
    results = map_in_pool(PS.process_subject, jobs, n_workers, bar)
    PS.write_partial_manifests(config, root, results, package_versions())
    n_partial = sum(len(r.shapes.get(k, [])) for r in results for k in PARTIAL_KINDS)
    logger.info(
        "generated %s: %d null shapes and %d partial shapes in %.0f s with %d worker(s)",
        ", ".join(str(root / n) for n in names.values()),
        len(results),
        n_partial,
        time.perf_counter() - start,
        n_workers,
    )


def _run(
    config: HumansConfig,
    model,
    poser: Poser,
    folders: dict[str, Path],
    n_workers: int,
    progress: bool,
) -> tuple[dict[str, tuple[int, P.Pose]], dict[str, ShapeResult], int]:
    """Pose every shape, remesh it in the pool, re-pose the rejected ones.

    Returns:
        ``(pose used per shape, worker result per shape, number of rejected remeshings)``.
    """
    train, test = split_names(config)
    order = train + test + val_names(config)  # indices (seeds) of train and test as in version 1
    index_of = {n: i for i, n in enumerate(order)}
    used: dict[str, tuple[int, P.Pose]] = {}
    results: dict[str, ShapeResult] = {}
    failures = 0

    def make_job(name: str, start_attempt: int) -> ShapeJob:
        job, pose = _shape_job(config, model, poser, folders, name, index_of[name], start_attempt)
        used[name] = (job.attempt, pose)
        return job

    bar = progress_bar(len(order), config.name, progress)
    pending: dict = {}
    with pool(n_workers, bar) as executor:
        for name in order:
            _submit(executor, pending, make_job(name, 0))
        while pending:
            name, result = _next_done(pending)
            if result.ok:
                results[name] = result
                bar.update(1)
                continue
            failures += 1
            _check_retry(config, name, result)
            _submit(executor, pending, make_job(name, result.attempt + 1))
    return used, results, failures


def _shape_job(
    config: HumansConfig,
    model,
    poser: Poser,
    folders: dict[str, Path],
    name: str,
    index: int,
    start_attempt: int,
) -> tuple[ShapeJob, P.Pose]:
    """The job of shape ``name`` (``index``: its seed index) posed from ``start_attempt`` on
    (the attempt it got is ``job.attempt``), and the pose it wears; test and validation shapes
    carry the variants."""
    s, p = int(name[1:3]), int(name[5:7])
    attempt, chosen, verts = poser.posed(s, p, start_attempt)
    split = split_of(config, s)
    variants = config.variants if split != "train" else ()
    names = [config.name] + [config.variant_name(v) for v in variants]
    job = ShapeJob(
        name=name,
        split=split,
        attempt=attempt,
        verts=verts,
        faces=model.faces,
        seed=config.seed,
        index=index,
        target_vertices=config.target_vertices,
        iterations=config.remesh_iterations,
        max_surface_distance=config.max_surface_distance,
        folders={n: str(folders[n]) for n in names},
        base_name=config.name,
        variants=variants,
    )
    return job, chosen


def _submit(executor: cf.ProcessPoolExecutor | None, pending: dict, job: ShapeJob) -> None:
    """Queue ``job`` in the pool as ``pending[job.name]`` (without a pool: run it now)."""
    if executor is None:
        pending[job.name] = process_shape(job)
    else:
        pending[job.name] = executor.submit(process_shape, job)


def _check_retry(config: HumansConfig, name: str, result: ShapeResult) -> None:
    """Log a rejected remeshing; raise :class:`ShapeError` when it was the last attempt."""
    logger.info("%s attempt %d rejected: %s", name, result.attempt, result.reason)
    if result.attempt + 1 >= config.max_attempts:
        raise ShapeError(
            f"{name}: every attempt failed (last: {result.reason}); raise "
            "HumansConfig.max_attempts or change the seed"
        )


def _next_done(pending: dict) -> tuple[str, ShapeResult]:
    """Pop one finished entry of ``{name: Future | ShapeResult}``."""
    for name, item in pending.items():
        if isinstance(item, ShapeResult):
            return name, pending.pop(name)
    done, _ = cf.wait(list(pending.values()), return_when=cf.FIRST_COMPLETED)
    future = next(iter(done))
    name = next(n for n, f in pending.items() if f is future)
    pending.pop(name)
    return name, future.result()


def ensure_humans(
    root: Path,
    config: HumansConfig | None = None,
    n_workers: int | None = None,
    progress: bool = True,
) -> Path:
    """The dataset folder ``root/<config.name>``, generated first if absent or incomplete.

    Logs one line when it has to generate (what, where, roughly how long); nothing else when
    the folder is already complete.

    Args:
        root: data root.
        config: what to generate (default ``HumansConfig()``).
        n_workers: remeshing processes (default ``min(2, cpu count)``).
        progress: show a progress bar while generating.

    Returns:
        The dataset folder.
    """
    config = HumansConfig() if config is None else config
    config.validate()
    folder = Path(root) / config.name
    if is_complete(folder, config):
        return folder
    check_owned(Path(root), config)
    _announce(Path(root), config, n_workers)
    return generate_humans(root, config, n_workers=n_workers, progress=progress)


def _announce(root: Path, config: HumansConfig, n_workers: int | None) -> None:
    """Log the one warning ``ensure_humans`` gives before generating: what, where, and roughly
    how long (including the anny model build when its cache is empty)."""
    from rfmnet.data.humans.model import anny_cache_dir, model_is_cached

    workers = min(2, os.cpu_count() or 1) if n_workers is None else n_workers
    cached = model_is_cached()
    build = ", including a one-time ~3 min anny model build" if not cached else ""
    build += f" (cached in {anny_cache_dir()})" if not cached else ""
    if is_complete(root / config.name, config.without_partial()):  # only benchmarks missing
        _announce_benchmarks(root, config, workers, cached, build)
    else:
        _announce_dataset(root, config, workers, cached, build)


def _announce_benchmarks(
    root: Path, config: HumansConfig, workers: int, cached: bool, build: str
) -> None:
    """The warning when the dataset is complete and only benchmark folders are missing."""
    todo = {}
    if config.partial is not None and not partial_complete(root, config):
        todo["partial"] = (partial_seconds(config), config.partial_names())
    if config.scan is not None and not scan_complete(root, config):
        todo["scan"] = (scan_seconds(config), config.scan_names())
    seconds = sum(t[0] for t in todo.values()) / max(workers, 1) + 15.0
    seconds += 0.0 if cached else _SECONDS_MODEL_BUILD
    logger.warning(
        "generating the %s benchmark of %s (%s) in %s with %d worker(s); this takes "
        "about %.0f min on idle cores%s",
        " and ".join(todo),
        config.name,
        ", ".join(n for t in todo.values() for n in t[1].values()),
        root,
        workers,
        max(seconds / 60, 1),
        build,
    )


def _announce_dataset(
    root: Path, config: HumansConfig, workers: int, cached: bool, build: str
) -> None:
    """The warning when the dataset itself (and with it every benchmark asked for) is written."""
    train, test = split_names(config)
    logger.warning(
        "generating the %s dataset (%d shapes + %d variant datasets%s) in %s with %d "
        "worker(s); this takes about %.0f min on idle cores%s",
        config.name,
        len(train) + len(test) + len(val_names(config)),
        len(config.variants),
        "".join(
            f" + the {k} benchmark"
            for k, v in (("partial", config.partial), ("scan", config.scan))
            if v is not None
        ),
        root / config.name,
        workers,
        max(estimate_seconds(config, workers, cached) / 60, 1),
        build,
    )
