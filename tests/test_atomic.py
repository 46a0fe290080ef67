"""Tests for rfmnet.atomic: all-or-nothing writes whose files follow the umask."""

from __future__ import annotations

import os
import stat

import pytest

from rfmnet.atomic import atomic_open, atomic_write_bytes, atomic_write_text


def _mode(path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002])
def test_files_follow_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        atomic_write_text(tmp_path / "sub" / "a.txt", "é\n")  # the folder is created
        atomic_write_bytes(tmp_path / "b.bin", b"\x00\x01")
        with atomic_open(tmp_path / "c.bin") as fh:
            fh.write(b"streamed")
    finally:
        os.umask(old)
    assert (tmp_path / "sub" / "a.txt").read_text(encoding="utf-8") == "é\n"
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    assert (tmp_path / "c.bin").read_bytes() == b"streamed"
    for p in (tmp_path / "sub" / "a.txt", tmp_path / "b.bin", tmp_path / "c.bin"):
        assert _mode(p) == 0o666 & ~umask


def test_a_failed_rename_keeps_the_old_file_and_leaves_no_temp(tmp_path, monkeypatch):
    target = tmp_path / "x.off"
    target.write_bytes(b"old")

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_bytes(target, b"new content")
    monkeypatch.undo()
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["x.off"]


@pytest.mark.parametrize("error", [KeyboardInterrupt, ValueError])
def test_an_interrupted_streaming_write_keeps_the_old_file(tmp_path, error):
    target = tmp_path / "last.ckpt"
    atomic_write_bytes(target, b"old")
    with pytest.raises(error), atomic_open(target) as fh:
        fh.write(b"partial")
        raise error
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["last.ckpt"]
