"""Orientation search at test time (``orient=search``): which turn of the source shape about the
up axis makes the pair the model maps best, judged without labels.

A model on xyz coordinates (``pretrained_scan``) fails when the two shapes face different ways
(docs/results, "Scans: orientation"). :func:`search_turn` turns the source by ``n`` angles evenly
spaced about ``axis``, maps each turned source to the target, and keeps the turn whose map has
the lowest unsupervised loss (Eq. 7, the loss the model was trained with): a wrong turn gives the
model inputs unlike its training pairs and a map that is far from an isometry. It costs ``n``
forward passes per pair and needs no gradient. A rotation-invariant input (HKS) scores every
turn alike, and the first, no turn, is kept.
"""

from __future__ import annotations

import math

import numpy as np
import torch

from rfmnet.data.rotate import axis_rotation, rotate_tensors
from rfmnet.errors import ConfigError


def search_turn(
    model, x: dict, y: dict, axis: str = "z", n: int = 16
) -> tuple[np.ndarray, dict, dict]:
    """``(R [3, 3], record, turned)``: the turn of ``x`` about ``axis`` (one of ``n`` angles, 0
    first) whose map to ``y`` has the lowest Eq. 7 loss, ``{"angle", "angles", "losses"}``, and
    ``x``'s tensors turned by it with their learned features (``"learned"``).

    Args:
        model: an ``RFMNetModule`` whose fmap gives the Sinkhorn soft map (``check_adaptable``).
        x: the source's tensors (:func:`~rfmnet.lit.predict.model_tensors`; learned features,
            if present, are recomputed for every turn).
        y: the target's tensors (with ``"learned"``, its features are computed once, not per
            turn).
        axis: the up axis (``x``, ``y``, ``z``).
        n: the number of angles (``360 / n`` degrees apart).
    """
    from rfmnet.lit.adapt import check_adaptable

    check_adaptable(model)
    bare = {k: v for k, v in x.items() if k != "learned"}
    angles = [360.0 * a / int(n) for a in range(int(n))]
    losses, best, turned = [], 0, None
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            for a, angle in enumerate(angles):
                xr = rotate_tensors(bare, axis_rotation(axis, angle), model.feature)
                batch = {"x": xr, "y": y}
                out, fx, fy, sx, sy = model(batch)
                loss, _ = model.compute_loss(batch, out, fx, fy, sx, sy)
                losses.append(float(loss) if torch.isfinite(loss) else math.inf)
                if turned is None or losses[-1] < losses[best]:  # ties keep the first
                    best, turned = a, {**xr, "learned": fx}
    finally:
        model.train(was_training)
    record = {"angle": angles[best], "angles": angles, "losses": losses}
    return axis_rotation(axis, angles[best]), record, turned


def orient_settings(cfg) -> dict | None:
    """``{"axis", "angles"}`` of ``orient=search`` (``None``: ``orient=null``)."""
    orient = cfg.get("orient")
    if orient in (None, False):
        return None
    angles = int(cfg.get("orient_angles", 16))
    if orient != "search" or angles < 1:
        raise ConfigError(
            f"orient={orient}, orient_angles={angles}: use orient=search (or null) with "
            "orient_angles >= 1"
        )
    return {"axis": str(cfg.get("orient_axis", "z")), "angles": angles}
