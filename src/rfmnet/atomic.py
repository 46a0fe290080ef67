"""Atomic file writes: a temp file in the destination's folder, fsync, then a rename.

A reader (or a run resumed after a kill) sees the old file or the new one, never a half-written
file. The new file's mode follows the umask (``0o666 & ~umask``, as ``open(path, "w")`` gives),
not the ``0o600`` of :func:`tempfile.mkstemp`. The temp file (``.<name>.<random>.tmp``) is
removed on any exception, ``KeyboardInterrupt`` included.

Example::

    atomic_write_text(path, json.dumps(summary))
    with atomic_open(path) as fh:  # for writers that stream into a file handle
        torch.save(checkpoint, fh)
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

from rfmnet.text import printable

__all__ = ["atomic_open", "atomic_write_bytes", "atomic_write_text"]


def _umask() -> int:
    mask = os.umask(0)  # the only portable way to read it; restored at once
    os.umask(mask)
    return mask


@contextmanager
def atomic_open(path: str | os.PathLike) -> Iterator[BinaryIO]:
    """A binary file handle whose content replaces ``path`` when the ``with`` block succeeds.

    The parent folder is created if needed. On an exception inside the block the destination
    is left as it was and the temp file is removed.

    Args:
        path: destination.

    Yields:
        The temp file, open for binary writing.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), 0o666 & ~_umask())  # mkstemp's 0600 would ignore the umask
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (see :func:`atomic_open`)."""
    with atomic_open(path) as fh:
        fh.write(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8; bytes of a file name that are not UTF-8 as ``\\xNN``, see
    :func:`rfmnet.text.printable`) to ``path`` atomically (see :func:`atomic_open`)."""
    atomic_write_bytes(path, printable(text).encode("utf-8"))
