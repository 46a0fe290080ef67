"""What ``match.py`` does, callable from Python (and tests) with a composed config.

This module reads the config (the two shape files, the checkpoint, the results folder, the
torch settings) and the positional command line (``python match.py SRC TGT``); the matching
itself is :mod:`rfmnet.matching`.
"""

from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from rfmnet.errors import ConfigError
from rfmnet.runtime import torch_settings

log = logging.getLogger(__name__)

USAGE = "usage: python match.py SRC TGT [key=value ...]  (or src=SRC tgt=TGT [key=value ...])"


def run_matching(cfg: DictConfig, run_dir: Path) -> dict:
    """Match ``cfg.src`` to ``cfg.tgt`` with ``cfg.ckpt_path`` and write the result files into
    ``cfg.out`` (a new or empty folder) or, when it is null, into ``run_dir`` (the Hydra run
    dir, made for this run).

    Args:
        cfg: the composed ``match.yaml`` config.
        run_dir: the run's folder.

    Returns:
        The result of :func:`rfmnet.matching.match_shapes`.
    """
    from rfmnet.lit.orient import orient_settings  # torch: not needed to rewrite the command line
    from rfmnet.matching import match_shapes

    missing = [key for key in ("src", "tgt") if OmegaConf.is_missing(cfg, key) or not cfg[key]]
    if missing:
        raise ConfigError(f"no {' and no '.join(missing)} shape file given; {USAGE}")
    out = cfg.get("out")
    zoomout = cfg.get("zoomout")
    tta = cfg.get("tta")
    components = OmegaConf.select(cfg, "data.preprocess.components")
    with torch_settings(
        cfg.get("torch_threads"), cfg.get("flush_denormal", True), cfg.get("matmul_precision")
    ):
        return match_shapes(
            str(cfg.src),
            str(cfg.tgt),
            str(cfg.ckpt_path),
            Path(out) if out else run_dir,
            refine=cfg.get("refine"),
            marginals=cfg.get("marginals"),
            zoomout=None if zoomout is None else OmegaConf.to_container(zoomout, resolve=True),
            tta=None if tta is None else OmegaConf.to_container(tta, resolve=True),
            components=components,
            cache_dir=cfg.get("cache_dir"),
            own_dir=not out,
            up=str(cfg.get("up", "z")),
            orient=orient_settings(cfg),
        )


def positional_argv(argv: list[str]) -> list[str]:
    """``match.py``'s command line with two leading positional arguments (no ``=``, no leading
    ``-``) rewritten as the overrides ``src='SRC'`` and ``tgt='TGT'`` (quoted, so any path is a
    string for Hydra); other command lines are returned unchanged.

    Args:
        argv: ``sys.argv`` (the program name first).

    Raises:
        ConfigError: one or more than two leading positional arguments, or positional
            arguments together with ``src=`` / ``tgt=``.
    """
    program, args = argv[:1], argv[1:]
    n = 0
    while n < len(args) and "=" not in args[n] and not args[n].startswith("-"):
        n += 1
    if n == 0:
        return list(argv)
    if n != 2:
        raise ConfigError(f"expected two shape files (SRC TGT), got {n}: {args[:n]}; {USAGE}")
    given = [a for a in args[n:] if a.lstrip("+~").split("=", 1)[0] in ("src", "tgt")]
    if given:
        raise ConfigError(f"shape files given twice (positional and {given}); {USAGE}")
    return [*program, f"src={_quoted(args[0])}", f"tgt={_quoted(args[1])}", *args[n:]]


def _quoted(value: str) -> str:
    """A Hydra override value that parses back to the string ``value`` (single-quoted)."""
    return "'" + value.replace("\\", "\\\\").replace("'", "\\'") + "'"
