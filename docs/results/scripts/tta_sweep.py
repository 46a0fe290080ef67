"""Choose the settings of ``refine=tta`` on a validation split: the error along the adaptation.

    python docs/results/scripts/tta_sweep.py --data humans_kids --groups adult-child \\
        --pairs 4 --steps 30 --at 0 5 10 20 30 --setting lr=1e-3 --setting lr=3e-3
    python docs/results/scripts/tta_sweep.py --data humans_kids --scope set --steps 40 \\
        --at 0 20 40 --setting lr=1e-3

The shipped model (``ckpt_path=pretrained``, area marginals unless ``--marginals``) on the
validation split of a data config (its ``val.txt``; never the test split). For each setting
(``lr=...``, ``params=GLOB|GLOB``, ``sigma=...``: the Sinkhorn temperature while adapting, the
checkpoint's for the scored maps, and any ``tta.loss`` weight such as ``w_orth=1``),
``scope=pair`` adapts a fresh copy on each chosen pair (both directions in turn, as ``eval.py
refine=tta`` does) and scores the copy's map of that pair after each step count in ``--at``;
``scope=set`` adapts one copy on all the validation pairs and scores the chosen pairs after each
step count. Prints one
row per (setting, pair) and the mean per step count; ``--out`` also writes them as JSON.
``--groups`` keeps the pairs of one age group (``adult-child``: an adult and a child in either
order, from the manifest's ``morphological_age``; children are under 18).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from hydra import compose, initialize_config_dir

from rfmnet.cli.builders import build_datamodule
from rfmnet.evaluation import data_for_model
from rfmnet.lit.adapt import TTAConfig, adapt
from rfmnet.lit.predict import load_model, model_tensors, set_marginals
from rfmnet.metrics.evaluate import evaluate_pairs, evaluation_pairs
from rfmnet.pretrained import resolve_checkpoint
from rfmnet.report.families import age_classes

REPO = Path(__file__).resolve().parents[3]


def parse_setting(text: str) -> dict:
    """``"lr=1e-3,w_orth=1"`` -> ``{"lr": 1e-3, "loss": {"w_orth": 1.0}}``; ``params=A|B``
    -> ``{"params": ["A", "B"]}``."""
    out: dict = {}
    for item in filter(None, text.split(",")):
        key, value = item.split("=")
        if key == "lr":
            out["lr"] = float(value)
        elif key == "params":  # glob patterns separated by '|'
            out["params"] = value.split("|")
        elif key == "sigma":  # not a TTAConfig field: the sweep sets it on the adapting copy
            out["sigma"] = float(value)
        else:
            out.setdefault("loss", {})[key] = float(value)
    return out


def age_group(ages: dict, a: str, b: str) -> str:
    """``adult-child`` (either order), ``adult-adult`` or ``child-child``, from
    :func:`rfmnet.report.families.age_classes`."""
    return "-".join(sorted(ages[n.split("_")[0]] for n in (a, b)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default="humans_kids")
    ap.add_argument("--data-root", default=str(REPO / "data"))
    ap.add_argument("--ckpt", default="pretrained")
    ap.add_argument("--marginals", default="area")
    ap.add_argument("--scope", default="pair", choices=("pair", "set"))
    ap.add_argument("--groups", default=None, help="adult-child | adult-adult | child-child")
    ap.add_argument("--pairs", type=int, default=None, help="score this many (seeded) pairs")
    ap.add_argument("--steps", type=int, default=30)
    ap.add_argument("--at", type=int, nargs="+", default=[0, 5, 10, 20, 30])
    ap.add_argument("--setting", action="append", default=None)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    model = load_model(resolve_checkpoint(args.ckpt))
    set_marginals(model, args.marginals)
    with initialize_config_dir(str(REPO / "conf"), version_base=None):
        cfg = compose(
            "eval", [f"data={args.data}", f"data.root={args.data_root}", "data.progress=false"]
        )
    cfg.data.test_split = f"list:{Path(args.data_root) / cfg.data.name / 'val.txt'}"
    dm = build_datamodule(data_for_model(cfg.data, model))
    dm.setup("test")
    set_x, set_y, pairs = evaluation_pairs(dm)
    ages = age_classes(Path(args.data_root) / dm.test_name / "manifest.json")
    scored = [
        (i, j)
        for i, j in pairs
        if args.groups is None or age_group(ages, set_x.names[i], set_y.names[j]) == args.groups
    ]
    if args.pairs is not None and args.pairs < len(scored):
        pick = np.random.default_rng(args.seed).choice(len(scored), args.pairs, replace=False)
        scored = [scored[k] for k in sorted(pick)]
    tensors = {}

    def t(shape_set, i):
        key = (id(shape_set), i)
        if key not in tensors:
            tensors[key] = model_tensors(model, shape_set[i], dm.k)
        return tensors[key]

    sigma = model.fmap.sigma  # the checkpoint's: every scored map uses it

    def error(net, i, j) -> float:
        net.eval()
        adapting, net.fmap.sigma = net.fmap.sigma, sigma

        def predict(a, b):
            return net.predict_p2p({"x": t(set_x, a), "y": t(set_y, b), "index": (a, b)}, None)

        acc = evaluate_pairs(set_x, set_y, [(i, j)], predict, progress=False)
        net.fmap.sigma = adapting
        return 100 * float(acc.pair_means()[0])  # the units of eval.py

    rows = []
    for text in args.setting or ["lr=1e-3"]:
        setting = parse_setting(text)
        model.fmap.sigma = setting.pop("sigma", sigma)  # the copies adapt with it
        tta = TTAConfig(steps=args.steps, scope=args.scope, **setting)
        targets = scored if args.scope == "pair" else [None]
        for pair in targets:
            curves: dict = {}
            adapt_pairs = (
                [(t(set_x, pair[0]), t(set_y, pair[1])), (t(set_y, pair[1]), t(set_x, pair[0]))]
                if pair is not None
                else [(t(set_x, i), t(set_y, j)) for i, j in pairs]
            )
            chosen = [pair] if pair is not None else scored

            def score(n, net, chosen=chosen, curves=curves):
                if n in args.at:
                    curves[n] = [error(net, i, j) for i, j in chosen]

            score(0, model)
            start = time.perf_counter()
            result = adapt(model, adapt_pairs, tta, on_step=score)
            for k, (i, j) in enumerate(chosen):
                row = {
                    "setting": text,
                    "scope": args.scope,
                    "pair": f"{set_x.names[i]}->{set_y.names[j]}",
                    "errors": {n: curves[n][k] for n in sorted(curves)},
                    "loss_first": result.losses[0],
                    "loss_last": result.losses[-1],
                    "seconds": round(time.perf_counter() - start, 1),
                }
                rows.append(row)
                errs = " ".join(f"{n}:{e:.2f}" for n, e in row["errors"].items())
                print(f"{text} {args.scope} {row['pair']}: {errs} ({row['seconds']} s)", flush=True)
        model.fmap.sigma = sigma
        mine = [r for r in rows if r["setting"] == text]
        means = {n: np.mean([r["errors"][n] for r in mine]) for n in mine[0]["errors"]}
        print(f"MEAN {text} {args.scope} over {len(mine)} pairs: "
              + " ".join(f"{n}:{e:.3f}" for n, e in means.items()), flush=True)  # fmt: skip
        if args.out is not None:  # after every setting: a stopped sweep keeps what it measured
            args.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
