"""Composed Hydra configs for the tests (a module of its own, like ``synthdata``)."""

from __future__ import annotations

from pathlib import Path

from hydra import compose, initialize_config_dir

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def generic_config(config: str, root: Path, name: str, *overrides: str):
    """``config`` (``train`` / ``eval``) composed on a dataset ``root/name``, one worker."""
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose(
            config,
            overrides=[
                "data=generic",
                f"data.root={root}",
                f"data.name={name}",
                "data.n_workers=1",
                *overrides,
            ],
        )


def tiny_train_config(root: Path, name: str = "TINY", *overrides: str):
    """``train.yaml`` on a synthetic dataset ``root/name``, ``debug=tiny``, one worker."""
    return generic_config("train", root, name, "debug=tiny", *overrides)
