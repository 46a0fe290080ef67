"""The height profile of ``docs/results/scripts/part_flips.py``: the share of missing rows in each
slice of the source's height, bottom to top."""

from __future__ import annotations

import numpy as np
import pytest
from docscripts import load_script


def test_height_profile_puts_the_misses_in_their_slices():
    part = load_script("part_flips")
    heights = np.linspace(0.0, 1.0, 100)
    verts = np.stack([np.zeros(100), heights, np.zeros(100)], axis=1)  # y up
    missed = heights > 0.65  # the upper body misses
    profile = part.height_profile(verts, missed, axis=1)
    assert profile[:6].tolist() == [0.0] * 6
    assert profile[7:].tolist() == [1.0] * 3
    assert 0 < profile[6] < 1  # the slice the boundary crosses
    assert part.height_profile(verts, missed, axis=0).tolist() == pytest.approx(
        [missed.mean()] + [0.0] * 9  # a flat axis: every row in the first slice
    )
