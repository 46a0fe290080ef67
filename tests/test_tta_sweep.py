"""The settings of ``docs/results/scripts/tta_sweep.py``: each key lands where the sweep reads it
(``TTAConfig`` fields, ``tta.loss`` weights, and ``sigma``, which the sweep sets on the model)."""

from __future__ import annotations

from docscripts import load_script

from rfmnet.lit.adapt import TTAConfig


def test_a_setting_splits_into_tta_fields_loss_weights_and_the_sinkhorn_temperature():
    sweep = load_script("tta_sweep")
    setting = sweep.parse_setting("lr=3e-3,sigma=0.05,w_orth=1,params=a.*|b.*")
    assert setting == {
        "lr": 3e-3,
        "sigma": 0.05,
        "loss": {"w_orth": 1.0},
        "params": ["a.*", "b.*"],
    }
    setting.pop("sigma")  # what remains is a TTAConfig
    assert TTAConfig(steps=2, **setting).lr == 3e-3
