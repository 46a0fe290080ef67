"""Geodesic error, PCK, result files and the PCK plot."""

import csv
import json

import matplotlib.image
import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from rfmnet.errors import ConfigError, CorrespondenceError
from rfmnet.geometry.geodesics import GeodesicOracle
from rfmnet.geometry.normalize import normalize, surface_area
from rfmnet.metrics import (
    SUMMARY_KEYS,
    GeodesicErrorAccumulator,
    normalization,
    pair_geodesic_errors,
    pck_auc,
    pck_curve,
    valid_rows,
    write_pair_csv,
    write_summary,
)
from rfmnet.viz.plots import plot_pck


class PathOracle:
    """Vertices 0..n-1 on a line, d(a, b) = |a - b|."""

    def __init__(self, n):
        self.n_verts = n

    def distances(self, i, j):
        return np.abs(np.asarray(i) - np.asarray(j)).astype(np.float64)

    def diameter(self):
        return float(self.n_verts - 1)


def test_hand_computed_errors_and_skipped_rows():
    oracle = PathOracle(5)
    p2p = np.array([4, 0, 2])  # X has 3 vertices
    corres_x = np.array([0, 1, 2, -1, 2])
    corres_y = np.array([1, 0, 4, 3, -1])
    np.testing.assert_array_equal(valid_rows(corres_x, corres_y), [1, 1, 1, 0, 0])
    err = pair_geodesic_errors(p2p, corres_x, corres_y, oracle, norm=2.0)
    # rows: d(4,1)=3, d(0,0)=0, d(2,4)=2, then two skipped rows
    np.testing.assert_allclose(err, [1.5, 0.0, 1.0])


def test_normalization():
    assert normalization("sqrt_area", area=4.0) == 2.0
    assert normalization("diameter", oracle=PathOracle(5)) == 4.0
    with pytest.raises(ConfigError, match="sqrt_area"):
        normalization("area", area=1.0)
    with pytest.raises(ValueError, match="positive area"):
        normalization("sqrt_area", area=0.0)


def test_bad_indices_raise():
    oracle = PathOracle(5)
    with pytest.raises(CorrespondenceError, match="0-based"):
        pair_geodesic_errors(np.array([0, 5]), np.array([0]), np.array([0]), oracle)
    with pytest.raises(CorrespondenceError, match="source shape"):
        pair_geodesic_errors(np.array([0, 1]), np.array([2]), np.array([0]), oracle)
    with pytest.raises(CorrespondenceError, match="equal length"):
        pair_geodesic_errors(np.array([0, 1]), np.array([0, 1]), np.array([0]), oracle)
    with pytest.raises(CorrespondenceError, match="integer"):
        pair_geodesic_errors(np.array([0.0, 1.0]), np.array([0]), np.array([0]), oracle)


@pytest.fixture(scope="module")
def unit_pair():
    """Y: a unit-area bumpy sphere; X: the same mesh with its vertices shuffled."""
    m = trimesh.creation.icosphere(subdivisions=3)
    v = np.asarray(m.vertices) * (1 + 0.1 * np.sin(3 * np.asarray(m.vertices)[:, [2]]))
    vy, _, _ = normalize(v, np.asarray(m.faces))
    fy = np.asarray(m.faces)
    perm = np.random.default_rng(0).permutation(len(vy))  # X vertex i is Y vertex perm[i]
    # 300 template rows; every shape's correspondence points at the same surface points
    rows = np.random.default_rng(1).choice(len(vy), 300, replace=False)
    corres_y = rows
    corres_x = np.argsort(perm)[rows]
    return vy, fy, perm, corres_x, corres_y


@pytest.mark.parametrize("kind", ["sqrt_area", "diameter"])
def test_ground_truth_map_has_zero_error_and_random_map_large(unit_pair, kind):
    vy, fy, perm, cx, cy = unit_pair
    oracle = GeodesicOracle(vy, fy, method="heat")
    area = surface_area(vy, fy)
    assert area == pytest.approx(1.0)
    norm = normalization(kind, area=area, oracle=oracle)
    gt = pair_geodesic_errors(perm, cx, cy, oracle, norm)
    np.testing.assert_allclose(gt, 0.0, atol=1e-9)
    rand = np.random.default_rng(2).integers(0, len(vy), len(vy))
    err = pair_geodesic_errors(rand, cx, cy, oracle, norm)
    # random points on a unit-area sphere (radius 0.28) are ~0.44 apart on average
    expected = 0.44 if kind == "sqrt_area" else 0.5  # diameter ~0.88: half of it
    assert err.mean() == pytest.approx(expected, rel=0.15)
    acc = GeodesicErrorAccumulator()
    acc.add("gt", gt)
    acc.add("rand", err)
    s = acc.summary(dataset="toy", method="random")
    assert s["geo_err_mean"] == pytest.approx(50 * err.mean())
    assert s["n_pairs"] == 2 and s["n_rows"] == 600


