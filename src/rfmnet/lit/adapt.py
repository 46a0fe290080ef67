"""Test-time adaptation (``refine=tta``): fine-tune a copy of a trained model on the test shapes
with the unsupervised loss, then predict with the copy.

RFMNet's loss (Eq. 7, ``loss=unsup``) needs no labels, so a model can adapt to a test pair
before mapping it: ``steps`` Adam steps on the pair (``scope="pair"``, both directions in turn)
or on all the test pairs (``scope="set"``, one seeded pass after another), the checkpoint's own
Sinkhorn settings (its fmap block: the memory-lean backward of ``mode=dense``, or ``lean`` /
``online``), dropout off (the adapted features are those the prediction uses), and the
non-finite guard (:mod:`rfmnet.lit.guard`: a NaN/Inf loss or gradient skips the step; five in a
row stop the adaptation with the last finite weights). The model passed in is never modified:
:func:`adapt` works on a deep copy. ``then`` refines the adapted model's map (``zoomout`` or
``mwp``, :mod:`rfmnet.fmap.refine`).

Example::

    from rfmnet.lit.adapt import TTAConfig, adapt
    adapted = adapt(model, [(x, y), (y, x)], TTAConfig(steps=20))
    p2p = adapted.model.predict_p2p({"x": x, "y": y}, refine=None)
"""

from __future__ import annotations

import copy
import fnmatch
import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields

import numpy as np
import torch

from rfmnet.errors import ConfigError
from rfmnet.fmap.refine import check_refinement
from rfmnet.lit.guard import NonFiniteError, NonFiniteGuard
from rfmnet.losses import build_loss

log = logging.getLogger(__name__)

TTA_SCOPES = ("pair", "set")

#: non-finite steps in a row that stop an adaptation (its weights: the last finite step's)
MAX_SKIPS_IN_A_ROW = 5


@dataclass(frozen=True)
class TTAConfig:
    """Settings of test-time adaptation (the ``tta:`` group of ``eval.yaml`` / ``match.yaml``).

    Attributes:
        steps: Adam steps per pair (``scope="pair"``) or in all (``scope="set"``).
        lr: Adam's learning rate.
        scope: ``pair`` (a fresh copy of the model per test pair) or ``set`` (one copy adapted
            on all the test pairs, then used for every pair).
        then: refinement of the adapted model's map: ``None`` | ``zoomout`` | ``mwp``.
        seed: order of the pairs (``scope="set"``).
        loss: weights of the structural penalties added to Eq. 7 while adapting (``w_orth``,
            ``w_bij``, ``w_lap``, ``w_desc`` of :class:`~rfmnet.losses.FmapLoss`); ``None``: the
            checkpoint's own unsupervised loss (plain Eq. 7 for a supervised checkpoint).
        params: the parameters that adapt, as glob patterns on the model's parameter names
            (e.g. ``["backbone.last_linear.*"]``, ``["*diffusion_time"]``); ``None``: all of
            them. The others stay as in the checkpoint.
    """

    steps: int = 10
    lr: float = 1e-3
    scope: str = "pair"
    then: str | None = None
    seed: int = 0
    loss: Mapping | None = None
    params: Sequence[str] | None = None

    def __post_init__(self) -> None:
        if self.steps < 0:
            raise ConfigError(f"tta.steps={self.steps}: must be >= 0")
        if not self.lr > 0 or not math.isfinite(self.lr):
            raise ConfigError(f"tta.lr={self.lr}: must be a positive number")
        if self.scope not in TTA_SCOPES:
            raise ConfigError(f"tta.scope={self.scope!r}; use one of {TTA_SCOPES}")
        try:
            check_refinement(self.then)
        except ConfigError as exc:
            raise ConfigError(f"tta.then: {exc}") from exc
        if self.loss is not None:
            object.__setattr__(self, "loss", dict(self.loss))
            build_loss("unsup", **self.loss)  # unknown or negative weights: ConfigError now
        if self.params is not None:
            if isinstance(self.params, str) or not all(isinstance(p, str) for p in self.params):
                raise ConfigError(
                    f"tta.params={self.params!r}: give a list of glob patterns on parameter "
                    "names, e.g. [backbone.last_linear.*], or null for all parameters"
                )
            object.__setattr__(self, "params", tuple(self.params))

    @classmethod
    def from_mapping(cls, values: Mapping | None) -> TTAConfig:
        """From a config group (``None``: the defaults); unknown keys raise ``ConfigError``."""
        values = dict(values or {})
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ConfigError(f"tta: unknown settings {unknown}; known: {sorted(names)}")
        return cls(**values)


@dataclass
class Adapted:
    """The result of :func:`adapt`.

    Attributes:
        model: the adapted copy (eval mode, ``refine`` set to the config's ``then``).
        losses: the loss of every step before its update (``nan`` for a skipped step).
        seconds: wall time of the adaptation.
        n_skipped: steps the non-finite guard skipped.
    """

    model: torch.nn.Module
    losses: list[float] = field(default_factory=list)
    seconds: float = 0.0
    n_skipped: int = 0


def check_adaptable(model) -> None:
    """Raise :class:`ConfigError` unless the model's fmap block gives the soft map Eq. 7 needs."""
    try:
        build_loss("unsup").check_setup(fmap=model.fmap_name)
    except ConfigError as exc:
        raise ConfigError(
            f"refine=tta adapts with the unsupervised loss (Eq. 7), which needs the Sinkhorn "
            f"soft map of fmap=ot|wavelet; this model has fmap={model.fmap_name} ({exc})"
        ) from exc


