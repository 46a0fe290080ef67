"""Shared pieces of the tests of the humans generator's test benchmarks (partial and scan)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

CONF = Path(__file__).resolve().parents[1] / "conf"


def ellipsoid(subdivisions: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """An ellipsoid mesh with axes 1, 0.6, 0.4: ``(verts [V, 3], faces [F, 3])``."""
    m = trimesh.creation.icosphere(subdivisions)
    return np.asarray(m.vertices) * [1.0, 0.6, 0.4], np.asarray(m.faces, dtype=np.int64)


def mesh_area(verts: np.ndarray, faces: np.ndarray) -> float:
    """Total area of a triangle mesh."""
    from rfmnet.data.humans import partial as PT

    return float(PT.face_areas(verts, faces).sum())


def vts_rows(folder: Path, name: str) -> np.ndarray:
    """The 0-based ground-truth rows of ``folder/corres/<name>.vts``."""
    return np.loadtxt(folder / "corres" / f"{name}.vts", dtype=np.int64) - 1


def gt_summary(data: str, root: Path, base: str, out: Path, cache: Path, *extra: str) -> dict:
    """``eval.py baseline=gt`` on benchmark data config ``data`` of the tiny dataset ``base``
    under ``root`` (k = 20, no generation, one thread, then the overrides ``extra``): the
    summary dict."""
    from hydra import compose, initialize_config_dir

    from rfmnet.cli.evaluate import run_evaluation

    overrides = [
        "baseline=gt",
        f"data={data}",
        f"data.root={root}",
        f"data.humans.base={base}",
        "data.generate=null",
        "data.k=20",
        "data.preprocess.k=20",
        "data.n_workers=1",
        "data.progress=false",
        f"paths.cache_dir={cache}",
        "progress=false",
        "torch_threads=1",
        *extra,
    ]
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        eval_cfg = compose("eval", overrides=overrides)
    return run_evaluation(eval_cfg, out)


def assert_second_run_writes_nothing(root: Path, cfg, worker_module, monkeypatch) -> None:
    """Generating a complete dataset again loads no body model, runs no worker of
    ``worker_module`` (its ``process_subject``) and touches no file."""
    import rfmnet.data.humans.model as model
    from rfmnet.data.humans import generate_humans

    stamps = {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}

    def forbidden(*args, **kwargs):
        raise AssertionError("a complete dataset must not be regenerated")

    monkeypatch.setattr(model, "load_body_model", forbidden)
    monkeypatch.setattr(worker_module, "process_subject", forbidden)
    assert generate_humans(root, cfg) == root / cfg.name
    assert stamps == {p: p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}
