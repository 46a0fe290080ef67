"""Train/test splits and pair sets.

Split specs (strings, as written in ``conf/data/*.yaml``):

- ``auto``: the dataset's list file for that split when present (``train.txt`` / ``test.txt`` or
  ``files_train.txt`` / ``files_test.txt``), else every shape;
- ``file``: the list file, which must exist;
- ``all``: every shape;
- ``first:N`` / ``last:N``: the first / last N shapes in sorted order (FAUST_r: first:80 /
  last:20);
- ``list:PATH``: names listed in PATH;
- a list of names.

Pair modes: ``all`` (all ordered pairs), ``category`` (only pairs within one category, the name
without its trailing digits, e.g. TOSCA's ``cat0``, ``cat1``), ``partial`` (each partial shape with
its full shape, see ``ShapeSet``).
"""

from __future__ import annotations

import re
from itertools import permutations, product
from pathlib import Path

from rfmnet.data.layout import DatasetFiles
from rfmnet.errors import ConfigError, DatasetNotFoundError

PAIR_MODES = ("all", "category", "partial")


def resolve_split(files: DatasetFiles, split: str | list[str], which: str) -> list[str]:
    """Shape names of a split.

    Args:
        files: the dataset.
        split: a split spec (see module docstring).
        which: ``train`` or ``test`` (selects the list file for ``auto`` / ``file``).

    Raises:
        ConfigError: unknown spec, or names that are not in the dataset.
        DatasetNotFoundError: ``file`` and the list file is missing.
    """
    names = list(files.shapes)
    if isinstance(split, (list, tuple)) or not isinstance(split, str):
        chosen = [str(s) for s in split]
    elif split == "all":
        chosen = names
    elif split in ("auto", "file"):
        path = files.split_files.get(which)
        if path is None:
            if split == "file":
                raise DatasetNotFoundError(
                    f"{files.name}: split '{which}' asks for a list file, but neither "
                    f"{files.folder / (which + '.txt')} nor {files.folder / f'files_{which}.txt'} "
                    "exists; write one (a shape name per line) or use data.<split>.split=all"
                )
            chosen = names
        else:
            chosen = _read_list(path)
    elif m := re.fullmatch(r"(first|last):(\d+)", split):
        n = int(m.group(2))
        if n > len(names):
            raise ConfigError(
                f"{files.name}: split {split!r} but the dataset has {len(names)} shapes"
            )
        chosen = names[:n] if m.group(1) == "first" else names[len(names) - n :]
    elif split.startswith("list:"):
        chosen = _read_list(Path(split[5:]))
    else:
        raise ConfigError(
            f"unknown split {split!r}; use auto, file, all, first:N, last:N, list:PATH or a list"
        )
    missing = [c for c in chosen if c not in files.shapes]
    if missing:
        raise ConfigError(
            f"{files.name}: split {which!r} names {len(missing)} shapes that are not in "
            f"{files.folder} (e.g. {missing[:3]}); fix the list file or the split"
        )
    return chosen


def _read_list(path: Path) -> list[str]:
    if not path.exists():
        raise DatasetNotFoundError(f"split list {path} does not exist")
    out = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            out.append(Path(line).stem if Path(line).suffix in (".off", ".ply", ".obj") else line)
    return out


def category(name: str) -> str:
    """Category of a shape name: the name without trailing digits / separators."""
    return re.sub(r"[_\-]*\d+$", "", name) or name


def make_pairs(
    names_x: list[str],
    names_y: list[str] | None = None,
    mode: str = "all",
    include_self: bool = False,
) -> list[tuple[int, int]]:
    """Ordered index pairs ``(i, j)`` into ``names_x`` x ``names_y``.

    Args:
        names_x: source shapes.
        names_y: target shapes (default: the same set; cross-set pairs otherwise).
        mode: ``all`` or ``category``.
        include_self: keep ``(i, i)`` pairs (same set only).
    """
    if mode not in PAIR_MODES:
        raise ConfigError(f"unknown pair mode {mode!r}; use one of {PAIR_MODES}")
    if names_y is None:
        idx = range(len(names_x))
        pairs = list(product(idx, idx)) if include_self else list(permutations(idx, 2))
        names_y = names_x
    else:
        pairs = list(product(range(len(names_x)), range(len(names_y))))
    if mode == "category":
        pairs = [(i, j) for i, j in pairs if category(names_x[i]) == category(names_y[j])]
    return pairs
