"""Shared fixtures: small datasets (see ``synthdata``), an isolated operator cache, the
``device`` a device-dependent test runs on, and a stand-in for the humans generator."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
import torch
from configs import tiny_train_config
from synthdata import write_dataset

#: Every device a test that takes ``device`` runs on: the CPU and a CUDA GPU. The CUDA case is
#: marked ``gpu`` (``pytest -m gpu`` selects exactly the CUDA cases); without a GPU it is skipped,
#: with the reason.
DEVICES = [
    "cpu",
    pytest.param(
        "cuda",
        marks=[
            pytest.mark.gpu,
            pytest.mark.skipif(
                not torch.cuda.is_available(), reason="needs a CUDA GPU (none available here)"
            ),
        ],
    ),
]


@pytest.fixture(params=DEVICES)
def device(request) -> torch.device:
    """The device of this case of the test: ``cpu`` (test id ``[cpu]``) or ``cuda`` (``[cuda]``)."""
    return torch.device(request.param)


@pytest.fixture
def make_dataset(tmp_path):
    """``make_dataset(name, **kw) -> folder`` under a temporary data root (``tmp_path/data``)."""
    root = tmp_path / "data"

    def _make(name: str = "TINY", **kw) -> Path:
        return write_dataset(root, name, **kw)

    return _make


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path, monkeypatch):
    """Every test gets its own operator cache (never the user's ~/.cache)."""
    monkeypatch.setenv("RFMNET_CACHE", str(tmp_path / "cache"))
    logging.getLogger("rfmnet").setLevel(logging.INFO)


@pytest.fixture
def ensure_humans_calls(monkeypatch) -> list:
    """Stand in for the humans generator (``rfmnet.data.humans.ensure_humans``): every call
    appends its ``HumansConfig`` to the returned list and raises ``RuntimeError("stop here")``,
    so a test sees which dataset a data config asks for without generating it."""
    import rfmnet.data.humans as humans_pkg

    calls = []

    def fake_ensure(root, config):
        calls.append(config)
        raise RuntimeError("stop here")

    monkeypatch.setattr(humans_pkg, "ensure_humans", fake_ensure)
    return calls


@pytest.fixture(scope="session")
def tiny_ckpt(tmp_path_factory) -> Path:
    """A checkpoint of the default model trained for 2 steps (``debug=tiny``, k=16) on 4 small
    shapes (642 vertices), on one thread."""
    from rfmnet.cli.train import run_training

    root = tmp_path_factory.mktemp("tiny_ckpt_data")
    write_dataset(root, "TINY", n_shapes=4, subdivisions=3, split=(3, 1))
    cfg = tiny_train_config(root, "TINY", "data.val_split=none", f"data.cache_dir={root / 'cache'}")
    result = run_training(cfg, tmp_path_factory.mktemp("tiny_ckpt_run"))
    return Path(result["best_ckpt"])
