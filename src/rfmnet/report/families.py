"""Errors of the embedded humans per pose family: several evaluations of the same pairs side by
side (e.g. meshes against point clouds of the same bodies).

    python -m rfmnet.report.families iso=outputs/eval/HUMANS/T1 cloud=outputs/eval/HUMANS_cloud/T2

Each ``LABEL=PATH`` names an ``eval.py`` run folder (or its ``pairs.csv``). The pose family of a
shape ``sNN_pMM`` is pose ``pMM``'s in the generator's manifest (``--manifest``, default
``data/HUMANS/manifest.json``). A row holds the pairs with at least one shape of that family (a
pair of two families counts in both), over the pairs that every evaluation has; a cell is mean /
median / pairs above ``--fail`` (10 by default, a failed map).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from rfmnet.errors import ConfigError


def pose_families(manifest: str | Path) -> dict[str, str]:
    """``{pose id: family}`` from a humans manifest (``poses[*].id`` / ``.family``)."""
    data = json.loads(Path(manifest).read_text())
    return {p["id"]: p["family"] for p in data["poses"]}


def read_pair_errors(path: str | Path) -> dict[tuple[str, str], float]:
    """``{(source, target): error x 100}`` of an eval run folder or its ``pairs.csv``."""
    path = Path(path)
    if path.is_dir():
        path = path / "pairs.csv"
    if not path.is_file():
        raise ConfigError(f"{path}: no pairs.csv (an eval.py run folder or its pairs.csv)")
    with path.open() as fh:
        return {tuple(r["pair"].split("-", 1)): float(r["geo_err"]) for r in csv.DictReader(fh)}


def family_table(
    evals: dict[str, dict[tuple[str, str], float]], families: dict[str, str], fail: float = 10.0
) -> str:
    """Markdown table (see the module docstring)."""
    common = sorted(set.intersection(*(set(e) for e in evals.values())))
    if not common:
        raise ConfigError("the evaluations have no pair in common")

    def family(shape: str) -> str:
        pose = shape.split("_")[1] if "_" in shape else shape
        if pose not in families:
            raise ConfigError(f"shape {shape!r}: pose {pose!r} is not in the manifest")
        return families[pose]

    fams = sorted({family(s) for pair in common for s in pair})
    head = " | ".join(f"{label}: mean / median / > {fail:g}" for label in evals)
    lines = [f"| pairs with a shape of this pose family | pairs | {head} |"]
    lines.append("|---|---|" + "---|" * len(evals))
    for fam in [*fams, None]:
        rows = [p for p in common if fam is None or fam in (family(p[0]), family(p[1]))]
        cells = []
        for e in evals.values():
            err = np.array([e[p] for p in rows])
            cells.append(f"{err.mean():.2f} / {np.median(err):.2f} / {int((err > fail).sum())}")
        name = "**all**" if fam is None else fam
        lines.append(f"| {name} | {len(rows)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rfmnet.report.families", description=__doc__)
    parser.add_argument("evals", nargs="+", metavar="LABEL=PATH")
    parser.add_argument("--manifest", default="data/HUMANS/manifest.json")
    parser.add_argument("--fail", type=float, default=10.0)
    args = parser.parse_args(argv)
    try:
        evals = {}
        for item in args.evals:
            label, sep, path = item.partition("=")
            if not sep:
                raise ConfigError(f"{item!r}: expected LABEL=PATH")
            evals[label] = read_pair_errors(path)
        print(family_table(evals, pose_families(args.manifest), args.fail))
    except (ConfigError, OSError, KeyError, json.JSONDecodeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
