"""Loading a trained model and predicting pointwise maps with it."""

from __future__ import annotations

import os

import numpy as np
import torch

from rfmnet.data.pairs import shape_tensors
from rfmnet.data.shapeset import ShapeSet
from rfmnet.geometry.shape import SpectralShape
from rfmnet.lit.checkpoint_io import CheckpointError, read_checkpoint
from rfmnet.lit.module import RFMNetModule


def load_model(ckpt_path: str | os.PathLike, map_location: str = "cpu") -> RFMNetModule:
    """Rebuild a trained ``RFMNetModule`` from its checkpoint alone (eval mode), never running
    code from the file.

    Raises:
        CheckpointError: the file is missing, unreadable, refused (it holds more than tensors
            and plain values) or not a checkpoint of this project.
    """
    read_checkpoint(ckpt_path)  # a one-line error naming the file, before Lightning reads it
    try:
        model = RFMNetModule.load_from_checkpoint(
            ckpt_path, map_location=map_location, weights_only=True
        )
    except Exception as exc:  # a Lightning checkpoint of another project, or of another rfmnet
        raise CheckpointError(
            f"checkpoint {ckpt_path} cannot be loaded as an rfmnet model ({type(exc).__name__}: "
            f"{str(exc)[:120]}); pass a checkpoint that train.py wrote"
        ) from exc
    return model.eval()


def untrained_like(model: RFMNetModule, seed: int = 0) -> RFMNetModule:
    """The same network as ``model`` (its stored constructor arguments), freshly initialized
    from ``seed`` (eval mode): the untrained baseline. With the training run's seed this is
    exactly the initialization that run started from."""
    with torch.random.fork_rng():  # the caller's random state is left as it was
        torch.manual_seed(seed)
        fresh = RFMNetModule(**dict(model.hparams))
    return fresh.eval()


def set_marginals(model: RFMNetModule, marginals: str | None) -> str | None:
    """Make ``model``'s Sinkhorn use ``marginals`` (``uniform`` | ``area``) at test time;
    ``None`` or ``"checkpoint"`` keep the checkpoint's own. Returns the marginals in use
    (``None`` for an fmap without a Sinkhorn, e.g. ``lstsq``).

    Raises:
        ConfigError: unknown marginals, or marginals given for an fmap without a Sinkhorn.
    """
    from rfmnet.errors import ConfigError
    from rfmnet.fmap.sinkhorn import check_marginals

    own = getattr(model.fmap, "marginals", None)
    if marginals in (None, "checkpoint"):
        return own
    check_marginals(marginals)
    if own is None:
        raise ConfigError(
            f"marginals={marginals}: the checkpoint's fmap={model.fmap_name} has no Sinkhorn "
            "soft map; leave marginals=checkpoint"
        )
    model.fmap.marginals = marginals
    return marginals


def model_tensors(model: RFMNetModule, shape: SpectralShape, k: int | None = None) -> dict:
    """One shape's tensors (:func:`~rfmnet.data.pairs.shape_tensors` with ``k`` eigenpairs,
    default the model's ``k``, and the model's input descriptor) on the model's device."""
    device = next(model.parameters()).device
    t = shape_tensors(shape, model.k if k is None else int(k), model.feature)
    return {name: (v.to(device) if torch.is_tensor(v) else v) for name, v in t.items()}


def shape_inputs(model: RFMNetModule, shape: SpectralShape, k: int | None = None) -> dict:
    """:func:`model_tensors` with the shape's learned features ``learned`` ``[V, C]`` computed
    once (no grad; the model should be in eval mode, where they do not depend on the pair).
    Half of a pair for ``model.predict_map({"x": ..., "y": ...})``."""
    t = model_tensors(model, shape, k)
    with torch.no_grad():
        t["learned"] = model.features(t)
    return t


def _per_shape(make, model, k: int):
    """``tensors(shape_set, i)``: ``make(model, shape_set[i], k)``, computed once per shape."""
    cache: dict = {}

    def tensors(shape_set: ShapeSet, i: int) -> dict:
        key = (id(shape_set), i)
        if key not in cache:
            cache[key] = make(model, shape_set[i], k)
        return cache[key]

    return tensors


