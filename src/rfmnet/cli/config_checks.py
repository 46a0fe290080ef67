"""Checks across config groups that no single component can make on its own.

Each failed check raises one :class:`~rfmnet.errors.ConfigError` line that says what to change.
:func:`check_run_config` runs in ``build_model``, i.e. before the datamodule exists, so nothing
is preprocessed for a run that cannot work. Checks that need the data (``k`` against the
eigenpairs in the cache) run in the datamodule's setup, before any training step.
"""

from __future__ import annotations

from collections.abc import Mapping

from rfmnet.errors import ConfigError

# Inputs whose values depend on the whole surface (its Laplace spectrum): a cut or a hole changes
# them everywhere, so they do not match between a partial shape and its full shape.
FULL_SHAPE_ONLY_FEATURES = ("hks", "wks")


def check_run_config(cfg: Mapping) -> None:
    """Check a resolved train/eval config (``backbone``, ``fmap``, ``data``, ``k``).

    Raises:
        ConfigError: lstsq with fewer learned features than ``k``; a partial dataset with a
            full-shape-only input descriptor; a dataset descriptor that is not the backbone's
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

    data_feature = data.get("feature")
    if data_feature is not None and data_feature != feature:
        raise ConfigError(
            f"data.feature={data_feature} but backbone.input_features={feature}: set "
            f"data.feature={feature} (or pick the backbone that reads {data_feature})"
        )
