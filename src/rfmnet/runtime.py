"""Process-wide torch settings of the entry points (``train.py``, ``eval.py``, the benchmarks).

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
The Sinkhorn kernels of :mod:`rfmnet.fmap.lean` always compute at full precision whatever the
setting (:func:`exact_matmul`): TF32 keeps 10 mantissa bits (relative error ~5e-4), and the
terms of the log kernel ``-scale * d`` are ~50 and larger, so ``log P`` would be off by 0.03 or
more.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from contextlib import contextmanager

import torch

from rfmnet.errors import ConfigError

log = logging.getLogger(__name__)

MATMUL_PRECISIONS = ("highest", "high", "medium")


def denormals_flushed() -> bool:
    """Whether denormal floats are flushed to zero on this thread (torch has no getter)."""
    return float(torch.tensor([1e-39], dtype=torch.float32) * 1.0) == 0.0


@contextmanager
def denormals_flushed_to_zero(enabled: bool = True) -> Iterator[None]:
    """Flush denormal floats to zero (x86 FTZ/DAZ) inside the ``with`` block, then restore the
    previous mode. A no-op when ``enabled`` is false, when flushing is already on, or on CPUs
    that cannot flush."""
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
    old_threads = torch.get_num_threads()
    if threads:
        torch.set_num_threads(int(threads))
    try:
        with denormals_flushed_to_zero(flush_denormal), matmul_precision(precision):
            yield
    finally:
        torch.set_num_threads(old_threads)
