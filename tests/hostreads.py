"""A guard that fails on every read of a tensor's value on the host (shared by the tests).

``float(t)``, ``bool(t)``, ``t.item()`` and the like make a CUDA stream wait for the device. Armed
on CPU, the guard shows that code meant for a GPU would not wait, without a GPU. (A module of its
own, not ``conftest``: see ``synthdata``.)
"""

from __future__ import annotations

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
