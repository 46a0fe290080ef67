"""``python -m rfmnet.data.humans``: generate the embedded human dataset, or preview it."""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from rfmnet.data.humans.config import HumansConfig, PartialConfig, ScanConfig, small_config
from rfmnet.data.humans.generate import ensure_humans
from rfmnet.data.layout import default_data_root
from rfmnet.errors import ConfigError
from rfmnet.runtime import clean_shutdown


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface."""
    p = argparse.ArgumentParser(
        prog="python -m rfmnet.data.humans",
        description=(
            "Generate FAUST-like human bodies with the anny body model (N subjects x M poses, "
            "remeshed, exact ground truth, disjoint train/test subjects and poses) in the "
            "community layout, plus re-discretized test sets. A complete folder is reused. "
            "The first run builds anny's model (~3 min, ~1.8 GB RAM, ~760 MB in "
            "$ANNY_CACHE_DIR, default ~/.cache/rfmnet/anny)."
        ),
    )
    # in this order: the order of --help
    defaults = HumansConfig()
    _add_run_args(p, defaults)
    _add_size_args(p, defaults)
    _add_benchmark_args(p, ScanConfig())
    _add_mesh_and_preview_args(p)
    return p


def _add_run_args(p: argparse.ArgumentParser, defaults: HumansConfig) -> None:
    """Where to write, which preset, how many workers, which seed."""
    p.add_argument(
        "--root",
        type=Path,
        default=default_data_root(),
        help="data root (default: $RFMNET_DATA or ./data)",
    )
    p.add_argument("--name", default=None, help="dataset folder name (default: HUMANS)")
    p.add_argument(
        "--small",
        action="store_true",
        help="tiny test-size dataset (6 shapes of ~1,000 vertices, named HUMANS_small)",
    )
    p.add_argument("--workers", type=int, default=None, help="remeshing processes (default 2)")
    p.add_argument("--seed", type=int, default=defaults.seed, help="random seed (default: 0)")


def _add_size_args(p: argparse.ArgumentParser, defaults: HumansConfig) -> None:
    """The dataset size: subjects and poses per split, and how many subjects are children."""
    for flag, key in (
        ("--train-subjects", "n_train_subjects"),
        ("--test-subjects", "n_test_subjects"),
        ("--train-poses", "n_train_poses"),
        ("--test-poses", "n_test_poses"),
        ("--val-subjects", "n_val_subjects"),
        ("--val-poses", "n_val_poses"),
    ):
        p.add_argument(flag, type=int, default=None, help=f"default: {getattr(defaults, key)}")
    p.add_argument(
        "--children",
        type=int,
        default=None,
        help="non-isometric benchmark: this many of the test and of the validation subjects "
        "are children aged 4-11 (default: 0, all adults; use another --name)",
    )
    p.add_argument(
        "--max-age",
        type=float,
        default=None,
        help=f"oldest adult, morphological years (default: {defaults.max_age:g})",
    )
    p.add_argument(
        "--train-children",
        type=int,
        default=None,
        help="this many of the training subjects are children aged 4-11 too (default: 0)",
    )
    p.add_argument(
        "--poses",
        choices=("standard", "scanned"),
        default=None,
        help="pose families: standard (default) or scanned (also hands on hips or head, arms "
        "crossed, crouching, touching the toes, a raised knee, a twisted torso; use another "
        "--name)",
    )


def _add_benchmark_args(p: argparse.ArgumentParser, scan: ScanConfig) -> None:
    """The benchmarks of the test split: --partial, and --scan with its settings."""
    p.add_argument(
        "--partial",
        action="store_true",
        help="also write the partial benchmark in the SHREC'16 layout: <name>_null (each test "
        "subject in its first test pose), <name>_cuts and <name>_holes (its other test poses "
        "cut by planes / with holes, ground truth on the null shape), and the same for the "
        "training and validation subjects in their splits' poses (train.txt, val.txt); added "
        "beside a complete dataset without regenerating it",
    )
    p.add_argument(
        "--partial-train-copies",
        type=int,
        default=None,
        help="--partial: partial shapes per kind, subject and pose of the training and "
        f"validation splits (default: {PartialConfig().train_copies}; 0: the test split only)",
    )
    p.add_argument(
        "--scan",
        action="store_true",
        help="also write the scan-like benchmark of the test split: <name>_scan (its other test "
        "poses as point clouds with missing patches and noise, ground truth on the null shape), "
        "<name>_scan_ref (the clean meshes on the same pairs) and <name>_scan_null, and the "
        "same for the validation subjects in their poses (val.txt); added beside a complete "
        "dataset without regenerating it",
    )
    p.add_argument(
        "--scan-val-copies",
        type=int,
        default=None,
        help="--scan: scans per subject and pose of the validation split "
        f"(default: {scan.val_copies}; 0: the test split only)",
    )
    p.add_argument(
        "--scan-points",
        type=int,
        default=None,
        help="--scan: points on the whole body, before the patches (default: --vertices)",
    )
    p.add_argument(
        "--scan-noise",
        type=float,
        default=None,
        help="--scan: Gaussian noise, sigma as a fraction of the bounding-box diagonal "
        f"(default: {scan.noise})",
    )
    p.add_argument(
        "--scan-holes",
        type=int,
        nargs=2,
        metavar=("MIN", "MAX"),
        default=None,
        help=f"--scan: missing patches per scan (default: {scan.min_holes} {scan.max_holes}; "
        f"each {scan.min_hole_area:g}-{scan.max_hole_area:g} of the area; 0 0: none)",
    )


def _add_mesh_and_preview_args(p: argparse.ArgumentParser) -> None:
    """The resolution and variants, the preview image and the verbosity."""
    p.add_argument("--vertices", type=int, default=None, help="remeshing target (default: 5000)")
    p.add_argument("--no-variants", action="store_true", help="skip the re-discretized test sets")
    p.add_argument(
        "--preview",
        action="store_true",
        help="render a PNG grid of generated bodies (generates the dataset first if needed)",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="preview PNG (default <root>/<name>_preview.png)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar, warnings only")


def config_from_args(args: argparse.Namespace) -> HumansConfig:
    """The ``HumansConfig`` the arguments ask for."""
    overrides = {
        "seed": args.seed,
        "n_train_subjects": args.train_subjects,
        "n_test_subjects": args.test_subjects,
        "n_train_poses": args.train_poses,
        "n_test_poses": args.test_poses,
        "n_val_subjects": args.val_subjects,
        "n_val_poses": args.val_poses,
        "target_vertices": args.vertices,
        "children": args.children,
        "poses": args.poses,
        "train_children": args.train_children,
        "max_age": args.max_age,
        "name": args.name,
    }
    overrides = {k: v for k, v in overrides.items() if v is not None}
    if args.no_variants:
        overrides["variants"] = ()
    if args.partial_train_copies is not None and not args.partial:
        raise ConfigError("--partial-train-copies needs --partial")
    if args.partial:
        copies = args.partial_train_copies
        overrides["partial"] = (
            PartialConfig() if copies is None else PartialConfig(train_copies=copies)
        )
    scan = {
        "points": args.scan_points,
        "noise": args.scan_noise,
        "min_holes": None if args.scan_holes is None else args.scan_holes[0],
        "max_holes": None if args.scan_holes is None else args.scan_holes[1],
        "val_copies": args.scan_val_copies,
    }
    scan = {k: v for k, v in scan.items() if v is not None}
    if scan and not args.scan:
        raise ConfigError(f"--scan-* options ({', '.join(sorted(scan))}) need --scan")
    if args.scan:
        overrides["scan"] = ScanConfig(**scan)
    return small_config(**overrides) if args.small else HumansConfig(**overrides)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit status."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(
        level=logging.WARNING if args.quiet else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    config = config_from_args(args)
    with clean_shutdown():  # SIGINT / SIGTERM end the remeshing workers too
        folder = ensure_humans(args.root, config, n_workers=args.workers, progress=not args.quiet)
        print(folder)
        if args.preview:
            from rfmnet.data.humans.preview import preview_dataset

            out = args.out or args.root / f"{config.name.lower()}_preview.png"
            print(preview_dataset(folder, out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
