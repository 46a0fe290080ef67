"""``python -m rfmnet.report SWEEP_DIR``: write SWEEP_DIR/report/ and print the table."""

from __future__ import annotations

import argparse
import logging
import sys

from rfmnet.errors import ConfigError


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m rfmnet.report",
        description=(
            "Collect the training runs under SWEEP_DIR (a multirun sweep folder, a run folder or "
            "any folder above runs) into a results table (markdown + CSV, mean ± std over seeds) "
            "and plots (training loss per 50 iterations, validation error against iterations, "
            "error against k / L, PCK curves)."
        ),
    )
    parser.add_argument("sweep_dir", help="sweep or run folder, e.g. multirun/k_study/<time>")
    parser.add_argument("--out", default=None, help="output folder (default SWEEP_DIR/report)")
    parser.add_argument(
        "--every", type=int, default=50, help="iterations per point of the loss plot (50)"
    )
    parser.add_argument(
        "--layout",
        choices=("auto", "plain", "ablation"),
        default="auto",
        help="table layout: ablation = Table 7's Yes/No columns (auto detects it)",
    )
    parser.add_argument(
        "--evaluate",
        nargs="+",
        action="append",
        default=[],
        metavar="data.KEY=VALUE",
        help=(
            "first evaluate every run's best checkpoint on another test set, written to "
            "<run>/test_<NAME>/ (repeat the flag for several test sets), e.g. "
            "--evaluate data.test_name=SCAPE_r data.test_split=last:20"
        ),
    )
    parser.add_argument("--force", action="store_true", help="redo existing --evaluate results")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")

    from rfmnet.report.collect import write_report
    from rfmnet.report.crosseval import evaluate_runs
    from rfmnet.report.runs import load_runs

    try:
        runs = load_runs(args.sweep_dir)
        for overrides in args.evaluate:
            evaluate_runs(runs, overrides, force=args.force)
        if args.evaluate:
            runs = load_runs(args.sweep_dir)
        files = write_report(
            args.sweep_dir, out_dir=args.out, every=args.every, layout=args.layout, runs=runs
        )
    except ConfigError as exc:
        logging.getLogger("rfmnet.report").error("%s", exc)
        return 2
    sys.stdout.write(files["table.md"].read_text())
    for path in files.values():
        logging.getLogger("rfmnet.report").info("wrote %s", path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