def test_accumulator_exact_values():
    acc = GeodesicErrorAccumulator()
    assert acc.add("a", np.array([0.0, 0.1])) == pytest.approx(0.05)
    acc.add("b", np.array([0.2, 0.2, 0.2, 0.4]))
    np.testing.assert_allclose(acc.pair_means(), [0.05, 0.25])
    s = acc.summary(dataset="d", method="m", thresholds=np.array([0.0, 0.2]))
    assert s["geo_err_mean"] == pytest.approx(15.0)  # mean of pair means, x 100
    assert s["geo_err_median"] == pytest.approx(20.0)  # median of pooled rows, x 100
    assert s["n_rows"] == 6
    # PCK at 0: 1/6, at 0.2: 5/6 -> AUC = (1/6 + 5/6) / 2
    assert s["pck_auc"] == pytest.approx(0.5)
    assert set(SUMMARY_KEYS) <= set(s)
    rows = acc.pair_rows()
    assert rows[1]["pair"] == "b" and rows[1]["n_rows"] == 4
    assert rows[1]["geo_err"] == pytest.approx(25.0)
    assert rows[1]["geo_err_median"] == pytest.approx(20.0)
    with pytest.raises(CorrespondenceError):
        acc.add("empty", np.zeros(0))


def test_pck_exact_values():
    errors = np.array([0.0, 0.05, 0.1, 0.3])
    t, f = pck_curve(errors, np.array([0.0, 0.05, 0.1, 0.2, 0.25]))
    np.testing.assert_allclose(f, [0.25, 0.5, 0.75, 0.75, 0.75])  # <= t, inclusive
    # trapezoids: .05*.375 + .05*.625 + .1*.75 + .05*.75 = .1625, over the range .25
    assert pck_auc(t, f) == pytest.approx(0.65)
    t, f = pck_curve(np.zeros(3))
    assert len(t) == 101 and t[-1] == 0.25 and np.all(f == 1.0) and pck_auc(t, f) == 1.0
    _, f = pck_curve(np.array([np.inf, 0.0]))
    assert f.max() == 0.5
    with pytest.raises(ValueError):
        pck_curve(np.zeros(0))
    with pytest.raises(ValueError):
        pck_curve(np.array([np.nan]))


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0, 1, allow_nan=False), min_size=1, max_size=50))
def test_pck_is_monotone_and_bounded(errs):
    t, f = pck_curve(np.array(errs))
    assert np.all(np.diff(f) >= 0) and f[0] >= 0 and f[-1] <= 1
    assert f[-1] == pytest.approx(np.mean(np.array(errs) <= 0.25))
    assert 0.0 <= pck_auc(t, f) <= 1.0


def test_summary_json_keys(tmp_path):
    summary = {
        "dataset": "FAUST_r",
        "method": "rfmnet",
        "geo_err_mean": np.float64(1.25),
        "geo_err_median": 1.0,
        "n_pairs": np.int64(380),
        "pck_auc": 0.9,
        "extra": float("nan"),
        "curve": np.array([0.5, 1.0]),
    }
    write_summary(tmp_path / "s.json", summary)
    loaded = json.loads((tmp_path / "s.json").read_text())
    assert loaded["geo_err_mean"] == 1.25 and loaded["n_pairs"] == 380
    assert loaded["extra"] is None and loaded["curve"] == [0.5, 1.0]
    assert set(SUMMARY_KEYS) <= set(loaded)
    for key in SUMMARY_KEYS:
        partial = {k: v for k, v in summary.items() if k != key}
        with pytest.raises(ValueError, match=key):
            write_summary(tmp_path / "bad.json", partial)
    assert not (tmp_path / "bad.json").exists()


def test_pair_csv(tmp_path):
    rows = [{"pair": "a-b", "geo_err": np.float32(1.5)}, {"pair": "b-a", "n_rows": 3}]
    write_pair_csv(tmp_path / "p.csv", rows)
    with open(tmp_path / "p.csv", newline="") as fh:
        got = list(csv.DictReader(fh))
    assert list(got[0]) == ["pair", "geo_err", "n_rows"]
    assert got[0]["geo_err"] == "1.5" and got[0]["n_rows"] == ""
    assert got[1] == {"pair": "b-a", "geo_err": "", "n_rows": "3"}


def test_plot_is_a_png(tmp_path):
    t = np.linspace(0, 0.25, 11)
    curves = {"ours": pck_curve(np.linspace(0, 0.1, 20), t), "baseline": (t, np.sqrt(t / 0.25))}
    path = tmp_path / "pck.png"
    plot_pck(path, curves)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    img = matplotlib.image.imread(path)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100
    assert [p.name for p in tmp_path.iterdir()] == ["pck.png"]  # no temp file left
    with pytest.raises(ValueError):
        plot_pck(tmp_path / "x.png", {})


