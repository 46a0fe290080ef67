"""Errors of the embedded humans per pose family: several evaluations of the same pairs side by
side (e.g. meshes against point clouds of the same bodies).

    python -m rfmnet.report.families iso=outputs/eval/HUMANS/T1 cloud=outputs/eval/HUMANS_cloud/T2

Each ``LABEL=PATH`` names an ``eval.py`` run folder (or its ``pairs.csv``). The pose family of a
shape ``sNN_pMM`` is pose ``pMM``'s in the generator's manifest (``--manifest``, default
``data/HUMANS/manifest.json``). A row holds the pairs with at least one shape of that family (a
pair of two families counts in both), over the pairs that every evaluation has; a cell is mean /
median / pairs above ``--fail`` (10 by default, a failed map).

``--by age`` groups the pairs by their subjects' age classes instead (``adult-adult``,
``adult-child``, ``child-child``; a child is a subject of morphological age under 18 in the
manifest), for the non-isometric benchmark (``data=humans_kids``):

    python -m rfmnet.report.families --by age --manifest data/HUMANS_kids/manifest.json \
        plain=outputs/eval/HUMANS_kids/T1 tta=outputs/eval/HUMANS_kids/T2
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


def age_classes(manifest: str | Path) -> dict[str, str]:
    """``{subject id: "adult" | "child"}`` from a humans manifest (``subjects[*]``)."""
    data = json.loads(Path(manifest).read_text())
    return {
        s["id"]: "child" if float(s["morphological_age"]) < 18 else "adult"
        for s in data["subjects"]
    }


def read_pair_errors(path: str | Path) -> dict[tuple[str, str], float]:
    """``{(source, target): error x 100}`` of an eval run folder or its ``pairs.csv``."""
    path = Path(path)
    if path.is_dir():
        path = path / "pairs.csv"
    if not path.is_file():
        raise ConfigError(f"{path}: no pairs.csv (an eval.py run folder or its pairs.csv)")
    with path.open() as fh:
        rows = list(csv.DictReader(fh))
    pairs = {}
    for r in rows:  # "source->target", as rfmnet.metrics writes it
        source, sep, target = r["pair"].partition("->")
        if not sep:
            raise ConfigError(f"{path}: pair {r['pair']!r} is not 'source->target'")
        pairs[(source, target)] = float(r["geo_err"])
    return pairs


def family_table(
    evals: dict[str, dict[tuple[str, str], float]], families: dict[str, str], fail: float = 10.0
) -> str:
    """Markdown table per pose family (see the module docstring)."""

    def family(shape: str) -> str:
        pose = shape.split("_")[1] if "_" in shape else shape
        if pose not in families:
            raise ConfigError(f"shape {shape!r}: pose {pose!r} is not in the manifest")
        return families[pose]

    def groups(pair: tuple[str, str]) -> set[str]:
        return {family(pair[0]), family(pair[1])}

    return group_table(evals, groups, "pairs with a shape of this pose family", fail)


def age_table(
    evals: dict[str, dict[tuple[str, str], float]], ages: dict[str, str], fail: float = 10.0
) -> str:
    """Markdown table per pair of age classes (``--by age``)."""

    def age(shape: str) -> str:
        subject = shape.split("_")[0]
        if subject not in ages:
            raise ConfigError(f"shape {shape!r}: subject {subject!r} is not in the manifest")
        return ages[subject]

    def groups(pair: tuple[str, str]) -> set[str]:
        return {"-".join(sorted((age(pair[0]), age(pair[1]))))}

    return group_table(evals, groups, "pairs of these subjects", fail)


def group_table(evals: dict, groups, title: str, fail: float = 10.0) -> str:
    """Markdown table: a row per group (``groups(pair)``: the groups a pair counts in) and one for
    all, over the pairs every evaluation has; a cell is mean / median / pairs above ``fail``."""
    common = sorted(set.intersection(*(set(e) for e in evals.values())))
    if not common:
        raise ConfigError("the evaluations have no pair in common")
    names = sorted({g for pair in common for g in groups(pair)})
    head = " | ".join(f"{label}: mean / median / > {fail:g}" for label in evals)
    lines = [f"| {title} | pairs | {head} |"]
    lines.append("|---|---|" + "---|" * len(evals))
    for name in [*names, None]:
        rows = [p for p in common if name is None or name in groups(p)]
        cells = []
        for e in evals.values():
            err = np.array([e[p] for p in rows])
            cells.append(f"{err.mean():.2f} / {np.median(err):.2f} / {int((err > fail).sum())}")
        lines.append(
            f"| {'**all**' if name is None else name} | {len(rows)} | " + " | ".join(cells) + " |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m rfmnet.report.families", description=__doc__)
    parser.add_argument("evals", nargs="+", metavar="LABEL=PATH")
    parser.add_argument("--manifest", default="data/HUMANS/manifest.json")
    parser.add_argument("--fail", type=float, default=10.0)
    parser.add_argument("--by", choices=("family", "age"), default="family")
    args = parser.parse_args(argv)
    try:
        evals = {}
        for item in args.evals:
            label, sep, path = item.partition("=")
            if not sep:
                raise ConfigError(f"{item!r}: expected LABEL=PATH")
            evals[label] = read_pair_errors(path)
        if args.by == "age":
            print(age_table(evals, age_classes(args.manifest), args.fail))
        else:
            print(family_table(evals, pose_families(args.manifest), args.fail))
    except (ConfigError, OSError, KeyError, json.JSONDecodeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
