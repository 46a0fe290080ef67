"""Does Eq. 7 prefer the ground truth? Its value at the true map against the model's own map.

    python docs/results/scripts/eq7_truth.py --data humans_kids --split val --groups adult-child
    python docs/results/scripts/eq7_truth.py --data humans --split val --pairs 24

Test-time adaptation (``refine=tta``) lowers the unsupervised loss of Eq. 7,
``mean ||Phi_M - P Phi_N C_w^T||^2``, on the test pair. It can only make the map more accurate
if the loss is lower at the true map than at the model's map. This script measures both, the
same way, for hard (pointwise) maps ``T`` on the ground-truth rows ``r`` of a pair (each source
vertex once):

- ``C_T`` by area-weighted least squares on the rows ``(cx[r], T(cx[r]))``
  (:func:`rfmnet.losses.supervised.gt_fmap`: ``Phi_M^T A_M Pi Phi_N`` when the rows cover M),
  filtered by the model's Meyer bank (Eq. 6);
- the residual ``Phi_M[cx[r]] - Phi_N[T(cx[r])] C_T,w^T`` of Eq. 7, its mean square.

``T`` is the truth (``cy``) or the model's pointwise map (``eval.py``'s map, no refinement). The
model's soft-map loss (what the adaptation sees), the same loss of its hard map on every vertex
(``model_all``: Eq. 4 and Eq. 7 with a one-hot ``P``) and its geodesic error are printed beside
them.
A pair where ``truth > model`` is one whose minimum of Eq. 7 is not the truth: adapting on it
pulls the map away from the truth, whatever the optimizer.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from rfmnet.fmap.refine import refine_map
from rfmnet.fmap.wavelet import wavelet_filter
from rfmnet.losses.supervised import gt_fmap

REPO = Path(__file__).resolve().parents[3]


def hard_map_loss(spec_x, spec_y, rows_x, rows_y, n_scales: int = 5, scaling: bool = True) -> float:
    """Eq. 7 of the hard map ``rows_x[r] -> rows_y[r]`` over those rows (mean square of the
    residual), its functional map fitted on the same rows and wavelet-filtered (Eq. 6).

    Args:
        spec_x: the source's :class:`~rfmnet.fmap.spectrum.Spectrum` (``k_M`` eigenpairs).
        spec_y: the target's (``k_N``).
        rows_x: ``[R]`` long, source vertices.
        rows_y: ``[R]`` long, the target vertex of each.
        n_scales: ``L`` of the Meyer bank.
        scaling: include its scaling function.
    """
    rows_x, rows_y, C_w = _filtered_fmap(spec_x, spec_y, rows_x, rows_y, n_scales, scaling)
    residual = spec_x.evecs[rows_x] - spec_y.evecs[rows_y] @ C_w.T
    return float(residual.square().mean())


def truth_as_the_model_maps(
    spec_x, spec_y, rows_x, rows_y, n_scales: int = 5, scaling: bool = True
) -> np.ndarray:
    """``p2p [m]``: the pointwise map that the model's own conversion (nearest neighbour in the
    spectral embedding, ``eval.py``'s ``refine=null``) makes of the functional map of the rows
    ``rows_x[r] -> rows_y[r]`` (fitted and filtered as in :func:`hard_map_loss`): for the
    ground-truth rows, the truth as a map of the model's kind, without their nearest-vertex
    rounding."""
    C_w = _filtered_fmap(spec_x, spec_y, rows_x, rows_y, n_scales, scaling)[2]
    return refine_map(C_w, spec_x, spec_y, None).numpy()


def _filtered_fmap(spec_x, spec_y, rows_x, rows_y, n_scales: int, scaling: bool) -> tuple:
    """``(rows_x, rows_y, C_w)``: the rows as long tensors and the wavelet-filtered functional
    map fitted on them (:func:`rfmnet.losses.supervised.gt_fmap`, area-weighted)."""
    rows_x = torch.as_tensor(np.asarray(rows_x), dtype=torch.long)
    rows_y = torch.as_tensor(np.asarray(rows_y), dtype=torch.long)
    C = gt_fmap(rows_x, rows_y, spec_x, spec_y)
    return rows_x, rows_y, wavelet_filter(C, spec_x.evals, spec_y.evals, n_scales, scaling)


def ground_truth_rows(cx: np.ndarray, cy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The usable ground-truth rows with each source vertex once (its first row): a ``.vts``
    that indexes a finer template repeats the vertices of its dense parts (hands, face), which
    would otherwise weigh several times in the mean."""
    ok = (cx >= 0) & (cy >= 0)
    cx, cy = cx[ok], cy[ok]
    _, first = np.unique(cx, return_index=True)
    return cx[first], cy[first]


