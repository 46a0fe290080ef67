"""Checks across config groups that no single component can make on its own.

Each failed check raises one :class:`~rfmnet.errors.ConfigError` line that says what to change.
:func:`check_run_config` runs in ``build_model``, i.e. before the datamodule exists, so nothing
is preprocessed for a run that cannot work. Checks that need the data (``k`` against the
eigenpairs in the cache) run in the datamodule's setup, before any training step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from rfmnet.errors import ConfigError

# Inputs whose values depend on the whole surface (its Laplace spectrum): a cut or a hole changes
# them everywhere, so they do not match between a partial shape and its full shape.
FULL_SHAPE_ONLY_FEATURES = ("hks", "wks")


def check_run_config(cfg: Mapping) -> None:
    """Check a resolved train/eval config (``backbone``, ``fmap``, ``data``, ``k``).

    Raises:
        ConfigError: lstsq with fewer learned features than ``k``; a partial dataset with a
            full-shape-only input descriptor; a non-positive learning rate or a negative weight
            decay; ``trainer.max_steps=0``; a dataset descriptor that is not the backbone's
            input.
    """
    backbone = cfg.get("backbone") or {}
    fmap = cfg.get("fmap") or {}
    data = cfg.get("data") or {}
    k = int(fmap.get("k") or cfg.get("k") or 0)
    feature = backbone.get("input_features", "hks")

    if fmap.get("name") == "lstsq" and not fmap.get("lambda_reg"):
        q = backbone.get("out_channels")
        if q is not None and k and int(q) < k:
            raise ConfigError(
                f"fmap=lstsq with backbone.out_channels={q} < k={k} is underdetermined (Eq. 2 "
                f"needs at least k features): set backbone.out_channels>={k}, k<={q}, "
                "fmap.lambda_reg>0, or use fmap=wavelet"
            )

    if data.get("pairs") == "partial" and feature in FULL_SHAPE_ONLY_FEATURES:
        raise ConfigError(
            f"data={data.get('name')} has partial pairs, but backbone.input_features={feature} "
            "depends on the whole shape's spectrum: use backbone=resmlp (SHOT) or "
            "backbone.input_features=xyz"
        )

    trainer = cfg.get("trainer") or {}
    _check_optim(cfg.get("optim") or {}, trainer.get("max_steps"))
    if trainer.get("max_steps") == 0:
        raise ConfigError(
            "trainer.max_steps=0 trains nothing (its checkpoint would be reported as the best "
            "one): give a positive number of steps; to score the untrained network, run "
            "python eval.py baseline=untrained ckpt_path=PATH"
        )

    data_feature = data.get("feature")
    if data_feature is not None and data_feature != feature:
        raise ConfigError(
            f"data.feature={data_feature} but backbone.input_features={feature}: set "
            f"data.feature={feature} (or pick the backbone that reads {data_feature})"
        )


def _check_optim(optim: Mapping, max_steps) -> None:
    """The optimizer's numbers: a positive, finite ``lr``; ``weight_decay`` and ``momentum``
    (where given) finite and not negative; a schedule that is known and has a length (its
    ``schedule_steps``, else ``trainer.max_steps``)."""
    schedule = optim.get("schedule")
    if schedule is not None:
        from rfmnet.lit.optim import DEFAULT_FINAL_LR_RATIO, check_schedule, schedule_length

        steps = schedule_length(optim.get("schedule_steps"), max_steps)
        check_schedule(schedule, steps, optim.get("final_lr_ratio", DEFAULT_FINAL_LR_RATIO))
    lr = optim.get("lr")
    if lr is not None and not (_finite(lr) and lr > 0):
        raise ConfigError(f"optim.lr={lr!r}: the learning rate must be a positive number")
    for key in ("weight_decay", "momentum"):
        value = optim.get(key)
        if value is not None and not (_finite(value) and value >= 0):
            raise ConfigError(f"optim.{key}={value!r}: must be a number >= 0")


def _finite(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
