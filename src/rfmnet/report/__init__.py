"""Results collector: sweep folders -> tables in the paper's layout and the paper's plots.

    python -m rfmnet.report multirun/k_study/2025-01-01_12-00-00
    python -m rfmnet.report SWEEP_DIR --evaluate data.test_name=SCAPE_r data.test_split=last:20

From Python::

    from rfmnet.report import build_table, load_runs, to_markdown, write_report

    runs = load_runs("multirun/ablation/2025-01-01_12-00-00")
    print(to_markdown(build_table(runs)))
    files = write_report("multirun/ablation/2025-01-01_12-00-00")   # table.md, loss.png, ...
"""

from rfmnet.report.collect import latest_sweep, write_report
from rfmnet.report.crosseval import best_checkpoint, evaluate_run, evaluate_runs
from rfmnet.report.plots import (
    binned_mean,
    mean_over_runs,
    plot_error_against,
    plot_pck_curves,
    plot_training_loss,
    plot_val_error,
)
from rfmnet.report.runs import Curve, Run, TestResult, find_run_dirs, load_run, load_runs
from rfmnet.report.tables import ResultTable, Row, Stats, build_table, runs_csv, to_csv, to_markdown

__all__ = [
    "Curve",
    "ResultTable",
    "Row",
    "Run",
    "Stats",
    "TestResult",
    "best_checkpoint",
    "binned_mean",
    "build_table",
    "evaluate_run",
    "evaluate_runs",
    "find_run_dirs",
    "latest_sweep",
    "load_run",
    "load_runs",
    "mean_over_runs",
    "plot_error_against",
    "plot_pck_curves",
    "plot_training_loss",
    "plot_val_error",
    "runs_csv",
    "to_csv",
    "to_markdown",
    "write_report",
]
