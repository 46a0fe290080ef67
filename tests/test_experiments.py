"""Every experiment file (one per table row) and sweep file composes, says what its table row
says, and runs on tiny data; one sweep runs end to end with ``-m`` and feeds the collector.

Tiny stand-ins of every dataset the files name (FAUST_r, SCAPE_r, SMAL_r, TOSCA_r, SHREC'16
cuts / holes with their full shapes, the embedded HUMANS and its discretization variants) are
written under one temporary data root, so the experiment files run with their own data groups
and only the splits, the root and the schedule (``debug=tiny``) overridden.
"""

from __future__ import annotations

import itertools
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, OmegaConf
from synthdata import write_dataset, write_partial_datasets

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"
EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))
SWEEPS = sorted(p.stem for p in (CONF / "sweep").glob("*.yaml") if not p.stem.startswith("_"))
HUMAN_VARIANTS = ("iso2k", "iso8k", "dense", "qes", "mc", "cloud")

# What each table row of the paper fixes (checked on the composed config, before any tiny
# override). A new experiment file must be listed here.
_T7 = {"shot": "resmlp", "dn": "diffusionnet", "sup": "fmap_sup", "unsup": "unsup"}
EXPECTED: dict[str, dict] = {
    "table1_faust": {"data.name": "FAUST_r", "data.test_split": "last:20"},
    "table1_scape": {"data.name": "SCAPE_r", "data.train_split": "first:51"},
    "table1_faust_on_scape": {"data.name": "FAUST_r", "data.test_name": "SCAPE_r"},
    "table1_scape_on_faust": {"data.name": "SCAPE_r", "data.test_name": "FAUST_r"},
    "table1_both": {
        "data.name": "FAUST_r",
        "data.test_split": "last:20",
        "data.train_also.0.name": "SCAPE_r",
        "data.train_also.0.train_split": "first:51",
        "data.train_also.0.test_split": "last:20",
    },
    "table2_orig": {"data.name": "HUMANS", "data.test_name": "HUMANS"},
    **{
        f"table2_{v if v != 'iso2k' else 'iso'}": {
            "data.name": "HUMANS",
            "data.test_name": f"HUMANS_{v}",
            "data.test_split": "auto",
        }
        for v in HUMAN_VARIANTS
    },
    "table3_tosca": {"data.name": "TOSCA_r", "data.pairs": "category"},
    "table4_smal": {"data.name": "SMAL_r", "fmap.name": "ot", "data.train_split": "file"},
    **{
        f"table5_{kind}": {
            "data.name": f"SHREC16_{kind}",
            "data.full_name": "SHREC16_null",
            "data.pairs": "partial",
            "backbone.name": "resmlp",
            "data.feature": "shot",
            "fmap.name": "wavelet",
            "loss.name": "unsup",
        }
        for kind in ("cuts", "holes")
    },
    **{  # the same partial path on the embedded humans' partial benchmark
        f"partial_humans_{kind}": {
            "data.name": f"HUMANS_{kind}",
            "data.full_name": "HUMANS_null",
            "data.pairs": "partial",
            "data.train_split": "file",
            "backbone.name": "resmlp",
            "data.feature": "shot",
            "fmap.name": "wavelet",
            "loss.name": "unsup",
        }
        for kind in ("cuts", "holes")
    },
    "scan_humans_xyz": {  # DiffusionNet on xyz with clean cloud twins (issue 15)
        "data.name": "HUMANS",
        "backbone.name": "diffusionnet",
        "backbone.input_features": "xyz",
        "data.feature": "xyz",
        "data.cloud_augment": 0.5,
        "data.cloud_scan": None,
        "data.rotate_augment": None,
    },
    "table6_eq2_k32": {"k": 32, "refine": None, "fmap.name": "lstsq", "data.k": 128},
    "table6_eq2_k32_zoomout": {"k": 32, "refine": "zoomout", "zoomout.k_start": 32},
    "table6_eq2_k64": {"k": 64, "refine": None, "fmap.name": "lstsq", "data.k": 128},
    "table6_eq2_k64_zoomout": {"k": 64, "refine": "zoomout", "zoomout.k_start": 64},
    "table6_ours_k128": {"k": 128, "refine": None, "fmap.name": "wavelet"},
    **{
        f"table7_{fe}_{fm}_{lo}": {
            "data.name": "FAUST_r",
            "backbone.name": _T7[fe],
            "fmap.name": fm,
            "loss.name": _T7[lo],
        }
        for fe, fm, lo in [
            ("shot", "lstsq", "sup"),
            ("shot", "wavelet", "sup"),
            ("shot", "wavelet", "unsup"),
            ("dn", "lstsq", "sup"),
            ("dn", "wavelet", "sup"),
            ("dn", "wavelet", "unsup"),
        ]
    },
}
for _name in EXPECTED:  # Table 6 is supervised ||C - C_gt||^2 on SCAPE_r throughout
    if _name.startswith("table6"):
        EXPECTED[_name].update({"data.name": "SCAPE_r", "loss.name": "fmap_sup"})

