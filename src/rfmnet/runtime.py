"""Process-wide torch settings of the entry points (``train.py``, ``eval.py``, the benchmarks).

:func:`configure_torch` sets the CPU thread count and flushes denormal floats to zero. The
Sinkhorn kernel, the heat-diffusion coefficients ``exp(-lambda t)`` and Adam's second moments all
produce float32 values below ``1.2e-38`` during training; x86 CPUs compute on such denormals
10-100x slower, which made a 5K-vertex training step 3x slower after a few hundred steps.
Flushing them to zero changes no result that matters.

x86 keeps the flush mode per thread, and torch's worker threads copy it when they are created
(at the first parallel operation): call :func:`configure_torch` before any torch computation.
"""

from __future__ import annotations

import logging

import torch

log = logging.getLogger(__name__)


def configure_torch(threads: int | None = None, flush_denormal: bool = True) -> None:
    """Apply the entry points' torch settings.

    Args:
        threads: intra-op CPU threads (``None``: torch's default, all cores).
        flush_denormal: flush denormal floats to zero (x86 FTZ/DAZ; ignored where unsupported).
    """
    if flush_denormal and not torch.set_flush_denormal(True):
        log.debug("this CPU cannot flush denormals to zero; continuing without")
    if threads:
        torch.set_num_threads(int(threads))