def test_flipped_rows_counts_the_rows_on_the_wrong_side_only():
    """A row is flipped when it is far from the truth (above 5) and under half as far from the
    mirrored truth; a part-flipped map (a third of its rows mirrored) scores a third."""
    from rfmnet.metrics.geodesic_error import flipped_rows

    true = np.array([0.01, 0.02, 0.3, 0.3, 0.3, 0.01])
    mirrored = np.array([0.3, 0.3, 0.01, 0.2, 0.01, 0.004])  # rows 2 and 4 are flipped
    assert flipped_rows(true, mirrored) == pytest.approx(2 / 6)
    assert flipped_rows(true, true) == 0.0  # nearer neither: not flipped
    assert flipped_rows(np.zeros(0), np.zeros(0)) == 0.0
    acc = GeodesicErrorAccumulator()
    acc.add("a->b", true, sym_errors=mirrored)
    assert acc.pair_rows()[0]["flipped_rows"] == pytest.approx(2 / 6)
    acc.add("b->a", true, sym_errors=mirrored[:4])  # rows missing on one side: no row match
    assert "flipped_rows" not in acc.pair_rows()[1] and "geo_err_sym" in acc.pair_rows()[1]
    assert "flipped_rows_mean" not in acc.summary("X", "m")  # not every pair has it


def test_flips_pairs_above_10_and_both_normalizations(tmp_path):
    """With ``corres_sym/``: the ground-truth map has no flip; the map onto the mirrored truth
    flips every pair, scores zero against that truth and fails against the real one. Each pair
    also gets its error under the other normalization (the source's unit: sqrt(area) = 1, so
    x the source's diameter gives the sqrt(area) number)."""
    import trimesh
    from synthdata import write_dataset

    from rfmnet.baselines import ground_truth_p2p
    from rfmnet.data.shapeset import ShapeSet
    from rfmnet.geometry.preprocess import PreprocessConfig
    from rfmnet.metrics.evaluate import evaluate_pairs

    folder = write_dataset(tmp_path, "SYM", n_shapes=3, subdivisions=2)
    ico = np.asarray(trimesh.creation.icosphere(2).vertices)
    mirror = np.array([np.argmin(np.linalg.norm(ico - p * [-1, 1, 1], axis=1)) for p in ico])
    assert len(set(mirror)) == len(ico)  # a permutation of the template points
    (folder / "corres_sym").mkdir()
    for vts in (folder / "corres").glob("*.vts"):
        rows = np.loadtxt(vts, dtype=np.int64)
        np.savetxt(folder / "corres_sym" / f"{vts.stem}.sym.vts", rows[mirror], fmt="%d")
    ss = ShapeSet(
        tmp_path,
        "SYM",
        split="all",
        preprocess=PreprocessConfig(k=10, gradients=False),
        cache_dir=None,
        n_workers=1,
        progress=False,
    )
    pairs = [(0, 1), (1, 2), (2, 0)]

    def truth(i, j):
        return ground_truth_p2p(ss[i], ss[j], *ss.pair_corres(i, ss, j))

    def mirrored(i, j):
        cx, _ = ss.pair_corres(i, ss, j)
        return ground_truth_p2p(ss[i], ss[j], cx, ss.pair_corres_sym(i, ss, j))

    good = evaluate_pairs(ss, ss, pairs, truth, progress=False).summary("SYM", "gt")
    assert good["geo_err_mean"] < 1e-6 and good["n_sym_flips"] == 0
    assert good["n_pairs_above_10"] == 0 and good["geo_err_mean_diameter"] < 1e-6
    acc = evaluate_pairs(ss, ss, pairs, mirrored, progress=False, norm="diameter")
    bad = acc.summary("SYM", "mirror")
    assert bad["n_sym_flips"] == 3 and bad["n_pairs_above_10"] == 3
    assert bad["geo_err_mean"] > 10
    rows = acc.pair_rows()
    assert all(r["sym_flip"] == 1 and r["geo_err_sym"] < 1e-6 for r in rows)
    assert good["flipped_rows_mean"] == 0 and good["n_pairs_part_flipped"] == 0
    # every row off the symmetry plane is flipped; the rows on it map onto themselves
    assert bad["n_pairs_part_flipped"] == 3 and 0.5 < bad["flipped_rows_mean"] <= 1
    assert all(r["flipped_rows"] == pytest.approx(bad["flipped_rows_mean"]) for r in rows)
    diams = {name: ss.oracle(i).diameter() for i, name in enumerate(ss.names)}
    assert max(diams.values()) > 1.01 * min(diams.values())  # the shapes tell source from target
    for row in rows:  # sqrt(area) = 1: the other normalization's number is error x diameter
        source = row["pair"].split("->")[0]  # the paper divides by the source's diameter
        assert row["geo_err_sqrt_area"] == pytest.approx(row["geo_err"] * diams[source], rel=1e-9)