# (number of jobs, {override key: values}) of each sweep file, seeds included
SWEEP_EXPECTED = {
    "ablation": (18, {"seed": ["0", "1", "2"], "data": ["humans"]}),
    "k_study": (15, {"k": ["16", "32", "64", "128", "200"], "seed": ["0", "1", "2"]}),
    "L_study": (21, {"fmap.n_scales": [str(i) for i in range(1, 8)], "seed": ["0", "1", "2"]}),
    "stability": (18, {"fmap": ["lstsq", "wavelet"], "k": ["32", "64", "128"]}),
}


@pytest.fixture(scope="module")
def tiny_root(tmp_path_factory) -> Path:
    """Tiny stand-ins (6 shapes, 2 train / 2 test / 2 val) of every dataset the files name."""
    root = tmp_path_factory.mktemp("data")
    for seed, name in enumerate(["FAUST_r", "SCAPE_r", "SMAL_r", "TOSCA_r", "HUMANS"]):
        write_dataset(root, name, n_shapes=6, split=(2, 2, 2), seed=seed)
    for seed, v in enumerate(HUMAN_VARIANTS, start=10):
        write_dataset(root, f"HUMANS_{v}", n_shapes=4, split=(2, 2), seed=seed, cloud=v == "cloud")
    write_partial_datasets(root)
    write_partial_datasets(root, "HUMANS_null", {"HUMANS_cuts": "s00", "HUMANS_holes": "s00"})
    return root


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory) -> Path:
    """One operator cache for the whole module (the shapes are shared between runs)."""
    return tmp_path_factory.mktemp("cache")


def tiny_overrides(root: Path, cache: Path) -> list[str]:
    """Few steps at small k on the tiny stand-ins; the files keep their own data groups."""
    return [
        "debug=tiny",
        f"data.root={root}",
        f"paths.cache_dir={cache}",
        "data.generate=null",
        "data.n_workers=1",
        "data.train_split=auto",
        "data.test_split=auto",
        "data.max_test_pairs=1",
        "torch_threads=1",  # many threads on a few shared cores are several times slower
    ]


def compose_train(overrides: list[str]) -> DictConfig:
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("train", overrides=overrides, return_hydra_config=True)


def task_config(cfg: DictConfig) -> DictConfig:
    """The job's config without the ``hydra`` node (what ``train.py`` hands to the trainer)."""
    return OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"])


def sweep_override(name: str) -> str:
    """``sweep=NAME`` once train.yaml lists the sweep group in its defaults, else ``+sweep``."""
    defaults = OmegaConf.load(CONF / "train.yaml").defaults
    listed = any(isinstance(d, DictConfig) and "sweep" in d for d in defaults)
    return f"sweep={name}" if listed else f"+sweep={name}"


