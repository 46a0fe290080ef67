"""A sweep folder -> ``report/``: the results table (markdown + CSV), a per-run CSV and plots."""

from __future__ import annotations

import logging
import os
import re
from pathlib import Path

from rfmnet.atomic import atomic_write_text
from rfmnet.report.plots import (
    plot_error_against,
    plot_pck_curves,
    plot_training_loss,
    plot_val_error,
)
from rfmnet.report.runs import Run, load_runs
from rfmnet.report.tables import ResultTable, build_table, runs_csv, to_csv, to_markdown

log = logging.getLogger(__name__)

#: Row keys drawn on the x axis of an error plot (Fig. 12), and the plot's file name.
AXIS_KEYS = {"k": "error_vs_k.png", "fmap.n_scales": "error_vs_L.png"}


def latest_sweep(root: str | os.PathLike = "multirun") -> Path | None:
    """The newest sweep folder under ``root`` (the parent of the newest ``multirun.yaml``),
    or ``None`` when there is none."""
    found = sorted(Path(root).rglob("multirun.yaml"), key=lambda p: p.stat().st_mtime)
    return found[-1].parent if found else None


def write_report(
    root: str | os.PathLike,
    out_dir: str | os.PathLike | None = None,
    every: int = 50,
    layout: str = "auto",
    runs: list[Run] | None = None,
) -> dict[str, Path]:
    """Collect every run under ``root`` and write the report files.

    Files (in ``out_dir``, default ``root/report``): ``table.md`` and ``table.csv`` (rows =
    methods, columns = test settings, mean ± std over seeds), ``runs.csv`` (one line per run and
    setting), ``loss.png`` (training loss per ``every`` iterations, Fig. 10), ``val_error.png``
    (Fig. 11), ``error_vs_k.png`` / ``error_vs_L.png`` when k / L is a row key (Fig. 12) and
    ``pck_<setting>.png`` per test setting with PCK curves. Plots without data are skipped.

    Args:
        root: a sweep folder (or a run folder, or any folder above runs).
        out_dir: where to write.
        every: iterations per block of the training-loss plot.
        layout: ``auto`` | ``plain`` | ``ablation`` (see ``build_table``).
        runs: already loaded runs (default: ``load_runs(root)``).

    Returns:
        File label (``"table.md"``, ``"loss.png"``, ...) -> path, for the files written.
    """
    root = Path(root)
    out = Path(out_dir) if out_dir is not None else root / "report"
    runs = load_runs(root) if runs is None else runs
    table = build_table(runs, layout=layout)
    written: dict[str, Path] = {}

    def text(name: str, content: str) -> None:
        atomic_write_text(out / name, content)
        written[name] = out / name

    text("table.md", report_markdown(table, root, len(runs)))
    text("table.csv", to_csv(table))
    text("runs.csv", runs_csv(runs, root))
    plots = {
        "loss.png": lambda p: plot_training_loss(table, p, every=every),
        "val_error.png": lambda p: plot_val_error(table, p),
    }
    for key, name in AXIS_KEYS.items():
        plots[name] = lambda p, key=key: plot_error_against(table, key, p)
    for setting in table.settings:
        name = f"pck_{_safe(setting)}.png"
        plots[name] = lambda p, setting=setting: plot_pck_curves(table, setting, p)
    for name, draw in plots.items():
        path = draw(out / name)
        if path is not None:
            written[name] = path
    log.info("report of %d runs (%d rows) in %s", len(runs), len(table.rows), out)
    return written


def report_markdown(table: ResultTable, root: Path, n_runs: int) -> str:
    """``table.md``: a title, what the numbers are, and the table."""
    return (
        f"# Results: {root}\n\n"
        f"Mean geodesic error ×100 on unit-area shapes (mean ± sample std over seeds), "
        f"{n_runs} runs, {len(table.rows)} rows.\n\n" + to_markdown(table)
    )


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)
