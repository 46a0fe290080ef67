"""The scan benchmark's error floor (``docs/results/scripts/scan_floor.py``): zero for points on
the clean surface's vertices, growing with the noise, and the same through the folder layout."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from docscripts import load_script

from rfmnet.geometry.io import write_off


@pytest.fixture(scope="module")
def floor():
    return load_script("scan_floor")


@pytest.fixture(scope="module")
def body():
    m = trimesh.creation.icosphere(3)
    return np.asarray(m.vertices, np.float64), np.asarray(m.faces, np.int64)


def test_points_on_the_vertices_have_zero_floor_and_noise_raises_it(floor, body):
    v, f = body
    ident = np.arange(len(v))
    assert np.abs(floor.pair_floor(v, ident, v, ident, v, f)).max() < 1e-9
    rng = np.random.default_rng(0)
    spacing = np.sqrt(4 * np.pi / len(v))
    noise = spacing * rng.standard_normal(v.shape)
    small = floor.pair_floor(v + 0.2 * noise, ident, v, ident, v, f)
    large = floor.pair_floor(v + 1.0 * noise, ident, v, ident, v, f)
    assert 0 < small.mean() < large.mean()
    # a point sent one vertex off costs its geodesic distance there, in eval.py's unit (the
    # heat method, as in eval.py, is some 20 % short of the edge length at one ring on this
    # coarse sphere)
    nb = int(f[0, 1])
    one = floor.pair_floor(v[[nb]], np.array([f[0, 0]]), v, ident, v, f)
    edge = np.linalg.norm(v[f[0, 0]] - v[nb]) / np.sqrt(4 * np.pi) * 100
    assert 0.7 * edge < one[0] < 1.05 * edge


def test_the_folder_layout_is_read_as_the_generator_writes_it(floor, body, tmp_path, capsys):
    v, f = body
    rng = np.random.default_rng(1)
    for sub in ("HUMANS_scan/off", "HUMANS_scan/corres", "HUMANS_scan_ref/off"):
        (tmp_path / sub).mkdir(parents=True)
    (tmp_path / "HUMANS_scan_ref/corres").mkdir()
    (tmp_path / "HUMANS_scan_null/off").mkdir(parents=True)
    write_off(tmp_path / "HUMANS_scan_null/off/s01.off", v, f)
    keep = rng.permutation(len(v))[: len(v) // 2]
    write_off(tmp_path / "HUMANS_scan/off/s01_p02_c0.off", v[keep], None)
    np.savetxt(tmp_path / "HUMANS_scan/corres/s01_p02_c0.vts", keep + 1, fmt="%d")
    write_off(tmp_path / "HUMANS_scan_ref/off/s01_p02_c0.off", v, f)
    np.savetxt(tmp_path / "HUMANS_scan_ref/corres/s01_p02_c0.vts", np.arange(len(v)) + 1, fmt="%d")
    (tmp_path / "HUMANS_scan/test.txt").write_text("s01_p02_c0\n")
    rows = floor.split_floor(tmp_path, "HUMANS", "test")
    assert [name for name, _ in rows] == ["s01_p02_c0"]
    assert rows[0][1] == pytest.approx(0.0, abs=1e-9)
    floor.main([str(tmp_path), "--split", "test"])
    assert "HUMANS_scan test: 1 scans, position-oracle error 0.00" in capsys.readouterr().out