def sweep_jobs(name: str, cli: list[str] = ()) -> list[list[str]]:
    """The jobs of a sweep file as the basic sweeper builds them: its ``hydra.sweeper.params``
    (command-line overrides of the same key replace them), as a cartesian product."""
    params = compose_train([sweep_override(name)]).hydra.sweeper.params
    merged: dict[str, list[str]] = {}
    parser = OverridesParser.create()
    for o in parser.parse_overrides([f"{k}={v}" for k, v in params.items()] + list(cli)):
        key = o.get_key_element()
        if o.is_sweep_override():
            merged[key] = [f"{key}={v}" for v in o.sweep_string_iterator()]
        else:
            merged[key] = [f"{key}={o.get_value_element_as_str()}"]
    return [list(job) for job in itertools.product(*merged.values())]


def _run(cfg: DictConfig, run_dir: Path) -> dict:
    from rfmnet.cli.train import run_training

    result = run_training(task_config(cfg), run_dir)
    metrics = (run_dir / "csv" / "metrics.csv").read_text().splitlines()
    assert "train/loss" in metrics[0] and len(metrics) > 2
    assert Path(result["best_ckpt"]).exists()
    return result


# ------------------------------------------------------------------------- composition
def test_every_experiment_file_has_expectations():
    assert EXPERIMENTS, "no experiment files"
    assert sorted(EXPECTED) == EXPERIMENTS


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_experiment_composes_to_its_table_row(name, tiny_root, cache_dir):
    cfg = compose_train([f"experiment={name}"])
    for key, value in EXPECTED[name].items():
        assert OmegaConf.select(cfg, key) == value, f"{name}: {key}"
    # with the tiny override it still composes, keeps its method and resolves fully
    tiny = compose_train([f"experiment={name}", *tiny_overrides(tiny_root, cache_dir)])
    for key in ("backbone.name", "fmap.name", "loss.name", "refine", "data.pairs"):
        assert OmegaConf.select(tiny, key) == OmegaConf.select(cfg, key)
    OmegaConf.to_container(task_config(tiny), resolve=True)


def test_command_line_data_choice_beats_the_experiment_file():
    """``experiment=table1_faust data=humans`` is how docs/reproducing.md runs a benchmark row
    on the embedded data."""
    cfg = compose_train(["experiment=table7_shot_lstsq_sup", "data=humans"])
    assert cfg.data.name == "HUMANS" and cfg.backbone.name == "resmlp"
    assert cfg.fmap.name == "lstsq" and cfg.loss.name == "fmap_sup"


@pytest.mark.parametrize("name", SWEEPS)
def test_sweep_file_expands_to_its_jobs(name):
    n_jobs, values = SWEEP_EXPECTED[name]
    jobs = sweep_jobs(name)
    assert len(jobs) == n_jobs
    assert len({tuple(j) for j in jobs}) == n_jobs
    for key, expected in values.items():
        got = sorted({o.split("=", 1)[1] for j in jobs for o in j if o.split("=")[0] == key})
        assert got == sorted(expected), f"{name}: {key}"
    assert all("data=humans" in j for j in jobs)  # embedded data by default
    cfg = compose_train([sweep_override(name)])
    assert cfg.hydra.sweep.dir.startswith(f"multirun/{name}/")
    assert "data.root" in cfg.hydra.job.config.override_dirname.exclude_keys


def test_command_line_overrides_replace_the_sweep_values():
    jobs = sweep_jobs("k_study", ["k=16,24", "seed=0", "data=faust_r"])
    assert jobs == [["data=faust_r", "k=16", "seed=0"], ["data=faust_r", "k=24", "seed=0"]]


@pytest.mark.parametrize("name", SWEEPS)
def test_every_job_of_every_sweep_composes(name, tiny_root, cache_dir):
    seen = set()
    for job in sweep_jobs(name, ["seed=0"]):
        cfg = compose_train([sweep_override(name), *job, *tiny_overrides(tiny_root, cache_dir)])
        key = (cfg.backbone.name, cfg.fmap.name, cfg.loss.name, cfg.k, cfg.fmap.get("n_scales"))
        seen.add(key)
        assert cfg.data.name == "HUMANS"
        assert cfg.data.preprocess.k >= cfg.k
        if name == "stability":
            assert cfg.loss.name == "fmap_sup"
    assert len(seen) == SWEEP_EXPECTED[name][0] // 3  # every job is a different method