def adapt(
    model,
    pairs: Sequence[tuple[dict, dict]],
    cfg: TTAConfig,
    label: str = "",
    log_steps: bool = False,
    on_step=None,
) -> Adapted:
    """Fine-tune a deep copy of ``model`` on ``pairs`` with Eq. 7 (see the module docstring).

    Args:
        model: a trained ``RFMNetModule`` (left untouched).
        pairs: ordered pairs ``(x, y)`` of shape dicts (:func:`rfmnet.data.pairs.shape_tensors`
            on the model's device, without ``learned`` features). ``scope="pair"`` steps through
            them in turn (give ``[(x, y), (y, x)]`` for both directions); ``scope="set"`` visits
            them in seeded random orders, one pass after another.
        cfg: the settings.
        label: names the adaptation in the log (e.g. the pair).
        log_steps: log every step's loss at INFO level (else DEBUG).
        on_step: ``on_step(n, net)`` after each step, ``n`` the steps done so far and ``net``
            the copy being adapted (e.g. to score it along the way; put it back in eval mode
            and leave its weights as they are).

    Returns:
        The adapted copy and its per-step losses.
    """
    check_adaptable(model)
    if not pairs:
        raise ConfigError("test-time adaptation needs at least one pair")
    net = _adaptable_copy(model, cfg)
    params = [p for p in net.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=cfg.lr)
    guard = NonFiniteGuard("skip", "eager", MAX_SKIPS_IN_A_ROW)
    result = Adapted(model=net)
    level = logging.INFO if log_steps else logging.DEBUG
    start = time.perf_counter()
    for step, (x, y) in enumerate(_schedule(pairs, cfg)):
        try:
            value, done = _step(net, opt, params, guard, x, y, step)
        except NonFiniteError as exc:
            log.warning("tta %s: %s; stopping the adaptation at step %d", label, exc, step)
            result.losses.append(math.nan)
            break
        result.losses.append(value if done else math.nan)
        log.log(level, "tta %s step %d: loss %.6g", label, step, value)
        if on_step is not None:
            on_step(step + 1, net)
    net.zero_grad(set_to_none=True)
    result.seconds = time.perf_counter() - start
    result.n_skipped = guard.n_skipped
    _log_result(label, result)
    return result


def _adaptable_copy(model, cfg: TTAConfig):
    """A deep copy of ``model`` in eval mode (dropout off: the features the prediction will
    use), refining with ``cfg.then``, with the unsupervised loss it adapts with."""
    net = copy.deepcopy(model).eval()
    net.refine = cfg.then
    if cfg.params is not None:
        _freeze_all_but(net, cfg.params)
    if cfg.loss is not None:
        net.loss_fn = build_loss("unsup", **cfg.loss)
    elif net.loss_fn.name != "unsup":  # a supervised checkpoint adapts with plain Eq. 7
        net.loss_fn = build_loss("unsup")
    return net


def _freeze_all_but(net, patterns: Sequence[str]) -> None:
    """Leave ``requires_grad`` on only for the parameters whose name matches a pattern.

    Raises:
        ConfigError: a pattern matches no parameter (the error lists the names' prefixes).
    """
    names = [name for name, _ in net.named_parameters()]
    for pattern in patterns:
        if not any(fnmatch.fnmatchcase(name, pattern) for name in names):
            prefixes = sorted({name.rsplit(".", 1)[0] for name in names})
            raise ConfigError(
                f"tta.params: {pattern!r} matches no parameter of the model; its parameters "
                f"are under {prefixes} (use globs such as 'backbone.last_linear.*')"
            )
    for name, param in net.named_parameters():
        param.requires_grad_(any(fnmatch.fnmatchcase(name, p) for p in patterns))


def _step(net, opt, params, guard: NonFiniteGuard, x: dict, y: dict, step: int):
    """``(loss, done)`` of one guarded Adam step of ``net`` on the pair ``(x, y)``: the loss
    before the update, and whether the step was taken (not skipped as non-finite).

    Raises:
        NonFiniteError: too many non-finite steps in a row.
    """
    with torch.enable_grad():
        batch = {"x": x, "y": y}
        out, feat_x, feat_y, spec_x, spec_y = net(batch)
        loss, _ = net.compute_loss(batch, out, feat_x, feat_y, spec_x, spec_y)
        value = float(loss.detach())
        done = guard.step_plain(loss, opt, params, f"{x['name']} -> {y['name']}", step)
    return value, done


def _log_result(label: str, result: Adapted) -> None:
    """One INFO line: the steps, the time, the first and last loss, the skipped steps."""
    if result.losses:
        log.info(
            "tta %s: %d steps in %.1f s, loss %.4g -> %.4g%s",
            label,
            len(result.losses),
            result.seconds,
            result.losses[0],
            result.losses[-1],
            f", {result.n_skipped} non-finite steps skipped" if result.n_skipped else "",
        )


def _schedule(pairs: Sequence[tuple[dict, dict]], cfg: TTAConfig):
    """The pair of every step: in turn (``pair``) or seeded passes in random order (``set``)."""
    if cfg.scope == "pair":
        for step in range(cfg.steps):
            yield pairs[step % len(pairs)]
        return
    rng = np.random.default_rng(cfg.seed)
    order: list[int] = []
    for _ in range(cfg.steps):
        if not order:
            order = rng.permutation(len(pairs)).tolist()
        yield pairs[order.pop()]
