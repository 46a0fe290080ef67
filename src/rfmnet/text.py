"""Text for people and files: names that came from the file system may hold bytes that are not
UTF-8 (Python keeps them as lone surrogates, ``os.fsdecode``); :func:`printable` shows them as
``\\xNN`` escapes so that logs, CSV files, JSON and figure titles never fail on them."""

from __future__ import annotations


def printable(text: str) -> str:
    """``text`` with every byte that is not UTF-8 (a lone surrogate from the file system) as a
    ``\\xNN`` escape; any other text unchanged."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raw = text.encode("utf-8", errors="surrogateescape")
        return raw.decode("utf-8", errors="backslashreplace")
    return text
