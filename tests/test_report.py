"""The results collector: exact statistics and binning, paper layouts of tables, plots, the CLI
and the cross-dataset evaluation of finished runs.

Sweeps are written by hand (``fake_sweep``) with configs composed from the real ``conf/`` (so the
collector reads what Hydra writes, interpolations included) and known numbers, so every cell of
every table is checked exactly.
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf
from synthdata import write_dataset

from rfmnet.errors import ConfigError
from rfmnet.report import (
    Curve,
    Stats,
    best_checkpoint,
    binned_mean,
    build_table,
    evaluate_run,
    find_run_dirs,
    load_run,
    load_runs,
    mean_over_runs,
    to_csv,
    to_markdown,
    write_report,
)
from rfmnet.report.__main__ import main as report_main
from rfmnet.report.crosseval import eval_data_config
from rfmnet.report.runs import read_metrics

CONF = str(Path(__file__).resolve().parents[1] / "conf")

#: Table 7 rows in the paper's order: (experiment, Feat. Extr., Comp. Fun. M., Loss)
ABLATION_ROWS = [
    ("table7_shot_lstsq_sup", "No", "No", "No"),
    ("table7_shot_wavelet_sup", "No", "Yes", "No"),
    ("table7_shot_wavelet_unsup", "No", "Yes", "Yes"),
    ("table7_dn_lstsq_sup", "Yes", "No", "No"),
    ("table7_dn_wavelet_sup", "Yes", "Yes", "No"),
    ("table7_dn_wavelet_unsup", "Yes", "Yes", "Yes"),
]


@functools.cache
def _composed(overrides: tuple[str, ...]) -> DictConfig:
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose("train", overrides=list(overrides))


def train_config(*overrides: str) -> DictConfig:
    """A fresh copy of a composed train config (unresolved, as Hydra saves it)."""
    return _composed(tuple(overrides)).copy()


def _pck(err: float) -> tuple[np.ndarray, np.ndarray]:
    """A monotone PCK curve whose fraction reaches 1 at twice the error."""
    t = np.linspace(0.0, 0.25, 101)
    return t, np.clip(t / (2 * err / 100), 0.0, 1.0)


def write_run(
    folder: Path,
    cfg: DictConfig,
    overrides: list[str],
    results: dict[str, float],
    losses: np.ndarray | None = None,
    val: dict[int, float] | None = None,
    summary_dir: dict[str, str] | None = None,
) -> Path:
    """A run folder as ``train.py`` leaves it: ``.hydra/``, ``csv/metrics.csv`` (CSVLogger
    layout: interleaved rows with empty cells), a ``summary.json`` + ``pck.csv`` per test set
    (``results``: test dataset -> geo_err_mean; ``test/`` for the training dataset)."""
    (folder / ".hydra").mkdir(parents=True)
    OmegaConf.save(cfg, folder / ".hydra" / "config.yaml")
    OmegaConf.save(OmegaConf.create(overrides), folder / ".hydra" / "overrides.yaml")
    rows = ["epoch,lr-Adam,step,train/loss,train/unsup,val/geo_err"]
    losses = np.linspace(1.0, 0.5, 120) if losses is None else losses
    val = {59: 20.0, 119: 10.0} if val is None else val
    for step, loss in enumerate(float(v) for v in losses):
        rows.append(f",0.001,{step},,,")
        rows.append(f"0,,{step},{loss!r},{loss!r},")
        if step in val:
            rows.append(f"0,,{step},,,{val[step]!r}")
    (folder / "csv").mkdir()
    (folder / "csv" / "metrics.csv").write_text("\n".join(rows) + "\n")
    train = cfg.data.name
    for dataset, err in results.items():
        sub = (summary_dir or {}).get(dataset) or (
            "test" if dataset == train else f"test_{dataset}"
        )
        out = folder / sub
        out.mkdir(parents=True)
        summary = {
            "dataset": dataset,
            "method": "m",
            "geo_err_mean": err,
            "geo_err_median": err / 2,
            "n_pairs": 4,
            "pck_auc": 0.5,
            "setting": "whatever the evaluation called it",
        }
        (out / "summary.json").write_text(json.dumps(summary))
        t, f = _pck(err)
        lines = ["threshold,fraction"] + [
            f"{float(a)!r},{float(b)!r}" for a, b in zip(t, f, strict=True)
        ]
        (out / "pck.csv").write_text("\n".join(lines) + "\n")
    return folder


def fake_sweep(root: Path, kind: str) -> Path:
    """A sweep folder of finished runs with known results.

    ``ablation``: the six Table 7 rows x seeds 0, 1, 2; row r has geo_err ``r + 1 + 0.1 s`` on
    HUMANS and twice that on HUMANS_iso2k (a cross-dataset evaluation), so each cell is
    ``mean = base + 0.1``, ``std = 0.1``. ``k_study``: k in {16, 128, 200}, seeds 0, 1, error
    ``400 / k + s``. ``stability``: Eq. (2) / Eq. (6) x k in {32, 64}, one seed.
    """
    sweep = root / kind
    if kind == "ablation":
        for r, (exp, *_) in enumerate(ABLATION_ROWS):
            for s in range(3):
                cfg = train_config(f"experiment={exp}", "data=humans")
                cfg.seed = s
                ov = ["data=humans", f"experiment={exp}", f"seed={s}", "sweep=ablation"]
                base = r + 1 + 0.1 * s
                write_run(
                    sweep / f"experiment={exp},seed={s}",
                    cfg,
                    ov,
                    {"HUMANS": base, "HUMANS_iso2k": 2 * base},
                    losses=np.full(120, float(r + 1)),
                )
    elif kind == "k_study":
        for k in (200, 16, 128):  # written out of order: rows must sort numerically
            for s in range(2):
                cfg = train_config(f"k={k}")
                cfg.seed = s
                write_run(
                    sweep / f"k={k},seed={s}", cfg, [f"k={k}", f"seed={s}"], {"HUMANS": 400 / k + s}
                )
    elif kind == "stability":
        for fmap in ("wavelet", "lstsq"):
            for k in (64, 32):
                cfg = train_config(f"fmap={fmap}", f"k={k}", "loss=fmap_sup")
                ov = [f"fmap={fmap}", f"k={k}", "loss=fmap_sup", "seed=0"]
                write_run(sweep / f"fmap={fmap},k={k}", cfg, ov, {"HUMANS": k / 10})
    else:
        raise ValueError(kind)
    (sweep / "multirun.yaml").write_text("hydra: {}\n")
    return sweep


# ------------------------------------------------------------------ pure pieces
def test_stats_are_mean_and_sample_std():
    st = Stats.of([1.0, 2.0, 3.0])
    assert (st.mean, st.std, st.n) == (2.0, 1.0, 3)
    assert st.text() == "2.00 ± 1.00"
    assert Stats.of([1.5]).text() == "1.50" and math.isnan(Stats.of([1.5]).std)
    assert Stats.of([]).text() == "–" and Stats.of([math.nan, None]).n == 0


def test_binned_mean_averages_blocks_of_iterations():
    steps = np.arange(120)
    x, y = binned_mean(Curve(steps, steps.astype(float)), every=50)
    np.testing.assert_array_equal(x, [50, 100, 150])
    np.testing.assert_allclose(y, [24.5, 74.5, 109.5])
    values = steps.astype(float)
    values[:50] = np.nan  # a block without a finite value disappears
    x, y = binned_mean(Curve(steps, values), every=50)
    np.testing.assert_array_equal(x, [100, 150])
    with pytest.raises(ValueError, match="every"):
        binned_mean(Curve(steps, values), every=0)


def test_mean_over_runs_uses_the_runs_present_at_each_x():
    x, m, s = mean_over_runs(
        [(np.array([1, 2]), np.array([1.0, 3.0])), (np.array([2, 3]), np.array([5.0, 7.0]))]
    )
    np.testing.assert_array_equal(x, [1, 2, 3])
    np.testing.assert_allclose(m, [1.0, 4.0, 7.0])
    np.testing.assert_allclose(s, [0.0, 1.0, 0.0])


def test_read_metrics_parses_interleaved_csvlogger_rows(tmp_path):
    path = tmp_path / "metrics.csv"
    path.write_text(
        "epoch,lr-Adam,step,train/loss,val/geo_err\n"
        ",0.001,0,,\n0,,0,2.5,\n0,,1,nan,\n0,,1,,7.5\n0,,1,1.5,\n"
    )
    curves = read_metrics(path)
    np.testing.assert_array_equal(curves["train/loss"].steps, [0, 1])
    np.testing.assert_allclose(curves["train/loss"].values, [2.5, 1.5])  # last value wins
    np.testing.assert_allclose(curves["val/geo_err"].values, [7.5])
    assert read_metrics(tmp_path / "missing.csv") == {}


# ------------------------------------------------------------------ tables
def test_ablation_sweep_gives_table7_layout_with_exact_cells(tmp_path):
    runs = load_runs(fake_sweep(tmp_path, "ablation"))
    assert len(runs) == 18
    table = build_table(runs)
    assert table.layout == "ablation"
    assert table.settings == ["HUMANS", "HUMANS-on-HUMANS_iso2k"]
    md = to_markdown(table).splitlines()
    header = "| Feat. Extr. | Comp. Fun. M. | Loss | HUMANS | HUMANS on HUMANS_iso2k | seeds |"
    assert md[0] == header
    for r, (_, fe, fm, lo) in enumerate(ABLATION_ROWS):
        base = r + 1 + 0.1
        cells = f"{base:.2f} ± 0.10 | {2 * base:.2f} ± 0.20 | 3"
        assert md[2 + r] == f"| {fe} | {fm} | {lo} | {cells} |"
    for r, row in enumerate(table.rows):
        st = row.stats("HUMANS")
        assert st.n == 3 and st.mean == pytest.approx(r + 1.1) and st.std == pytest.approx(0.1)
    csv_lines = to_csv(table).splitlines()
    head = "Feat. Extr.,Comp. Fun. M.,Loss,HUMANS mean,HUMANS std,HUMANS n,"
    assert csv_lines[0].startswith(head)
    first = csv_lines[1].split(",")
    assert first[:3] == ["No", "No", "No"] and first[-1] == "0 1 2"
    np.testing.assert_allclose([float(v) for v in first[3:9]], [1.1, 0.1, 3, 2.2, 0.2, 3])


def test_k_sweep_rows_are_k_sorted_numerically_and_derived_keys_are_hidden(tmp_path):
    table = build_table(load_runs(fake_sweep(tmp_path, "k_study")))
    assert table.layout == "plain" and table.keys == ["k"]  # data.k, preprocess.k follow k
    assert [r.values["k"] for r in table.rows] == [16, 128, 200]
    for row in table.rows:
        st = row.stats("HUMANS")
        k = row.values["k"]
        assert st.mean == pytest.approx(400 / k + 0.5) and st.std == pytest.approx(math.sqrt(0.5))
    assert to_markdown(table).splitlines()[2].startswith("| 16 | 25.50 ± 0.71 | 2 |")


def test_stability_rows_use_paper_notation(tmp_path):
    table = build_table(load_runs(fake_sweep(tmp_path, "stability")))
    assert table.keys == ["fmap.name", "k"]
    assert [table.label(r) for r in table.rows] == [
        "Eq. (2), k=32",
        "Eq. (2), k=64",
        "Eq. (6), k=32",
        "Eq. (6), k=64",
    ]
    assert to_markdown(table).splitlines()[0] == "| fmap | k | HUMANS | seeds |"
    assert "paper" not in to_markdown(table)  # no published rows for the embedded data


def test_table1_runs_are_one_method_with_the_four_settings_as_columns(tmp_path):
    """Train/test data is the column, not the row: the paper's FAUST | SCAPE | F on S | S on F."""
    results = {
        "table1_faust": {"FAUST_r": 1.0},
        "table1_scape": {"SCAPE_r": 1.2},
        "table1_faust_on_scape": {"SCAPE_r": 1.4},
        "table1_scape_on_faust": {"FAUST_r": 0.9},
    }
    for exp, res in results.items():
        write_run(tmp_path / exp, train_config(f"experiment={exp}"), [f"experiment={exp}"], res)
    table = build_table(load_runs(tmp_path))
    assert table.keys == [] and len(table.rows) == 1
    assert table.settings == ["FAUST_r", "SCAPE_r", "FAUST_r-on-SCAPE_r", "SCAPE_r-on-FAUST_r"]
    md = to_markdown(table).splitlines()
    assert (
        md[0] == "| method | FAUST_r | SCAPE_r | FAUST_r on SCAPE_r | SCAPE_r on FAUST_r | seeds |"
    )
    assert md[2] == "| diffusionnet-wavelet-unsup | 1.00 | 1.20 | 1.40 | 0.90 | 1 |"
    # the published rows beside ours, each with its normalization
    assert md[3] == "| *paper: RFMNet (geodesic diameter)* | 1 | 1.2 | 1.4 | 1 | — |"
    assert md[4] == "| *paper: strongest baseline (geodesic diameter)* | 1.1 | 1.9 | 2.4 |  | — |"
    assert md[5] == "| *best published since (sqrt area)* | 1.36 | 1.75 | 2.2 | 1.6 | — |"
    assert len(md) == 6


