"""Process-wide settings of the entry points (``train.py``, ``eval.py``, the benchmarks, the data
generator): torch settings and a clean shutdown.

:func:`torch_settings` sets the CPU thread count and flushes denormal floats to zero for the
duration of a run, then restores both (so a run inside a larger program, e.g. a test session,
leaves no global state behind). The Sinkhorn kernel, the heat-diffusion coefficients
``exp(-lambda t)`` and Adam's second moments all produce float32 values below ``1.2e-38`` during
training; x86 CPUs compute on such denormals 10-100x slower, which made a 5K-vertex training step
3x slower after a few steps. Flushing them to zero changes no result that matters.

x86 keeps the flush mode per thread, and torch's worker threads copy it when they are created
(at the first parallel operation): enter :func:`torch_settings` before any torch computation for
the speed-up to reach every thread.

``matmul_precision`` (``torch.set_float32_matmul_precision``) lets float32 matrix products use
TF32 on recent NVIDIA GPUs (``high``) or bfloat16 (``medium``, also on CPUs with AVX-512 BF16).
The Sinkhorn kernels of :mod:`rfmnet.fmap.sinkhorn.kernel` always compute at full precision
whatever the setting (:func:`exact_matmul`): TF32 keeps 10 mantissa bits (relative error ~5e-4),
and the terms of the log kernel ``-scale * d`` are ~50 and larger, so ``log P`` would be off by
0.03 or more.

:func:`clean_shutdown` makes SIGTERM (and SIGINT) of an entry point end its worker processes:
inside the block SIGTERM raises :class:`Terminated` in the main thread (so that ``finally``
blocks and context managers run, and the preprocessing pool terminates its workers), and on the
way out every live child of :func:`multiprocessing.active_children` is terminated and joined.
Without it SIGTERM ends the parent at once and its pool workers keep computing.

torch is imported by the functions that use it: the shutdown helpers cost no torch import.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import signal
import threading
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager

from rfmnet.errors import ConfigError

log = logging.getLogger(__name__)

MATMUL_PRECISIONS = ("highest", "high", "medium")


def denormals_flushed() -> bool:
    """Whether denormal floats are flushed to zero on this thread (torch has no getter)."""
    import torch

    return float(torch.tensor([1e-39], dtype=torch.float32) * 1.0) == 0.0


@contextmanager
def denormals_flushed_to_zero(enabled: bool = True) -> Iterator[None]:
    """Flush denormal floats to zero (x86 FTZ/DAZ) inside the ``with`` block, then restore the
    previous mode. A no-op when ``enabled`` is false, when flushing is already on, or on CPUs
    that cannot flush."""
    import torch

    if not enabled or denormals_flushed():
        yield
        return
    if not torch.set_flush_denormal(True):
        log.debug("this CPU cannot flush denormals to zero; continuing without")
        yield
        return
    try:
        yield
    finally:
        torch.set_flush_denormal(False)


@contextmanager
def matmul_precision(precision: str | None) -> Iterator[None]:
    """``torch.set_float32_matmul_precision(precision)`` inside the block (``None``: unchanged)."""
    import torch

    old = torch.get_float32_matmul_precision()
    if precision is None or precision == old:
        yield
        return
    if precision not in MATMUL_PRECISIONS:
        raise ConfigError(
            f"matmul_precision must be one of {', '.join(MATMUL_PRECISIONS)}, got {precision!r}"
        )
    torch.set_float32_matmul_precision(precision)
    try:
        yield
    finally:
        torch.set_float32_matmul_precision(old)


def exact_matmul() -> contextlib.AbstractContextManager:
    """Full float32 matrix products inside the block, whatever the process-wide setting."""
    return matmul_precision("highest")


@contextmanager
def torch_settings(
    threads: int | None = None, flush_denormal: bool = True, precision: str | None = None
) -> Iterator[None]:
    """Apply the entry points' torch settings inside the ``with`` block, restore them after.

    Args:
        threads: intra-op CPU threads (``None``: leave torch's setting, all cores by default).
        flush_denormal: flush denormal floats to zero (x86 FTZ/DAZ; ignored where unsupported).
        precision: float32 matmul precision ``highest`` | ``high`` (TF32) | ``medium`` (bf16);
            ``None`` leaves torch's setting.
    """
    import torch

    old_threads = torch.get_num_threads()
    if threads:
        torch.set_num_threads(int(threads))
    try:
        with denormals_flushed_to_zero(flush_denormal), matmul_precision(precision):
            yield
    finally:
        torch.set_num_threads(old_threads)


class Terminated(SystemExit):
    """A termination signal (SIGTERM) received inside :func:`clean_shutdown`.

    A ``SystemExit`` (code ``128 + signum``, the shell's convention), so ``except Exception``
    blocks let it pass, ``finally`` blocks run, and the process exits with that status and no
    traceback.
    """

    def __init__(self, signum: int) -> None:
        super().__init__(128 + int(signum))
        self.signum = int(signum)

    def __str__(self) -> str:
        return f"received {signal.Signals(self.signum).name}"


def terminate_processes(processes, timeout: float = 5.0) -> int:
    """Terminate (SIGTERM) then, after ``timeout`` seconds, kill (SIGKILL) and join the given
    ``multiprocessing`` processes; returns how many were still alive."""
    alive = [p for p in processes if p.is_alive()]
    for p in alive:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            p.terminate()
    for p in alive:
        with contextlib.suppress(OSError, ValueError, AttributeError, AssertionError):
            p.join(timeout)
            if p.is_alive():
                p.kill()
                p.join(timeout)
    return len(alive)


def terminate_executor(executor: ProcessPoolExecutor, timeout: float = 5.0) -> None:
    """Stop a ``ProcessPoolExecutor`` now: cancel its pending work and terminate its workers.

    ``executor.shutdown(wait=True)`` (what its ``with`` block does, also on an exception) waits
    until every job already handed to a worker has finished; this does not wait for them.
    Python >= 3.14 has ``terminate_workers()``; before, the workers are the executor's private
    ``_processes``.
    """
    if hasattr(executor, "terminate_workers"):  # Python >= 3.14
        executor.terminate_workers()
        return
    processes = list((getattr(executor, "_processes", None) or {}).values())
    manager = getattr(executor, "_executor_manager_thread", None)
    executor.shutdown(wait=False, cancel_futures=True)
    for p in processes:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            p.terminate()
    if manager is not None and manager.is_alive():  # it reaps the workers and marks the pool
        manager.join(timeout)  # broken; joining them here too would race with it
    terminate_processes(processes, timeout)  # kill and join any left


def terminate_children(timeout: float = 5.0) -> int:
    """Terminate and join every live child process of :func:`multiprocessing.active_children`
    (pool workers, DataLoader workers); returns how many there were."""
    children = multiprocessing.active_children()
    n = terminate_processes(children, timeout)
    if n:
        log.info("terminated %d worker process(es)", n)
    return n


@contextmanager
def clean_shutdown(
    signals: tuple[int, ...] = (signal.SIGTERM,), timeout: float = 5.0
) -> Iterator[None]:
    """End the block's worker processes however it ends (normally, an error, SIGINT, SIGTERM).

    Inside the block, each of ``signals`` raises :class:`Terminated` in the main thread (a
    signal the process ignores stays ignored); SIGINT raises ``KeyboardInterrupt`` as usual.
    Either way ``finally`` blocks and context managers run, and on exit every live child
    process (:func:`multiprocessing.active_children`) is terminated, then killed after
    ``timeout`` seconds, and joined. The previous handlers are restored. Outside the main
    thread (where signals cannot be handled) only the children are cleaned up.

    Usage, in an entry point::

        with clean_shutdown():
            return run_evaluation(cfg, out_dir)
    """

    def raise_terminated(signum, frame):
        raise Terminated(signum)

    def ignore_repeat(signum, frame):  # a second signal while cleaning up
        log.info("received %s again; still stopping worker processes", signal.Signals(signum).name)

    main = threading.current_thread() is threading.main_thread()
    previous = {}
    if main:
        for sig in signals:
            if signal.getsignal(sig) is not signal.SIG_IGN:
                previous[sig] = signal.signal(sig, raise_terminated)
    try:
        yield
    except Terminated as exc:
        log.warning("%s: stopping (worker processes are terminated)", exc)
        raise
    finally:
        # the handlers of the cleanup: a repeated SIGTERM / Ctrl-C does not interrupt it
        during = {}
        if main:
            for sig in {*previous, signal.SIGINT}:
                if signal.getsignal(sig) is not signal.SIG_IGN:
                    during[sig] = signal.signal(sig, ignore_repeat)
        try:
            terminate_children(timeout)
        finally:
            for sig, old in {**during, **previous}.items():
                signal.signal(sig, old if old is not None else signal.SIG_DFL)
