"""Training on several datasets at once (``data.train_also``, e.g. FAUST_r + SCAPE_r).

Each extra dataset is named by a dict ``{name, train_split, test_split, root, val_split}``
(:func:`also_entries`). Its pairs stay within it (FAUST-FAUST and SCAPE-SCAPE, never across),
its validation shapes are held out of its training shapes as the main dataset's are, and its
test split is never trained on. :class:`ConcatPairs` joins the parts' pair datasets into one,
so that one shuffled order visits every pair of every part once per pass.
"""

from __future__ import annotations

import bisect
from typing import Any

from torch.utils.data import Dataset

from rfmnet.errors import ConfigError

ALSO_FIELDS = ("name", "train_split", "test_split", "root", "val_split")


def training_name(name: str, train_also: Any = None) -> str:
    """The name of a run's training data: ``name``, joined by ``+`` to the names of the
    ``train_also`` entries (dicts, or their ``(key, value)`` pairs as a flattened config holds
    them): ``FAUST_r+SCAPE_r``."""
    return "+".join([str(name), *(str(dict(e)["name"]) for e in train_also or [])])


def also_entries(train_also: Any) -> list[dict[str, Any]]:
    """The checked entries of ``data.train_also``: a list (``None``: none) of dicts with a
    ``name`` and both ``train_split`` and ``test_split`` (so that its test shapes are known
    and never trained on), optionally ``root`` and ``val_split``."""
    if train_also is None:
        return []
    if isinstance(train_also, (str, dict)) or not hasattr(train_also, "__iter__"):
        raise ConfigError(
            f"data.train_also={train_also!r}: use a list of datasets, e.g. "
            "[{name: SCAPE_r, train_split: 'first:51', test_split: 'last:20'}]"
        )
    entries = []
    for raw in train_also:
        if not isinstance(raw, dict):
            raise ConfigError(
                f"data.train_also entry {raw!r}: use a dict with name, train_split and test_split"
            )
        unknown = sorted(set(raw) - set(ALSO_FIELDS))
        missing = [f for f in ("name", "train_split", "test_split") if not raw.get(f)]
        if unknown or missing:
            raise ConfigError(
                f"data.train_also entry {raw!r}: "
                + (f"unknown fields {unknown}; " if unknown else "")
                + (f"missing {missing}; " if missing else "")
                + f"the fields are {list(ALSO_FIELDS)} (name, train_split and test_split needed)"
            )
        entries.append(dict(raw))
    return entries


class ConcatPairs(Dataset):
    """The pair datasets of several parts as one: item ``idx`` (or ``(pass, idx)``, what
    ``EpochSampler(tag_pass=True)`` yields) is the part's own item, with ``"part"`` (the part's
    position) added, so that a step can tell which shape set its indices refer to.

    Args:
        parts: ``PairDataset``s (the first is the main dataset's).
    """

    def __init__(self, parts: list):
        if not parts:
            raise ValueError("ConcatPairs needs at least one part")
        self.parts = list(parts)
        self.offsets = [0]
        for p in self.parts:
            self.offsets.append(self.offsets[-1] + len(p))

    def __len__(self) -> int:
        return self.offsets[-1]

    @property
    def augmented(self) -> bool:
        """Whether any part's items change with the pass (see ``PairDataset.augmented``)."""
        return any(p.augmented for p in self.parts)

    def locate(self, idx: int) -> tuple[int, int]:
        """``(part, index within it)`` of a global pair index."""
        if not 0 <= idx < len(self):
            raise IndexError(f"pair {idx} of {len(self)}")
        part = bisect.bisect_right(self.offsets, idx) - 1  # past any empty part before idx
        return part, idx - self.offsets[part]

    def __getitem__(self, idx) -> dict:
        if isinstance(idx, tuple):
            visit, flat = idx
            part, local = self.locate(int(flat))
            item = self.parts[part][(visit, local)]
        else:
            part, local = self.locate(int(idx))
            item = self.parts[part][local]
        item["part"] = part
        return item