def test_table6_rows_are_fmap_k_and_refinement(tmp_path):
    exps = ["table6_ours_k128", "table6_eq2_k64_zoomout", "table6_eq2_k32", "table6_eq2_k64"]
    exps.append("table6_eq2_k32_zoomout")
    for n, exp in enumerate(exps):
        write_run(tmp_path / exp, train_config(f"experiment={exp}"), [], {"SCAPE_r": n + 1.0})
    table = build_table(load_runs(tmp_path))
    assert table.keys == ["fmap.name", "k", "refine"]
    md = to_markdown(table).splitlines()
    assert md[0] == "| fmap | k | refinement | SCAPE_r | seeds |"
    assert md[2:7] == [
        "| Eq. (2) | 32 | none | 3.00 | 1 |",
        "| Eq. (2) | 32 | ZoomOut | 5.00 | 1 |",
        "| Eq. (2) | 64 | none | 4.00 | 1 |",
        "| Eq. (2) | 64 | ZoomOut | 2.00 | 1 |",
        "| Eq. (6) | 128 | none | 1.00 | 1 |",
    ]


def test_runs_differing_only_in_seed_paths_or_test_set_are_one_method(tmp_path):
    for s, root in enumerate(["/data/a", "/elsewhere"]):
        cfg = train_config()
        cfg.seed, cfg.data.root, cfg.data.n_workers, cfg.torch_threads = s, root, 1 + s, 1
        cfg.data.test_name = "HUMANS_cloud" if s else None
        write_run(tmp_path / f"r{s}", cfg, [], {"HUMANS_cloud" if s else "HUMANS": 3.0})
    table = build_table(load_runs(tmp_path))
    assert len(table.rows) == 1 and table.keys == []
    assert table.settings == ["HUMANS", "HUMANS-on-HUMANS_cloud"]
    md = to_markdown(table).splitlines()
    assert md[0] == "| method | HUMANS | HUMANS on HUMANS_cloud | seeds |"
    assert md[2] == "| diffusionnet-wavelet-unsup | 3.00 (n=1) | 3.00 (n=1) | 2 |"


