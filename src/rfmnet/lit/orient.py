"""Orientation search at test time (``orient=search``): which turns about the up axis make the
pair the model maps best, judged without labels.

A model on xyz coordinates (``pretrained_scan``) fails when the two shapes face different ways,
and also when both face the same way but not the way its training bodies face
(docs/results/notes/2026-12-24-scans-orientation.md, "Scans: orientation"). The search tries
turns by ``n`` angles evenly spaced about ``axis`` and judges each by the unsupervised loss
(Eq. 7, the loss the model was trained with) of the map it gives; a wrong turn gives the model
inputs unlike its training pairs and a map far from an isometry. It comes in two forms, both
without gradients. A rotation-invariant input (HKS) scores every turn alike, and both keep the
first, no turn.

Two stages on every vertex (``orient_points=null``), ``n`` forward passes each:

1. :func:`search_turn`: the source turned, the target fixed. It makes the two shapes face the
   same way.
2. :func:`search_frame` (``frame``, on by default): both shapes turned together by each angle.
   It brings the aligned pair into the frame the model knows best.

The joint search, :func:`search_joint` (``points``, the default of ``orient=search``), judges
every combination of a turn of the source and a turn of the target at once, ``n * n`` of them,
on a farthest-point sample of each shape: each shape's features are computed once per angle
(``2 n`` backbone passes on the whole shapes, of which only the samples' rows are kept) and
each combination costs one Sinkhorn plan of ``points`` x ``points``. The first stage above
judges the source's turn with the target in a frame the model may not know, and can pick a
wrong turn that the frame stage cannot undo; the joint search has no such order
(docs/results/notes/2026-12-24-scans-orientation.md, "The orientation search on all validation
pairs, and a joint search").
"""

from __future__ import annotations

import contextlib
import math

import numpy as np
import torch

from rfmnet.data.rotate import axis_rotation, rotate_tensors
from rfmnet.errors import ConfigError

#: ``orient_points``: the joint search's farthest points per shape (``None``: two stages)
DEFAULT_POINTS = 1000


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
    model,
    x: dict,
    y: dict,
    axis: str = "z",
    n: int = 16,
    frame: bool = True,
    points: int | None = None,
) -> tuple[np.ndarray, np.ndarray, dict, dict, dict]:
    """``(R_x, R_y, record, x turned, y turned)``: the turns of the source and the target
    (``R_x = R_frame @ R_turn``, ``R_y = R_frame``; without ``frame``, ``R_y`` is the identity
    and ``y`` is returned as given), the record (``angle``: the source's turn relative to the
    target, ``frame``: the target's turn, with every loss), and the turned tensors with their
    learned features. ``points``: the joint search (:func:`search_joint`) on that many points of
    each shape; ``None``: both stages on every vertex (:func:`search_turn`, then
    :func:`search_frame`).

    Args:
        model, x, y, axis, n: as for :func:`search_turn`.
        frame: turn the target too (the frame stage, or the joint search's second angle).
        points: the joint search's sample size, or ``None``.
    """
    if points is not None:
        return search_joint(model, x, y, axis, n, points, frame)
    R_turn, record, xt = search_turn(model, x, y, axis, n)
    if not frame:
        return R_turn, np.eye(3), record, xt, y
    R_frame, framed, xf, yf = search_frame(model, xt, y, axis, n)
    return R_frame @ R_turn, R_frame, {**record, **framed}, xf, yf


def search_joint(
    model,
    x: dict,
    y: dict,
    axis: str = "z",
    n: int = 16,
    points: int = DEFAULT_POINTS,
    frame: bool = True,
    views_x: list[dict] | None = None,
    views_y: list[dict] | None = None,
) -> tuple[np.ndarray, np.ndarray, dict, dict, dict]:
    """The joint search: ``(R_x, R_y, record, x turned, y turned)`` as for
    :func:`search_orientation`, the source turned by one of ``n`` angles and the target by
    another (``frame=False``: the target as given), the pair of lowest Eq. 7 loss on ``points``
    farthest points of each shape (ties keep the first, no turn of either). ``record``:
    ``angle`` (the source's turn relative to the target's), ``frame`` (the target's turn) and
    ``joint_losses`` (``[n, n]``, or ``[n, 1]`` without ``frame``: row ``a`` the source's turn,
    column ``b`` the target's).

    Args:
        model: as for :func:`search_turn`.
        x: the source's tensors (learned features, if present, are recomputed per turn).
        y: the target's tensors (with ``frame=False`` and ``"learned"``, its features are used
            as given).
        axis: the up axis (``x``, ``y``, ``z``).
        n: the number of angles (``360 / n`` degrees apart).
        points: the sample of each shape (at most its vertices).
        frame: turn the target too.
        views_x: the source's :func:`sampled_turns` (the same ``axis``, ``n``, ``points``), when
            the caller keeps them for a shape in several pairs; ``None``: computed here.
        views_y: the target's (with ``frame``).
    """
    from rfmnet.lit.adapt import check_adaptable

    check_adaptable(model)
    check_points(points)
    angles = _angles(n)
    turns = [axis_rotation(axis, a) for a in angles]
    xs = views_x if views_x is not None else sampled_turns(model, x, axis, n, points)
    if not frame:
        with _scoring(model):
            ys = [_sampled(model, y, farthest_points(y["verts"], points))]
    else:
        ys = views_y if views_y is not None else sampled_turns(model, y, axis, n, points)
    with _scoring(model):
        losses = np.array([[_pair_loss(model, vx, vy)[0] for vy in ys] for vx in xs])
        a, b = np.unravel_index(int(np.argmin(losses)), losses.shape)  # all inf: no turn
        # the chosen pair's features on every vertex (the views keep only the samples')
        tx = _turned(model, x, turns[a])
        ty = _turned(model, y, turns[b]) if frame else _with_features(model, y)
    record = {
        "angle": (angles[a] - angles[b]) % 360.0,
        "frame": angles[b],
        "joint_losses": losses.tolist(),
        "points": int(points),
    }
    if not frame:
        del record["frame"]
    return turns[a], (turns[b] if frame else np.eye(3)), record, tx, ty


