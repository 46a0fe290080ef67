"""``python -m rfmnet.data.geodesics ROOT/NAME``: write or check a dataset's ``dist/*.mat``."""

from __future__ import annotations

import argparse
import collections
import logging
import sys
import time
from pathlib import Path

from rfmnet.data.geodesics.writer import write_dataset
from rfmnet.errors import ConfigError, DatasetError, DatasetNotFoundError
from rfmnet.geometry.geodesics.oracle import METHODS

#: statuses that make the command exit with 1
FAILED = ("invalid", "repaired", "failed", "differs")


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = argparse.ArgumentParser(
        prog="python -m rfmnet.data.geodesics",
        description=(
            "Write the full geodesic matrix of every shape of a dataset folder to "
            "dist/<shape>.mat (key 'dist', float32, distances on the unit-area shape: the "
            "community layout's convention), with the batched heat method. Complete files are "
            "skipped, so an interrupted run resumes; files are written atomically."
        ),
    )
    p.add_argument("folder", type=Path, help="the dataset folder ROOT/NAME (with off/ or shapes/)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--out", type=Path, help="write the .mat files into this folder")
    where.add_argument(
        "--in-place",
        action="store_true",
        help="write them into the dataset's own FOLDER/dist (the only way this command writes "
        "into your dataset: you ask for it by name)",
    )
    p.add_argument("--method", choices=METHODS, default="heat", help="default: heat")
    p.add_argument(
        "--check",
        action="store_true",
        help="compare the existing files with computed distances; write nothing",
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace existing files (default: skip them)"
    )
    p.add_argument("--shapes", nargs="+", metavar="NAME", help="only these shapes")
    p.add_argument(
        "--cloud-neighbors",
        type=int,
        default=30,
        help="point clouds: neighbourhood size of the per-point area (default 30, the loader's)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar, warnings only")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING if args.quiet else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if args.out is None and not args.in_place and not args.check:
        print(
            f"error: say where the matrices go: --in-place writes them into {args.folder / 'dist'}"
            " (your dataset's folder, where the loader finds them), --out DIR anywhere else",
            file=sys.stderr,
        )
        return 2
    t0 = time.perf_counter()
    try:
        results = write_dataset(
            args.folder,
            out=args.out,
            method=args.method,
            check=args.check,
            overwrite=args.overwrite,
            names=args.shapes,
            cloud_neighbors=args.cloud_neighbors,
            progress=not args.quiet,
        )
    except (ConfigError, DatasetError, DatasetNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    counts = collections.Counter(r.status for r in results)
    summary = ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
    print(f"{len(results)} shapes in {time.perf_counter() - t0:.1f} s: {summary}")
    return 1 if any(r.status in FAILED for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