def test_discretization_columns_follow_the_paper_order(tmp_path):
    cfg = train_config()
    order = ["HUMANS_cloud", "HUMANS_mc", "HUMANS_iso2k", "HUMANS", "HUMANS_qes", "HUMANS_dense"]
    write_run(tmp_path / "r", cfg, [], {d: 1.0 for d in order})
    table = build_table(load_runs(tmp_path))
    suffixes = [s.rpartition("_")[2] if "-on-" in s else "orig" for s in table.settings]
    assert suffixes == ["orig", "iso2k", "dense", "qes", "mc", "cloud"]


def test_setting_comes_from_the_runs_training_set_not_the_eval_label(tmp_path):
    cfg = train_config("data=faust_r")
    run = load_run(write_run(tmp_path / "r", cfg, [], {"FAUST_r": 1.0, "SCAPE_r": 2.0}))
    assert sorted(run.tests) == ["FAUST_r", "FAUST_r-on-SCAPE_r"]
    assert run.tests["FAUST_r-on-SCAPE_r"].summary["geo_err_mean"] == 2.0


def test_find_run_dirs_skips_other_hydra_apps_and_empty_folders(tmp_path):
    write_run(tmp_path / "run", train_config(), [], {"HUMANS": 1.0})
    (tmp_path / "run" / "eval" / ".hydra").mkdir(parents=True)  # an eval.py run inside
    (tmp_path / "run" / "eval" / ".hydra" / "config.yaml").write_text("k: 128\nbaseline: gt\n")
    assert find_run_dirs(tmp_path) == [tmp_path / "run"]
    with pytest.raises(ConfigError, match="no training run"):
        load_runs(tmp_path / "run" / "eval")
    with pytest.raises(ConfigError, match="not a folder"):
        load_runs(tmp_path / "nope")
    with pytest.raises(ConfigError, match="layout"):
        build_table(load_runs(tmp_path), layout="fancy")