def sampled_turns(
    model, t: dict, axis: str = "z", n: int = 16, points: int = DEFAULT_POINTS
) -> list[dict]:
    """What the joint search scores of one shape: for each of the ``n`` angles, the shape turned
    by it with its learned features computed on the whole shape, kept (with the spectrum, which
    a turn does not change and the views share) on its ``points`` farthest points: about
    ``n * points * C * 4`` bytes (16 MB for 16 angles, 1,000 points, 256 features).

    Args:
        model: the model whose features are computed (eval mode, no gradient, here).
        t: the shape's tensors (learned features, if present, are recomputed per turn).
        axis, n, points: as for :func:`search_joint`.
    """
    check_points(points)
    idx = farthest_points(t["verts"], points)
    bare = _bare(t)
    with _scoring(model):
        shared = _sampled(model, {**bare, "learned": None}, idx)
        return [
            {**shared, "learned": _turned(model, bare, axis_rotation(axis, a))["learned"][idx]}
            for a in _angles(n)
        ]


def check_points(points) -> None:
    """``orient_points`` is a positive integer (``None``, the two-stage search, is checked by
    the caller). Raises ConfigError."""
    if isinstance(points, bool) or not isinstance(points, int) or points < 1:
        raise ConfigError(
            f"orient_points={points}: the joint search's points per shape, a positive integer "
            "(or null: the two-stage search on every vertex)"
        )


def farthest_points(verts: torch.Tensor, n: int) -> torch.Tensor:
    """``[min(n, V)]`` long: ``n`` vertices of ``verts [V, 3]`` spread by farthest-point
    sampling, from the vertex farthest from the centroid (no randomness). Distances are
    compared rounded to 2^-20 of the shape's radius, ties going to the lowest index, so that a
    shape turned about an axis through its centroid gets the same sample, symmetric or not."""
    v = verts.detach().to(torch.float64)
    if n >= len(v):
        return torch.arange(len(v))
    dist = (v - v.mean(dim=0)).norm(dim=1)
    unit = float(dist.max()) * 2.0**-20 or 1.0

    def farthest(d: torch.Tensor) -> int:
        return int(torch.argmax(torch.round(d / unit)))  # the first of equal maxima

    picked = torch.empty(n, dtype=torch.long)
    picked[0] = farthest(dist)
    dist = (v - v[picked[0]]).norm(dim=1)
    for k in range(1, n):
        picked[k] = farthest(dist)
        dist = torch.minimum(dist, (v - v[picked[k]]).norm(dim=1))
    return picked


def _sampled(model, t: dict, idx: torch.Tensor) -> dict:
    """What Eq. 7 reads of one shape on its sampled vertices ``idx``: the spectrum, the masses
    scaled to the shape's total, and the learned features (computed on the whole shape unless
    ``t`` has them; ``t["learned"] = None``: left out)."""
    learned = t["learned"] if "learned" in t else model.features(t)
    mass = t["mass"]
    kept = mass[idx]
    return {
        "evecs": t["evecs"][idx],
        "evals": t["evals"],
        "mass": kept * (mass.sum() / kept.sum()),
        "learned": None if learned is None else learned[idx],
    }


def _turned(model, t: dict, R: np.ndarray) -> dict:
    """The shape's tensors turned by ``R``, with their learned features (no gradient)."""
    return _with_features(model, rotate_tensors(_bare(t), R, model.feature))


def _with_features(model, t: dict) -> dict:
    """``t`` with its learned features (those it has, or computed)."""
    return t if "learned" in t else {**t, "learned": model.features(t)}


@contextlib.contextmanager
def _scoring(model):
    """Eval mode and no gradient inside; the model's mode restored after."""
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            yield
    finally:
        model.train(was_training)


def _pair_loss(model, x: dict, y: dict) -> tuple[float, torch.Tensor, torch.Tensor]:
    """``(loss, feat_x, feat_y)``: the Eq. 7 loss of the model's map of the pair (a non-finite
    loss counts as infinite) and the learned features it used."""
    batch = {"x": x, "y": y}
    out, fx, fy, sx, sy = model(batch)
    loss, _ = model.compute_loss(batch, out, fx, fy, sx, sy)
    return (float(loss) if torch.isfinite(loss) else math.inf), fx, fy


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
    with _scoring(model):
        for a, angle in enumerate(angles):
            xr, yr = candidate(angle)
            loss, fx, fy = _pair_loss(model, xr, yr)
            losses.append(loss)
            if kept is None or losses[-1] < losses[best]:
                best, kept = a, ({**xr, "learned": fx}, {**yr, "learned": fy})
    return angles[best], losses, kept


def orient_settings(cfg) -> dict | None:
    """``{"axis", "angles", "frame", "points"}`` of ``orient=search`` (``None``:
    ``orient=null``)."""
    orient = cfg.get("orient")
    if orient in (None, False):
        return None
    angles = int(cfg.get("orient_angles", 16))
    if orient != "search" or angles < 1:
        raise ConfigError(
            f"orient={orient}, orient_angles={angles}: use orient=search (or null) with "
            "orient_angles >= 1"
        )
    points = cfg.get("orient_points", DEFAULT_POINTS)
    if points is not None:
        check_points(points)
    return {
        "axis": str(cfg.get("orient_axis", "z")),
        "angles": angles,
        "frame": bool(cfg.get("orient_frame", True)),
        "points": points,
    }
