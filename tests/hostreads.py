"""Host reads and host syncs, checked (shared by the tests).

``float(t)``, ``bool(t)``, ``t.item()`` and the like make a CUDA stream wait for the device.
:func:`host_read_guard` fails on every such read; armed on CPU, it shows that code meant for a GPU
would not wait, without a GPU. :func:`no_host_syncs` fails on every host sync of a real GPU.
(A module of its own, not ``conftest``: see ``synthdata``.)
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch

READS = ("__bool__", "__float__", "__int__", "__index__", "item", "tolist", "numpy")


class HostReadError(AssertionError):
    """A tensor's value was read on the host while the guard was armed."""


def host_read_guard(monkeypatch, reads=READS) -> dict:
    """Patch ``torch.Tensor`` so that ``reads`` raise :class:`HostReadError` while
    ``guard["on"]`` is true; return ``guard`` (off at first)."""
    armed = {"on": False}

    def patch(name):
        original = getattr(torch.Tensor, name)

        def wrapped(self, *args, **kwargs):
            if armed["on"]:
                raise HostReadError(f"host read Tensor.{name}")
            return original(self, *args, **kwargs)

        monkeypatch.setattr(torch.Tensor, name, wrapped)

    for name in reads:
        patch(name)
    return armed


@contextlib.contextmanager
def no_host_syncs(device: torch.device) -> Iterator[None]:
    """Inside the block, fail on any host sync with a CUDA ``device``: the work queued before is
    waited for first, then ``torch.cuda.set_sync_debug_mode("error")`` until the block ends.

    On the CPU it checks nothing (CPU ops run as they are called, there is no stream to wait
    for); the CPU stand-in for the GPU path is :func:`host_read_guard` with the Sinkhorn kernels'
    sync-free path on (``rfmnet.fmap.sinkhorn.kernel._sync_free``).
    """
    if device.type != "cuda":
        yield
        return
    torch.cuda.synchronize(device)
    before = torch.cuda.get_sync_debug_mode()
    torch.cuda.set_sync_debug_mode("error")
    try:
        yield
    finally:
        torch.cuda.set_sync_debug_mode(before)