def checkpoint_predictor(ckpt_path, dm, set_x: ShapeSet, set_y: ShapeSet, model=None):
    """``predict(i, j) -> p2p [m]`` for pairs ``(set_x[i], set_y[j])`` with a trained model.

    Each shape's tensors and learned features are computed once (the model is put in eval mode,
    so dropout is off and the features do not depend on the pair) and reused by every pair.
    """
    model = model if model is not None else load_model(ckpt_path)
    model.eval()
    tensors = _per_shape(shape_inputs, model, dm.k)

    def predict(i: int, j: int) -> np.ndarray:
        batch = {"x": tensors(set_x, i), "y": tensors(set_y, j), "index": (i, j)}
        return model.predict_p2p(batch)

    return predict


def orient_predictor(model: RFMNetModule, dm, set_x: ShapeSet, set_y: ShapeSet, orient: dict):
    """``predict(i, j) -> p2p [m]`` after the orientation search of :mod:`rfmnet.lit.orient`
    (``orient``: ``{"axis", "angles", "frame", "points"}``): the source and (``frame``) the
    target turned by the best of the angles, found jointly on ``points`` points of each shape
    (missing: 1,000) or (``None``) in two stages, are mapped.

    The joint search's views of each shape (:func:`~rfmnet.lit.orient.sampled_turns`, 16 MB a
    shape at the defaults) are computed once for all its pairs.

    Returns:
        ``predict``, with attribute ``records``: per pair, the chosen angles and every loss.
    """
    from rfmnet.lit.orient import DEFAULT_POINTS, sampled_turns, search_joint, search_orientation

    model.eval()
    tensors = _per_shape(shape_inputs, model, dm.k)
    axis, n, frame = orient["axis"], orient["angles"], orient.get("frame", True)
    points = orient.get("points", DEFAULT_POINTS)

    def turns(m, shape, k):  # a shape's views for the joint search, kept for all its pairs
        return sampled_turns(m, model_tensors(m, shape, k), axis, n, points)

    views = _per_shape(turns, model, dm.k)
    records: list[dict] = []

    def predict(i: int, j: int) -> np.ndarray:
        x, y = tensors(set_x, i), tensors(set_y, j)
        if points is None:
            *_, record, tx, ty = search_orientation(model, x, y, axis, n, frame, None)
        else:
            *_, record, tx, ty = search_joint(
                model,
                x,
                y,
                axis,
                n,
                points,
                frame,
                views(set_x, i),
                views(set_y, j) if frame else None,
            )
        records.append({"pair": f"{set_x.names[i]}->{set_y.names[j]}", **record})
        return model.predict_p2p({"x": tx, "y": ty, "index": (i, j)})

    predict.records = records
    return predict


def tta_predictor(model: RFMNetModule, dm, set_x: ShapeSet, set_y: ShapeSet, pairs, cfg):
    """``predict(i, j) -> p2p [m]`` with test-time adaptation (:mod:`rfmnet.lit.adapt`).

    ``cfg.scope="pair"``: a fresh copy of ``model`` adapted on each pair (both directions in
    turn) predicts that pair; ``"set"``: one copy adapted on all of ``pairs`` (here, before the
    first prediction) predicts every pair. ``model`` is never modified.

    Args:
        model: the trained model.
        dm: the data module (its ``k``).
        set_x: source shapes.
        set_y: target shapes.
        pairs: the ``(i, j)`` pairs that will be predicted (``scope="set"`` adapts on them).
        cfg: a :class:`~rfmnet.lit.adapt.TTAConfig`.

    Returns:
        ``predict``, with attribute ``records``: per adaptation, its label, seconds and losses.
    """
    from rfmnet.lit.adapt import adapt, check_adaptable

    check_adaptable(model)
    tensors = _per_shape(model_tensors, model, dm.k)

    records: list[dict] = []

    def record(label: str, adapted) -> None:
        records.append({"label": label, "seconds": adapted.seconds, "losses": adapted.losses})

    if cfg.scope == "set":
        adapted = adapt(model, [(tensors(set_x, i), tensors(set_y, j)) for i, j in pairs], cfg)
        record("test set", adapted)
        predict = checkpoint_predictor(None, dm, set_x, set_y, model=adapted.model)
    else:

        def predict(i: int, j: int) -> np.ndarray:
            x, y = tensors(set_x, i), tensors(set_y, j)
            label = f"{x['name']} -> {y['name']}"
            adapted = adapt(model, [(x, y), (y, x)], cfg, label=label)
            record(label, adapted)
            return adapted.model.predict_p2p({"x": x, "y": y, "index": (i, j)}, refine=cfg.then)

    predict.records = records
    return predict
