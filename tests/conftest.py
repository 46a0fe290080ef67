"""Shared fixtures: small datasets (see ``synthdata``) and an isolated operator cache."""

from __future__ import annotations

import logging
from pathlib import Path

import pytest
from synthdata import write_dataset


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
