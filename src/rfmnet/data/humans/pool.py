"""The generator's worker pool: spawned processes of one thread each, a progress bar, and no
waiting for running remeshings when the run fails or is stopped (Ctrl-C, SIGTERM)."""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import os
from contextlib import contextmanager

from rfmnet.runtime import terminate_executor


def init_worker() -> None:
    """Run each worker on one thread (the pool is the parallelism)."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"


def make_executor(n_workers: int) -> cf.ProcessPoolExecutor | None:
    """The pool of ``n_workers`` processes, ``None`` for 0 (work in this process)."""
    if n_workers == 0:
        return None
    # spawn: workers start clean (no inherited torch / OpenMP / warp state) and import only
    # numpy, scipy, trimesh and pymeshlab.
    return cf.ProcessPoolExecutor(
        max_workers=n_workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=init_worker,
    )


def map_in_pool(fn, jobs: list, n_workers: int, bar) -> list:
    """``[fn(job) for job in jobs]`` in the worker pool (without one: in this process)."""
    with pool(n_workers, bar) as executor:
        if executor is None:
            out = []
            for job in jobs:
                out.append(fn(job))
                bar.update(1)
            return out
        futures = [executor.submit(fn, job) for job in jobs]
        for future in cf.as_completed(futures):
            future.result()  # the first error ends the run
            bar.update(1)
        return [f.result() for f in futures]


@contextmanager
def pool(n_workers: int, bar):
    """The worker pool (``None`` without workers: work in this process); at the end the bar is
    closed and the pool shut down, and an error, Ctrl-C or SIGTERM terminates the running
    workers instead of waiting for their remeshings."""
    executor = make_executor(n_workers)
    try:
        yield executor
    except BaseException:
        if executor is not None:
            terminate_executor(executor)
        raise
    finally:
        bar.close()
        if executor is not None:
            executor.shutdown(wait=True, cancel_futures=True)


class _NoBar:
    """The bar of a quiet run."""

    def update(self, n: int = 1) -> None:
        pass

    def close(self) -> None:
        pass


def progress_bar(total: int, name: str, enabled: bool, unit: str = "shape"):
    """A tqdm bar "generating NAME" (a no-op one when not ``enabled``)."""
    if not enabled:
        return _NoBar()
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=f"generating {name}", unit=unit)
