"""The settings of ``docs/results/scripts/tta_sweep.py``: each key lands where the sweep reads it
(``TTAConfig`` fields, ``tta.loss`` weights, and ``sigma``, which the sweep sets on the model)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from rfmnet.lit.adapt import TTAConfig

SCRIPT = Path(__file__).resolve().parents[1] / "docs" / "results" / "scripts" / "tta_sweep.py"


def test_a_setting_splits_into_tta_fields_loss_weights_and_the_sinkhorn_temperature():
    spec = importlib.util.spec_from_file_location("tta_sweep", SCRIPT)
    sweep = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sweep)
    setting = sweep.parse_setting("lr=3e-3,sigma=0.05,w_orth=1,params=a.*|b.*")
    assert setting == {
        "lr": 3e-3,
        "sigma": 0.05,
        "loss": {"w_orth": 1.0},
        "params": ["a.*", "b.*"],
    }
    setting.pop("sigma")  # what remains is a TTAConfig
    assert TTAConfig(steps=2, **setting).lr == 3e-3