def test_zoomout_start_reaches_the_model(tiny_root, cache_dir):
    """Table 6's "+ZoomOut 64...128" starts ZoomOut at k=64 and refines up to data.k=128."""
    from rfmnet.cli.train import build_model

    # without debug=tiny: it comes last in the defaults and would set k=16
    tiny = [o for o in tiny_overrides(tiny_root, cache_dir) if o != "debug=tiny"]
    cfg = compose_train(["experiment=table6_eq2_k64_zoomout", *tiny])
    model = build_model(task_config(cfg))
    assert model.refine == "zoomout" and model.k == 64 and cfg.data.k == 128
    assert model.zoomout_cfg.get("k_start") == 64


# ---------------------------------------------------------------------- end-to-end runs
# One run per distinct code path: cross-dataset test set, point-cloud test set (validation
# runs on it), Eq. (4), partial shapes with SHOT + ResMLP and a rectangular wavelet map,
# Eq. (2) + ZoomOut at test time (test_after_fit), pairs within categories.
REPRESENTATIVE = [
    ("table1_faust_on_scape", []),
    ("table2_cloud", []),
    ("table3_tosca", []),
    ("table4_smal", []),
    ("table5_cuts", []),
    # ZoomOut 32 -> 40 (the file's 128 eigenpairs would only slow the tiny run down)
    ("table6_eq2_k32_zoomout", ["test_after_fit=true", "data.k=40", "data.preprocess.k=40"]),
]


@pytest.mark.parametrize(("name", "extra"), REPRESENTATIVE)
def test_representative_experiment_runs(name, extra, tiny_root, cache_dir, tmp_path):
    cfg = compose_train([f"experiment={name}", *tiny_overrides(tiny_root, cache_dir), *extra])
    result = _run(cfg, tmp_path / "run")
    if "test_after_fit=true" in extra:
        assert result["test"]["n_pairs"] == 1 and np.isfinite(result["test"]["geo_err_mean"])


@pytest.mark.parametrize("name", [s for s in SWEEPS if s != "k_study"])
def test_first_job_of_each_sweep_runs(name, tiny_root, cache_dir, tmp_path):
    """k_study runs in full (two jobs) in the multirun test below."""
    job = sweep_jobs(name, ["seed=0"])[0]
    cfg = compose_train([sweep_override(name), *job, *tiny_overrides(tiny_root, cache_dir)])
    _run(cfg, tmp_path / "run")


def test_multirun_sweep_end_to_end_feeds_the_collector(tiny_root, cache_dir, tmp_path):
    """``python train.py -m sweep=k_study`` (two k values, one seed) -> the report."""
    from rfmnet.report import build_table, load_runs, write_report

    sweep_dir = tmp_path / "multirun"
    cmd = [
        sys.executable,
        "train.py",
        "-m",
        sweep_override("k_study"),
        "k=16,24",
        "seed=0",
        *tiny_overrides(tiny_root, cache_dir),
        "test_after_fit=true",
        f"hydra.sweep.dir={sweep_dir}",
    ]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    jobs = sorted(p.name for p in sweep_dir.iterdir() if p.is_dir())
    assert len(jobs) == 2 and "k=16," in jobs[0] and "k=24," in jobs[1]
    assert not any(s in j for j in jobs for s in ("data.root", "cache_dir", "debug", "sweep"))
    runs = load_runs(sweep_dir)
    table = build_table(runs)
    assert table.keys == ["k"] and [r.values["k"] for r in table.rows] == [16, 24]
    assert table.settings == ["HUMANS"]
    files = write_report(sweep_dir)
    for name in ("table.md", "table.csv", "runs.csv", "loss.png", "val_error.png"):
        assert files[name].exists(), name
    assert files["error_vs_k.png"].stat().st_size > 1000
    assert files["pck_HUMANS.png"].exists()
    lines = files["table.md"].read_text().splitlines()
    assert any(line.startswith("| 16 |") for line in lines)
