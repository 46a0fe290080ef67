"""From ``data:`` configs to objects: the data module of a config, and a model evaluated on one.

- :func:`build_datamodule`: the data module of a ``data:`` config (generating the embedded humans
  dataset first when the config says so);
- :func:`evaluate_model_on_data`: a loaded model evaluated on a ``data:`` config's test split
  (``eval.py``, and the evaluation of finished runs in :mod:`rfmnet.report.crosseval`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from rfmnet.data.datamodule import ShapePairDataModule
from rfmnet.errors import ConfigError
from rfmnet.evaluation import data_for_model, evaluate_model

log = logging.getLogger(__name__)

_NOT_ARGS = ("_target_", "generate", "humans")


def build_datamodule(cfg_data: DictConfig) -> ShapePairDataModule:
    """A ``ShapePairDataModule`` from ``cfg.data``; generates the embedded dataset first when
    ``generate: humans`` and it is absent."""
    args = OmegaConf.to_container(cfg_data, resolve=True)
    if args.get("name") in (None, "???"):
        raise ConfigError("data.name is not set; pass data.name=NAME (and data.root=PATH)")
    generate = args.get("generate")
    if generate == "humans":
        ensure_embedded_humans(args["root"], args["name"], **(args.get("humans") or {}))
    elif generate is not None:
        raise ConfigError(f"data.generate={generate!r}; use null or humans")
    return ShapePairDataModule(**{k: v for k, v in args.items() if k not in _NOT_ARGS})


def ensure_embedded_humans(
    root: str,
    name: str,
    vertices: int | None = None,
    variants: bool = True,
    base: str | None = None,
    partial: bool | dict = False,
    scan: bool | dict = False,
    **fields,
) -> None:
    """Generate the embedded humans dataset under ``root/name`` unless it is complete.

    Args:
        root: data root.
        name: dataset folder.
        vertices: remeshing target (``None``: the generator's default, 5000).
        variants: also write the re-discretized test sets (Table 2).
        base: the dataset folder to generate instead of ``name`` (the partial benchmark's data
            configs: ``name`` is ``<base>_cuts``, one of the folders written beside ``base``).
        partial: also write the partial benchmark (``<base>_null``, ``_cuts``, ``_holes``;
            ``conf/data/humans_cuts.yaml``): ``true`` for the default
            :class:`~rfmnet.data.humans.PartialConfig`, or a dict of its fields.
        scan: also write the scan-like benchmark of the test split (``<base>_scan``,
            ``_scan_ref``, ``_scan_null``; ``conf/data/humans_scan.yaml``): ``true`` for the
            default :class:`~rfmnet.data.humans.ScanConfig`, or a dict of its fields.
        **fields: other :class:`~rfmnet.data.humans.HumansConfig` fields (e.g. ``children``,
            ``n_test_poses`` of the non-isometric benchmark, ``conf/data/humans_kids.yaml``).
    """
    try:
        from rfmnet.data.humans import HumansConfig, PartialConfig, ScanConfig, ensure_humans
    except ImportError as exc:  # the synth extra is not installed
        raise ConfigError(
            "the embedded humans dataset needs the 'synth' extra: pip install -e '.[synth]' "
            f"(or make install); import failed with: {exc}"
        ) from exc
    start = time.perf_counter()
    kwargs: dict = {"name": base or name}
    if vertices is not None:
        kwargs["target_vertices"] = int(vertices)
    if not variants:
        kwargs["variants"] = ()
    if partial:
        kwargs["partial"] = _settings(PartialConfig, partial, "partial")
    if scan:
        kwargs["scan"] = _settings(ScanConfig, scan, "scan")
    known = set(HumansConfig.__dataclass_fields__) - {
        "name",
        "target_vertices",
        "variants",
        "partial",
        "scan",
    }
    unknown = sorted(set(fields) - known)
    if unknown:
        raise ConfigError(f"data.humans: unknown settings {unknown}; known: {sorted(known)}")
    kwargs.update(fields)
    ensure_humans(root, HumansConfig(**kwargs))
    log.debug("humans dataset ready in %.1f s", time.perf_counter() - start)


def _settings(cls, value: bool | dict, key: str):
    """The ``cls`` (``PartialConfig`` / ``ScanConfig``) of ``data.humans.<key>`` (``true``, or
    a dict of its fields)."""
    if value is True:
        return cls()
    if not isinstance(value, Mapping):
        raise ConfigError(f"data.humans.{key}={value!r}; use true, false or a dict of settings")
    known = set(cls.__dataclass_fields__)
    unknown = sorted(set(value) - known)
    if unknown:
        raise ConfigError(f"data.humans.{key}: unknown settings {unknown}; known: {sorted(known)}")
    return cls(**value)


def evaluate_model_on_data(model, data_cfg: DictConfig, out_dir: Path, **kwargs) -> dict:
    """Evaluate a loaded ``RFMNetModule`` on the test split of a data config.

    The data module is built from ``data_cfg`` with the model's ``k`` and input descriptor (see
    :func:`~rfmnet.evaluation.data_for_model`); ``kwargs`` are those of
    :func:`~rfmnet.evaluation.evaluate_model`.

    Returns:
        The summary dict.
    """
    dm = build_datamodule(data_for_model(data_cfg, model))
    dm.setup("test")
    return evaluate_model(model, dm, out_dir, **kwargs)
