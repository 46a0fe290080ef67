"""A training checkpoint reduced to what evaluation needs: the weights and the stored config.

    python -m rfmnet.pretrained.export RUN/checkpoints/best.ckpt OUT.ckpt [--marginals area]

Lightning's checkpoint also holds the optimizer's moments (twice the weights), the loops' and
the callbacks' states: what a resume needs, not a shipped model. The exported file keeps
``state_dict``, ``hyper_parameters`` (the network's arguments and the run's full config, so
``eval.py`` knows the data and preprocessing it was trained with) and the step; it loads with
``RFMNetModule.load_from_checkpoint`` like any checkpoint (it cannot be resumed).

``--marginals uniform|area`` stores the Sinkhorn marginals the copy predicts with (a test-time
setting, like ``eval.py marginals=``; the weights are not touched): the stored network arguments
and the run's config both say it, so the card of a shipped model cannot disagree with its file.
"""

from __future__ import annotations

import argparse
import io
import os
from pathlib import Path

import torch

from rfmnet.atomic import atomic_write_bytes
from rfmnet.errors import ConfigError
from rfmnet.lit.checkpoint_io import read_checkpoint

#: the entries of a Lightning checkpoint that loading a model for evaluation reads
KEPT = (
    "epoch",
    "global_step",
    "pytorch-lightning_version",
    "state_dict",
    "hparams_name",
    "hyper_parameters",
)


def export_checkpoint(
    src: str | os.PathLike, dst: str | os.PathLike, marginals: str | None = None
) -> dict:
    """Write the evaluation-only copy of checkpoint ``src`` to ``dst`` (atomically).

    Args:
        src: a checkpoint of ``python train.py``.
        dst: the file to write.
        marginals: ``uniform`` | ``area``: the copy's Sinkhorn marginals (``None``: as trained).

    Returns:
        ``{"step": ..., "bytes": ..., "params": ...}`` of the written file.

    Raises:
        ConfigError: ``src`` is not a readable checkpoint of this project.
    """
    ckpt = read_checkpoint(src)
    missing = [k for k in ("state_dict", "hyper_parameters") if k not in ckpt]
    if missing or "config" not in ckpt.get("hyper_parameters", {}):
        raise ConfigError(
            f"{src}: not a checkpoint of rfmnet's train.py (no {missing or 'config'})"
        )
    slim = {k: ckpt[k] for k in KEPT if k in ckpt}
    if marginals is not None:
        _set_marginals(slim["hyper_parameters"], marginals, src)
    buf = io.BytesIO()
    torch.save(slim, buf)
    atomic_write_bytes(Path(dst), buf.getvalue())
    n_params = sum(int(v.numel()) for v in slim["state_dict"].values())
    return {
        "step": int(ckpt.get("global_step", -1)),
        "bytes": len(buf.getvalue()),
        "params": n_params,
    }


def _set_marginals(hparams: dict, marginals: str, src) -> None:
    """Store ``marginals`` in the fmap arguments and in the run config of ``hparams``."""
    from rfmnet.fmap.sinkhorn import check_marginals

    check_marginals(marginals)
    fmap = hparams.get("fmap") or {}
    if fmap.get("name") not in ("ot", "wavelet"):
        raise ConfigError(
            f"{src}: --marginals needs a Sinkhorn fmap (ot or wavelet), this checkpoint has "
            f"fmap={fmap.get('name')}"
        )
    hparams["fmap"] = {**fmap, "marginals": marginals}
    config = hparams["config"]
    config["fmap"] = {**config.get("fmap", {}), "marginals": marginals}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("src", help="a checkpoint of python train.py")
    parser.add_argument("dst", help="the evaluation-only copy to write")
    parser.add_argument(
        "--marginals", choices=("uniform", "area"), help="Sinkhorn marginals of the copy"
    )
    args = parser.parse_args(argv)
    info = export_checkpoint(args.src, args.dst, marginals=args.marginals)
    print(f"wrote {args.dst}: step {info['step']}, {info['params']} weights, {info['bytes']} bytes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