def main() -> None:
    from hydra import compose, initialize_config_dir

    from rfmnet.cli.builders import build_datamodule
    from rfmnet.evaluation import data_for_model
    from rfmnet.lit.predict import load_model, model_tensors, set_marginals
    from rfmnet.metrics.evaluate import evaluate_pairs, evaluation_pairs
    from rfmnet.pretrained import resolve_checkpoint
    from rfmnet.report.families import age_classes

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default="humans_kids")
    ap.add_argument("--data-root", default=str(REPO / "data"))
    ap.add_argument("--split", default="val", choices=("val", "test"))
    ap.add_argument("--ckpt", default="pretrained")
    ap.add_argument("--marginals", default="area")
    ap.add_argument("--groups", default=None, help="adult-child | adult-adult | child-child")
    ap.add_argument("--pairs", type=int, default=None, help="this many (seeded) pairs")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    model = load_model(resolve_checkpoint(args.ckpt)).eval()
    set_marginals(model, args.marginals)
    with initialize_config_dir(str(REPO / "conf"), version_base=None):
        cfg = compose(
            "eval", [f"data={args.data}", f"data.root={args.data_root}", "data.progress=false"]
        )
    if args.split == "val":
        cfg.data.test_split = f"list:{Path(args.data_root) / cfg.data.name / 'val.txt'}"
    dm = build_datamodule(data_for_model(cfg.data, model))
    dm.setup("test")
    set_x, set_y, pairs = evaluation_pairs(dm)
    manifest = Path(args.data_root) / dm.test_name / "manifest.json"
    ages = age_classes(manifest) if manifest.is_file() else {}

    def group(a: str, b: str) -> str:
        return "-".join(sorted(ages.get(name.split("_")[0], "adult") for name in (a, b)))

    chosen = [
        (i, j)
        for i, j in pairs
        if args.groups is None or group(set_x.names[i], set_y.names[j]) == args.groups
    ]
    if args.pairs is not None and args.pairs < len(chosen):
        pick = np.random.default_rng(args.seed).choice(len(chosen), args.pairs, replace=False)
        chosen = [chosen[k] for k in sorted(pick)]
    fmap = model.fmap
    n_scales, scaling = getattr(fmap, "n_scales", 5), getattr(fmap, "include_scaling", True)
    rows = []
    for i, j in chosen:
        tx, ty = model_tensors(model, set_x[i]), model_tensors(model, set_y[j])
        batch = {"x": tx, "y": ty, "index": (i, j)}
        with torch.no_grad():
            out, fx, fy, sx, sy = model(batch)
            soft, _ = model.compute_loss(batch, out, fx, fy, sx, sy)
            T = model.predict_p2p(batch, None)
        cx, cy = ground_truth_rows(*set_x.pair_corres(i, set_y, j))
        acc = evaluate_pairs(set_x, set_y, [(i, j)], lambda a, b, T=T: T, progress=False)
        T_gt = truth_as_the_model_maps(sx, sy, cx, cy, n_scales, scaling)
        acc_gt = evaluate_pairs(set_x, set_y, [(i, j)], lambda a, b, T=T_gt: T, progress=False)
        row = {
            "pair": f"{set_x.names[i]}->{set_y.names[j]}",
            "group": group(set_x.names[i], set_y.names[j]),
            "error": round(100 * float(acc.pair_means()[0]), 3),
            "soft": float(soft),
            "model_all": hard_map_loss(sx, sy, np.arange(len(T)), T, n_scales, scaling),
            "model": hard_map_loss(sx, sy, cx, np.asarray(T)[cx], n_scales, scaling),
            "truth": hard_map_loss(sx, sy, cx, cy, n_scales, scaling),
            "truth_nn_error": round(100 * float(acc_gt.pair_means()[0]), 3),
            "truth_nn": hard_map_loss(sx, sy, cx, T_gt[cx], n_scales, scaling),
        }
        rows.append(row)
        print(
            f"{row['pair']} ({row['group']}): error {row['error']:.2f}, Eq. 7 soft "
            f"{row['soft']:.4f}, hard model {row['model_all']:.4f} (all vertices), on the rows: "
            f"model {row['model']:.4f}, truth {row['truth']:.4f}, truth as the model maps "
            f"{row['truth_nn']:.4f} (error {row['truth_nn_error']:.2f})",
            flush=True,
        )
    for name in sorted({r["group"] for r in rows}) + ["all"]:
        mine = [r for r in rows if name in ("all", r["group"])]
        worse = sum(r["truth"] > r["model"] for r in mine)
        ratio = np.mean([r["truth"] / r["model"] for r in mine])
        worse_nn = sum(r["truth_nn"] > r["model"] for r in mine)
        print(
            f"MEAN {name} ({len(mine)} pairs): error {np.mean([r['error'] for r in mine]):.2f}, "
            f"soft {np.mean([r['soft'] for r in mine]):.4f}, hard model (all vertices) "
            f"{np.mean([r['model_all'] for r in mine]):.4f}; on the rows: hard model "
            f"{np.mean([r['model'] for r in mine]):.4f}, truth "
            f"{np.mean([r['truth'] for r in mine]):.4f} (truth / model {ratio:.3f}; truth "
            f"higher on {worse} of {len(mine)}); truth as the model maps "
            f"{np.mean([r['truth_nn'] for r in mine]):.4f}, error "
            f"{np.mean([r['truth_nn_error'] for r in mine]):.2f}, higher on {worse_nn}",
            flush=True,
        )
    if args.out is not None:
        args.out.write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
