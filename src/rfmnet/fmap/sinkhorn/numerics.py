"""Vector and block helpers of the stabilized kernel: a floored in-place ``exp``, an in-place row
``logsumexp``, single-threaded vector ``exp``/``log`` on CPU, and index spans.

Each is a few lines; they are apart from :mod:`rfmnet.fmap.sinkhorn.kernel` so that the kernel
reads as the algorithm.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager

import torch


def spans(size: int, step: int, start: int = 0) -> Iterator[tuple[int, int]]:
    """``(i0, i1)`` ranges of at most ``step`` indices covering ``start:size``."""
    for i0 in range(start, size, step):
        yield i0, min(size, i0 + step)


#: just above ``log`` of the smallest normal float: ``exp`` is 20-40x slower on x86 where its result
#: underflows (a scalar slow path, even with denormals flushed), and a sharp kernel is mostly that
_EXP_FLOOR = {
    dtype: math.log(torch.finfo(dtype).tiny) + 0.01 for dtype in (torch.float32, torch.float64)
}


def exp_(blk: torch.Tensor) -> torch.Tensor:
    """``blk.exp_()`` with the arguments floored at :data:`_EXP_FLOOR`: an entry that would
    underflow becomes the smallest normal float instead of 0: an absolute change below ``1.2e-38``
    (float32) in entries that are at most 1 (every block here is shifted by its maximum or is a
    normalized stage)."""
    floor = _EXP_FLOOR.get(blk.dtype) if blk.device.type == "cpu" else None
    if floor is not None:
        blk.clamp_min_(floor)
    return blk.exp_()


def lse_rows_(blk: torch.Tensor) -> torch.Tensor:
    """``logsumexp`` over rows of ``blk`` ``[r, n]``, overwriting ``blk`` (no temporary)."""
    rmax = blk.amax(dim=1)
    return vlog(exp_(blk.sub_(rmax[:, None])).sum(dim=1)).add_(rmax)


@contextmanager
def single_thread() -> Iterator[None]:
    """Run vector-sized work on one thread.

    torch parallelizes ``exp``/``log`` from 2048 entries on; on a busy machine waking the second
    thread for a 5K-entry potential costs milliseconds, far more than the work itself.
    """
    n = torch.get_num_threads()
    if n == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(n)


def vexp(t: torch.Tensor) -> torch.Tensor:
    """``exp`` of a vector (a new tensor), single-threaded on CPU."""
    if t.device.type != "cpu":
        return t.exp()
    with single_thread():
        return t.exp()


def vlog(t: torch.Tensor) -> torch.Tensor:
    """``log`` of a vector (a new tensor), single-threaded on CPU."""
    if t.device.type != "cpu":
        return t.log()
    with single_thread():
        return t.log()