# ------------------------------------------------------------------ report files, CLI
def test_write_report_writes_tables_and_every_plot(tmp_path):
    sweep = fake_sweep(tmp_path, "k_study")
    files = write_report(sweep)
    assert {"table.md", "table.csv", "runs.csv", "loss.png", "val_error.png"} <= set(files)
    assert "error_vs_k.png" in files and "error_vs_L.png" not in files
    assert "pck_HUMANS.png" in files
    for path in files.values():
        assert path.parent == sweep / "report" and path.stat().st_size > 0
    for name in ("loss.png", "val_error.png", "error_vs_k.png", "pck_HUMANS.png"):
        assert files[name].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    runs_csv = files["runs.csv"].read_text().splitlines()
    assert len(runs_csv) == 1 + 6
    assert runs_csv[0].startswith("run,seed,method,k,train,setting,geo_err_mean")
    assert ",0.5,10.0,0," in runs_csv[1]  # last train loss, best val error, no skipped step


def test_cli_prints_the_table_and_fails_cleanly_without_runs(tmp_path, capsys):
    sweep = fake_sweep(tmp_path, "ablation")
    assert report_main([str(sweep), "--out", str(tmp_path / "out"), "--every", "10"]) == 0
    out = capsys.readouterr().out
    assert "| Feat. Extr. | Comp. Fun. M. | Loss |" in out
    assert (tmp_path / "out" / "loss.png").exists()
    assert report_main([str(sweep), "--layout", "plain", "--out", str(tmp_path / "o2")]) == 0
    assert "| feature extractor | fmap | loss |" in capsys.readouterr().out
    (tmp_path / "empty").mkdir()
    assert report_main([str(tmp_path / "empty")]) == 2


