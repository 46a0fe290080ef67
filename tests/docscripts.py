"""The scripts of ``docs/results/scripts`` as modules, for their tests (they are not a package)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

SCRIPTS = Path(__file__).resolve().parents[1] / "docs" / "results" / "scripts"


def load_script(name: str) -> ModuleType:
    """``docs/results/scripts/<name>.py``, imported (its ``main`` not run)."""
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
