"""Where a map goes wrong on a pair: the rows that miss, which of them land on the mirrored side,
at what height, and whether the learned features alone (no Sinkhorn, no functional map) already
miss there.

For each pair ``SRC->TGT`` of a dataset with ``corres_sym/`` (FAUST_r, SCAPE_r), with a trained
model: the model's map and the nearest-learned-feature map are scored (mean geodesic error x100,
sqrt area, the unit of ``eval.py``); a row *misses* when its error is above ``--miss`` (x100);
the share of rows nearer the mirrored ground truth than the true one is printed beside it, and
the share of missing rows in each tenth of the source's height (along ``--up``).

    python docs/results/scripts/part_flips.py CKPT DIR SCAPE_r mesh063-\\>mesh052 mesh052-\\>mesh057
"""

from __future__ import annotations

import argparse

import numpy as np


def height_profile(verts: np.ndarray, missed: np.ndarray, axis: int, bins: int = 10) -> np.ndarray:
    """``[bins]`` share of the missing rows in each slice of the source's height (bottom to
    top); ``verts [R, 3]`` are the rows' source points, ``missed [R]`` booleans. An empty slice
    gives 0."""
    h = verts[:, axis]
    span = float(np.ptp(h)) or 1.0
    slot = np.minimum(((h - h.min()) / span * bins).astype(int), bins - 1)
    out = np.zeros(bins)
    for b in range(bins):
        inside = slot == b
        out[b] = missed[inside].mean() if inside.any() else 0.0
    return out


def main(argv: list[str] | None = None) -> None:
    import torch

    from rfmnet.data.shapeset import ShapeSet
    from rfmnet.fmap.p2p import nearest_neighbors
    from rfmnet.geometry.preprocess import PreprocessConfig
    from rfmnet.lit.predict import load_model, shape_inputs
    from rfmnet.metrics.geodesic_error import pair_geodesic_errors

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("ckpt", help="a checkpoint of train.py")
    p.add_argument("root", help="the data root (data.root)")
    p.add_argument("name", help="the dataset folder, e.g. SCAPE_r")
    p.add_argument("pairs", nargs="+", help="SRC->TGT shape names")
    p.add_argument("--miss", type=float, default=15.0, help="a row misses above this (x100)")
    p.add_argument("--up", type=int, default=1, help="the up axis of the shapes (SCAPE_r: 1)")
    p.add_argument("--threads", type=int, default=1)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)

    model = load_model(args.ckpt)
    pairs = [tuple(pair.split("->")) for pair in args.pairs]
    names = sorted({n for pair in pairs for n in pair})
    shapes = ShapeSet(
        args.root,
        args.name,
        split=names,
        preprocess=PreprocessConfig(k=model.k),
        n_workers=1,
        progress=False,
    )
    inputs = {n: shape_inputs(model, shapes[i]) for i, n in enumerate(shapes.names)}
    for src, tgt in pairs:
        i, j = shapes.names.index(src), shapes.names.index(tgt)
        cx, cy = shapes.pair_corres(i, shapes, j)
        cy_sym = shapes.pair_corres_sym(i, shapes, j)
        oracle = shapes.oracle(j)
        p2p = model.predict_p2p({"x": inputs[src], "y": inputs[tgt], "index": (i, j)})
        feat = nearest_neighbors(inputs[src]["learned"], inputs[tgt]["learned"]).numpy()
        err = pair_geodesic_errors(p2p, cx, cy, oracle) * 100
        line = f"{src}->{tgt}: model {err.mean():.1f}, features alone "
        line += f"{(pair_geodesic_errors(feat, cx, cy, oracle) * 100).mean():.1f}"
        missed = err > args.miss
        line += f", rows missing {missed.mean():.0%}"
        if cy_sym is not None:
            sym = pair_geodesic_errors(p2p, cx, cy_sym, oracle) * 100
            line += f", nearer the mirrored truth {(sym < err).mean():.0%}"
        profile = height_profile(shapes[i].verts[cx], missed, args.up)
        print(line)
        print("  missing by height (bottom to top):", " ".join(f"{v:.2f}" for v in profile))


if __name__ == "__main__":
    main()
