"""Evaluating a trained model (an ``RFMNetModule``) on the test pairs of a data module.

The model-aware layer over :func:`rfmnet.metrics.evaluate.evaluate_with` (which runs any
predictor and writes the result files): the model's predictor, with or without test-time
adaptation (:func:`evaluate_model`), and the data config a checkpoint's network needs
(:func:`data_for_model`). Used by ``eval.py`` (:mod:`rfmnet.cli.evaluate`), the test after
training (:mod:`rfmnet.cli.train`), ``match.py`` (:mod:`rfmnet.matching`) and the evaluation of
finished runs on other test sets (:mod:`rfmnet.report.crosseval`); building the data module from
a data config is :func:`rfmnet.cli.builders.evaluate_model_on_data`.

Example::

    from rfmnet.cli.builders import build_datamodule
    from rfmnet.lit.predict import load_model

    model = load_model("outputs/.../last.ckpt")
    dm = build_datamodule(data_for_model(data_cfg, model))
    dm.setup("test")
    summary = evaluate_model(model, dm, Path("eval_out"))
"""

from __future__ import annotations

import dataclasses
import logging
from pathlib import Path

import numpy as np
from omegaconf import DictConfig, open_dict

from rfmnet.data.combined import training_name
from rfmnet.errors import ConfigError
from rfmnet.metrics import write_pair_csv
from rfmnet.metrics.evaluate import evaluate_with, evaluation_pairs

log = logging.getLogger(__name__)

__all__ = [
    "data_for_model",
    "evaluate_model",
    "model_mesh_normals",
]


def evaluate_model(
    model,
    dm,
    out_dir: Path,
    method: str = "rfmnet",
    norm: str = "sqrt_area",
    progress: bool = True,
    save_maps: bool = False,
    n_color_pairs: int = 3,
    rows: int | None = None,
    rows_seed: int = 0,
    tta=None,
    orient: dict | None = None,
) -> dict:
    """Evaluate a trained ``RFMNetModule`` on ``dm``'s test pairs (see :func:`evaluate_with`).

    Args:
        tta: a :class:`~rfmnet.lit.adapt.TTAConfig`: adapt the model at test time first
            (``refine=tta``; the per-step losses go to ``tta_losses.csv``, the settings and the
            adaptation time per pair to the summary); ``None``: predict with the model as is.
        orient: ``{"axis", "angles", "frame"}``: turn each source by the best of ``angles``
            turns about ``axis`` first, then (``frame``) both shapes by the best of them
            (``orient=search``, :mod:`rfmnet.lit.orient`; the chosen angles go to the summary);
            not with ``tta``.
        Others: see :func:`evaluate_with`.
    """
    from rfmnet.lit.predict import checkpoint_predictor, orient_predictor, tta_predictor

    set_x, set_y, pairs = evaluation_pairs(dm)
    own = {  # the Sinkhorn's marginals, if any, and the data the model was trained on
        "marginals": getattr(model.fmap, "marginals", None),
        "train_dataset": model_train_dataset(model),
    }
    if orient is not None:
        if tta is not None:
            raise ConfigError("orient=search and refine=tta together: not in eval.py; pick one")
        predict = orient_predictor(model, dm, set_x, set_y, orient)

        def extra() -> dict:
            chosen = {"chosen": _counts([r["angle"] for r in predict.records])}
            if orient.get("frame", True):
                chosen["chosen_frame"] = _counts([r["frame"] for r in predict.records])
            return {**own, "orient": {**orient, **chosen}}
    elif tta is None:
        predict = checkpoint_predictor(None, dm, set_x, set_y, model=model)

        def extra() -> dict:
            return own
    else:
        predict = tta_predictor(model, dm, set_x, set_y, pairs, tta)

        def extra() -> dict:
            return {**own, **_tta_summary(predict.records, tta, out_dir, len(pairs))}

    return evaluate_with(
        predict,
        dm,
        out_dir,
        method,
        norm,
        progress,
        save_maps,
        n_color_pairs,
        rows,
        rows_seed,
        extra=extra,
    )


def _counts(angles: list[float]) -> dict[str, int]:
    """``{"angle": how many pairs chose it}`` of the orientation search."""
    values, counts = np.unique(angles, return_counts=True)
    return {f"{a:g}": int(c) for a, c in zip(values, counts, strict=True)}


def _tta_summary(records: list[dict], tta, out_dir: Path, n_pairs: int) -> dict:
    """Write ``tta_losses.csv`` (one row per adaptation step) and return the summary's
    ``tta_*`` entries: the settings, the adaptation time (per pair) and the mean first and last
    step losses."""
    rows = [
        {"adaptation": r["label"], "step": s, "loss": loss}
        for r in records
        for s, loss in enumerate(r["losses"])
    ]
    write_pair_csv(out_dir / "tta_losses.csv", rows)
    seconds = sum(r["seconds"] for r in records)
    first = [r["losses"][0] for r in records if r["losses"]]
    last = [r["losses"][-1] for r in records if r["losses"]]
    return {
        "tta": dataclasses.asdict(tta),
        "tta_s": round(seconds, 3),
        "tta_s_per_pair": round(seconds / max(n_pairs, 1), 3),
        "tta_loss_first": float(np.mean(first)) if first else None,
        "tta_loss_last": float(np.mean(last)) if last else None,
    }


def data_for_model(data_cfg: DictConfig, model) -> DictConfig:
    """A copy of the data config with what the model decides (a checkpoint's network only works
    with its own inputs): ``k``, ``feature``, ``preprocess.k >= k``, ``preprocess.shot`` for SHOT
    and ``preprocess.mesh_normals`` (see :func:`model_mesh_normals`)."""
    data_cfg = data_cfg.copy()
    with open_dict(data_cfg):
        data_cfg.k = model.k
        data_cfg.feature = model.feature
        data_cfg.preprocess.k = max(int(data_cfg.preprocess.k), model.k)
        if model.feature == "shot":
            data_cfg.preprocess.shot = True
        normals = model_mesh_normals(model)
        if normals is not None:
            if data_cfg.preprocess.get("mesh_normals", normals) != normals:
                log.info(
                    "mesh normals: %s (the model was trained with them), not data's %s",
                    normals,
                    data_cfg.preprocess.mesh_normals,
                )
            data_cfg.preprocess.mesh_normals = normals
    return data_cfg


def model_train_dataset(model) -> str | None:
    """The name of the dataset a model was trained on (its stored ``data.name``, joined by ``+``
    to those of ``data.train_also``: ``FAUST_r+SCAPE_r``), ``None`` when it stores no data
    config."""
    stored = (model.hparams.get("config") or {}).get("data") or {}
    if stored.get("name") is None:
        return None
    return training_name(stored["name"], stored.get("train_also"))


def model_mesh_normals(model) -> str | None:
    """The mesh-normal weighting a model was trained with: its stored
    ``data.preprocess.mesh_normals``, ``"area"`` for a checkpoint that stores a preprocessing
    without that option (made before it existed, with area-weighted normals), ``None`` when the
    model stores no data config."""
    stored = ((model.hparams.get("config") or {}).get("data") or {}).get("preprocess")
    if not stored:
        return None
    return str(stored.get("mesh_normals", "area"))
