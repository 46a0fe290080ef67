"""Old commit against the working tree, measured side by side in one run (``make bench`` ratios).

Each round runs every measurement of :mod:`bench` twice, one right after the other: once with
``rfmnet`` imported from a checkout of ``--base`` (a detached ``git worktree`` in a temporary
folder, removed at the end) and once from this tree's ``src``. The worker code and the inputs
(features, the preprocessed pair of the ``step`` op) are the same for both, so the ratio
``new / base`` shows what the code change did; its round-by-round values show the noise. A
commit whose API this worker no longer speaks (before the issue-16 redesign, e.g. 4641e3c: no
``Spectrum``) is measured with its own ``benchmarks/bench.py`` worker (``--base-worker own``):
the same operation and inputs, called the way that commit calls them. A benchmark, not a test:
it asserts nothing.

Usage::

    python benchmarks/compare.py --base cab17b0                       # sinkhorn + step, V=5K
    python benchmarks/compare.py --base HEAD~3 --ops sinkhorn chain --sizes 2000 5000 --rounds 5
    python benchmarks/compare.py --base 4641e3c --base-worker own     # before the redesign
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import bench

REPO = Path(__file__).resolve().parents[1]


def checkout(rev: str, where: Path) -> Path:
    """A detached worktree of ``rev`` at ``where``; returns its ``src`` folder."""
    subprocess.run(
        ["git", "-C", str(REPO), "worktree", "add", "--detach", str(where), rev],
        check=True,
        capture_output=True,
    )
    return where / "src"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--base", required=True, help="the old commit (any git revision)")
    ap.add_argument("--ops", nargs="+", choices=("sinkhorn", "chain", "step"),
                    default=["sinkhorn", "step"])  # fmt: skip
    ap.add_argument("--sizes", type=int, nargs="+", default=[5000])
    ap.add_argument("--modes", nargs="+", default=["dense"], help="fmap modes (and floor)")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--threads", type=int, default=os.cpu_count())
    ap.add_argument(
        "--base-worker",
        choices=("this", "own"),
        default="this",
        help="the base side's worker: this bench.py, or the base commit's own",
    )
    args = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="rfmnet-compare-"))
    print(f"# {args.base} vs the working tree, {args.threads} threads, "
          f"load {os.getloadavg()[0]:.1f}", flush=True)  # fmt: skip
    try:
        sources = {"base": str(checkout(args.base, tmp / "base")), "new": str(REPO / "src")}
        scripts = {"base": None, "new": None}
        if args.base_worker == "own":
            scripts["base"] = str(tmp / "base" / "benchmarks" / "bench.py")
        rows = []
        for op in args.ops:
            for n in args.sizes:
                data = None
                if op == "step":
                    data = str(tmp / f"pair{n}.pt")
                    bench.preprocess_pair(n, Path(data))
                for mode in [m for m in args.modes if m in bench.OP_MODES[op]]:
                    times: dict[str, list[float]] = {"base": [], "new": []}
                    for _ in range(args.rounds):
                        for which, src in sources.items():
                            spec = {"op": op, "mode": mode, "n": n, "threads": args.threads,
                                    "data": data, "flush": True, "device": "cpu",
                                    "precision": "highest"}  # fmt: skip
                            res = bench.run_worker(
                                spec, timeout=3600, src=src, script=scripts[which]
                            )
                            if "error" in res:
                                raise SystemExit(f"{op} V={n} {mode} ({which}): {res['error']}")
                            times[which].append(res["time"])
                    ratios = [b / a for a, b in zip(times["base"], times["new"], strict=True)]
                    rows.append((op, n, mode, times, ratios))
                    print(f"# {op} V={n} {mode}: base {times['base']}, new {times['new']}",
                          flush=True)  # fmt: skip
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(tmp / "base")],
                       capture_output=True, check=False)  # fmt: skip
    print(f"\n{'op':9} {'V':>6} {'mode':7} {'base [s]':>9} {'new [s]':>9} {'new/base':>9}  rounds")
    for op, n, mode, times, ratios in rows:
        base, new = statistics.median(times["base"]), statistics.median(times["new"])
        each = ", ".join(f"{r:.2f}" for r in ratios)
        print(f"{op:9} {n:>6} {mode:7} {base:>9.2f} {new:>9.2f} {statistics.median(ratios):>9.2f}"
              f"  {each}")  # fmt: skip
    print(f"# load average at the end: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