# ------------------------------------------------------------------ cross-dataset evaluation
def test_evaluate_run_adds_a_cross_dataset_column_from_a_real_checkpoint(tmp_path):
    from rfmnet.cli.train import run_training

    root = tmp_path / "data"
    write_dataset(root, "TINY", n_shapes=6, split=(2, 2, 2))
    write_dataset(root, "OTHER", n_shapes=3, seed=7)
    cfg = train_config(
        "data=generic",
        f"data.root={root}",
        "data.name=TINY",
        "debug=tiny",
        "data.n_workers=1",
        "torch_threads=1",
    )
    run_dir = tmp_path / "run"
    run_training(cfg, run_dir)
    (run_dir / ".hydra").mkdir()
    OmegaConf.save(cfg, run_dir / ".hydra" / "config.yaml")
    assert best_checkpoint(run_dir).name != "last.ckpt"
    with pytest.raises(ConfigError, match="only data"):
        eval_data_config(run_dir, ["k=3"])
    assert eval_data_config(run_dir, ["data.test_name=OTHER"])["root"] == str(root)
    run = load_run(run_dir)
    out = evaluate_run(run, ["data.test_name=OTHER", "data.max_test_pairs=2"])
    assert out == run_dir / "test_OTHER"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["dataset"] == "OTHER" and summary["n_pairs"] == 2
    assert summary["setting"] == "TINY-on-OTHER"
    table = build_table(load_runs(run_dir))
    assert table.settings == ["TINY-on-OTHER"]  # debug=tiny skips the test after fit
    mtime = (out / "summary.json").stat().st_mtime_ns
    evaluate_run(run, ["data.test_name=OTHER"])  # exists: not redone
    assert (out / "summary.json").stat().st_mtime_ns == mtime


def test_convergence_step_says_when_a_run_settled_and_when_it_did_not():
    from rfmnet.report.runs import Curve
    from rfmnet.report.tables import convergence_step

    steps = np.arange(100, 1100, 100)
    settled = Curve(steps, np.array([9, 5, 3, 2.08, 2.02, 2.0, 2.01, 1.99, 2.0, 2.0]))
    assert convergence_step(settled) == (400, 1000)
    moving = Curve(steps, np.array([30, 28, 26, 24, 22, 20, 18, 16, 14, 12.0]))
    assert convergence_step(moving) == (None, 1000)
    assert convergence_step(Curve(steps[:2], np.array([3.0, 2.0]))) == (None, 200)
