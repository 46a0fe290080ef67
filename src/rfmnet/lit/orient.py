"""Orientation search at test time (``orient=search``): which turns about the up axis make the
pair the model maps best, judged without labels.

A model on xyz coordinates (``pretrained_scan``) fails when the two shapes face different ways,
and also when both face the same way but not the way its training bodies face (docs/results,
"Scans: orientation"). The search has two stages, each ``n`` angles evenly spaced about
``axis``, each judged by the unsupervised loss (Eq. 7, the loss the model was trained with) of
the map it gives; a wrong turn gives the model inputs unlike its training pairs and a map far
from an isometry:

1. :func:`search_turn`: the source turned, the target fixed. It makes the two shapes face the
   same way.
2. :func:`search_frame` (``frame``, on by default): both shapes turned together by each angle.
   It brings the aligned pair into the frame the model knows best.

Each stage costs ``n`` forward passes and no gradient. A rotation-invariant input (HKS) scores
every turn alike, and in both stages the first, no turn, is kept.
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
    bare = _bare(x)

    def candidate(angle: float) -> tuple[dict, dict]:
        return rotate_tensors(bare, axis_rotation(axis, angle), model.feature), y

    angle, losses, (turned, _) = _best_turn(model, candidate, _angles(n))
    record = {"angle": angle, "angles": _angles(n), "losses": losses}
    return axis_rotation(axis, angle), record, turned


def search_frame(
    model, x: dict, y: dict, axis: str = "z", n: int = 16
) -> tuple[np.ndarray, dict, dict, dict]:
    """``(R [3, 3], record, x turned, y turned)``: the turn of *both* shapes about ``axis`` (one
    of ``n`` angles, 0 first) whose map has the lowest Eq. 7 loss, ``{"frame",
    "frame_losses"}``, and both shapes' tensors turned by it with their learned features.

    Args:
        model: as for :func:`search_turn`.
        x: the source's tensors (learned features, if present, are recomputed per turn).
        y: the target's tensors (the same).
        axis: the up axis (``x``, ``y``, ``z``).
        n: the number of angles.
    """
    from rfmnet.lit.adapt import check_adaptable

    check_adaptable(model)
    bx, by = _bare(x), _bare(y)

    def candidate(angle: float) -> tuple[dict, dict]:
        R = axis_rotation(axis, angle)
        return rotate_tensors(bx, R, model.feature), rotate_tensors(by, R, model.feature)

    angle, losses, (tx, ty) = _best_turn(model, candidate, _angles(n))
    return axis_rotation(axis, angle), {"frame": angle, "frame_losses": losses}, tx, ty


def search_orientation(
    model, x: dict, y: dict, axis: str = "z", n: int = 16, frame: bool = True
) -> tuple[np.ndarray, np.ndarray, dict, dict, dict]:
    """Both stages: ``(R_x, R_y, record, x turned, y turned)``, the turns of the source and the
    target (``R_x = R_frame @ R_turn``, ``R_y = R_frame``; without ``frame``, ``R_y`` is the
    identity and ``y`` is returned as given), the record of :func:`search_turn` with that of
    :func:`search_frame`, and the turned tensors with their learned features.

    Args:
        model, x, y, axis, n: as for :func:`search_turn`.
        frame: run the second stage.
    """
    R_turn, record, xt = search_turn(model, x, y, axis, n)
    if not frame:
        return R_turn, np.eye(3), record, xt, y
    R_frame, framed, xf, yf = search_frame(model, xt, y, axis, n)
    return R_frame @ R_turn, R_frame, {**record, **framed}, xf, yf


def _angles(n: int) -> list[float]:
    """``n`` angles in degrees, evenly spaced, 0 first."""
    return [360.0 * a / int(n) for a in range(int(n))]


def _bare(t: dict) -> dict:
    """The tensors without their learned features (recomputed for a turned shape)."""
    return {k: v for k, v in t.items() if k != "learned"}


def _best_turn(model, candidate, angles: list[float]) -> tuple[float, list[float], tuple]:
    """``(angle, losses, (x, y))``: the angle whose ``candidate(angle) -> (x, y)`` pair has the
    lowest Eq. 7 loss (ties keep the first; a non-finite loss counts as infinite), every
    angle's loss, and that pair's tensors with their learned features."""
    losses, best, kept = [], 0, None
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            for a, angle in enumerate(angles):
                xr, yr = candidate(angle)
                batch = {"x": xr, "y": yr}
                out, fx, fy, sx, sy = model(batch)
                loss, _ = model.compute_loss(batch, out, fx, fy, sx, sy)
                losses.append(float(loss) if torch.isfinite(loss) else math.inf)
                if kept is None or losses[-1] < losses[best]:
                    best, kept = a, ({**xr, "learned": fx}, {**yr, "learned": fy})
    finally:
        model.train(was_training)
    return angles[best], losses, kept


def orient_settings(cfg) -> dict | None:
    """``{"axis", "angles", "frame"}`` of ``orient=search`` (``None``: ``orient=null``)."""
    orient = cfg.get("orient")
    if orient in (None, False):
        return None
    angles = int(cfg.get("orient_angles", 16))
    if orient != "search" or angles < 1:
        raise ConfigError(
            f"orient={orient}, orient_angles={angles}: use orient=search (or null) with "
            "orient_angles >= 1"
        )
    return {
        "axis": str(cfg.get("orient_axis", "z")),
        "angles": angles,
        "frame": bool(cfg.get("orient_frame", True)),
    }
