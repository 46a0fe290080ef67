"""Test-time adaptation (``refine=tta``, :mod:`rfmnet.lit.adapt`): a copy of the model is
fine-tuned with Eq. 7, the checkpoint's weights stay, the non-finite guard holds, and
``eval.py`` / ``match.py`` report it."""

from __future__ import annotations

import csv
import json
import logging
from pathlib import Path

import pytest
import torch
from configs import generic_config
from hydra import compose, initialize_config_dir
from synthdata import write_dataset

from rfmnet.data.pairs import shape_tensors
from rfmnet.data.shapeset import ShapeSet
from rfmnet.errors import ConfigError
from rfmnet.geometry.preprocess import PreprocessConfig
from rfmnet.lit.adapt import MAX_SKIPS_IN_A_ROW, TTAConfig, _schedule, adapt, check_adaptable
from rfmnet.lit.module import RFMNetModule
from rfmnet.lit.predict import load_model

CONF = str(Path(__file__).resolve().parents[2] / "conf")
K = 16  # the tiny checkpoint's k


@pytest.fixture
def pair(tmp_path):
    """Two shapes of a synthetic dataset as model inputs ``(x, y)`` (k = 16)."""
    write_dataset(tmp_path / "data", "PAIR", n_shapes=2, subdivisions=3, seed=5)
    shapes = ShapeSet(
        tmp_path / "data", "PAIR", split="all", preprocess=PreprocessConfig(k=K), n_workers=1
    )
    return tuple(shape_tensors(shapes[i], K, "hks") for i in range(2))


def _state(model) -> dict:
    return {name: t.detach().clone() for name, t in model.state_dict().items()}


def test_adapt_fits_a_copy_and_leaves_the_model_untouched(tiny_ckpt, pair):
    model = load_model(tiny_ckpt)
    before = _state(model)
    x, y = pair
    seen = []
    adapted = adapt(
        model, [(x, y)], TTAConfig(steps=8, lr=1e-3), on_step=lambda n, net: seen.append(n)
    )
    assert seen == list(range(1, 9))  # the callback sees every step
    assert len(adapted.losses) == 8 and all(torch.isfinite(torch.tensor(adapted.losses)))
    assert adapted.losses[-1] < adapted.losses[0]  # Eq. 7 goes down on the pair it adapts to
    assert adapted.n_skipped == 0 and adapted.seconds > 0
    for name, t in model.state_dict().items():  # the checkpoint's model is untouched
        assert torch.equal(t, before[name]), name
    changed = [n for n, t in adapted.model.state_dict().items() if not torch.equal(t, before[n])]
    assert changed  # the copy moved
    assert not adapted.model.training  # dropout off, as when predicting
    # zero steps: the same weights and the same map as the model itself
    same = adapt(model, [(x, y)], TTAConfig(steps=0))
    p_model = model.predict_p2p({"x": x, "y": y}, refine=None)
    p_same = same.model.predict_p2p({"x": x, "y": y}, refine=None)
    assert (p_model == p_same).all() and same.losses == []


def test_params_adapts_only_the_matching_parameters(tiny_ckpt, pair):
    model = load_model(tiny_ckpt)
    x, y = pair
    model.predict_p2p({"x": x, "y": y}, refine=None)  # the forward clamps diffusion times
    before = _state(model)
    adapted = adapt(model, [(x, y)], TTAConfig(steps=3, lr=1e-2, params=["*.last_linear.*"]))
    changed = {n for n, t in adapted.model.state_dict().items() if not torch.equal(t, before[n])}
    assert changed == {"backbone.last_linear.weight", "backbone.last_linear.bias"}
    assert all(p.requires_grad for p in model.parameters())  # the model itself is not frozen
    with pytest.raises(ConfigError, match="matches no parameter"):
        adapt(model, [(x, y)], TTAConfig(steps=1, params=["backbone.head.*"]))
    with pytest.raises(ConfigError, match="list of glob patterns"):
        TTAConfig.from_mapping({"params": "backbone.last_linear.*"})


def test_a_non_finite_pair_leaves_the_weights_and_stops(tiny_ckpt, pair, caplog):
    model = load_model(tiny_ckpt)
    x, y = pair
    bad = {**x, "feat": torch.full_like(x["feat"], float("nan"))}
    model.predict_p2p({"x": x, "y": y}, refine=None)  # DiffusionNet clamps its diffusion times
    before = _state(model)  # in its forward (as the reference): compare after a first forward
    with caplog.at_level(logging.WARNING, logger="rfmnet"):
        adapted = adapt(model, [(bad, y)], TTAConfig(steps=20, lr=1e-2))
    assert len(adapted.losses) == MAX_SKIPS_IN_A_ROW  # stopped, not 20 steps
    assert all(v != v for v in adapted.losses)  # every step skipped (nan)
    for name, t in adapted.model.state_dict().items():
        assert torch.equal(t, before[name]), name
    assert "stopping the adaptation" in caplog.text


def test_scope_set_visits_every_pair_and_settings_are_checked(tiny_ckpt, pair):
    model = load_model(tiny_ckpt)
    x, y = pair
    cfg = TTAConfig(steps=4, scope="set", seed=3)
    adapted = adapt(model, [(x, y), (y, x)], cfg)
    assert len(adapted.losses) == 4
    order = [src is x for src, _ in _schedule([(x, y), (y, x)], cfg)]
    assert sorted(order) == [False, False, True, True]  # two passes, each pair once per pass
    assert order == [src is x for src, _ in _schedule([(x, y), (y, x)], cfg)]  # seeded
    for bad, match in (
        ({"steps": -1}, "steps"),
        ({"lr": 0.0}, "lr"),
        ({"scope": "batch"}, "scope"),
        ({"then": "icp"}, "tta.then"),
        ({"step": 3}, "unknown settings"),
        ({"loss": {"w_foo": 1.0}}, "w_foo"),
    ):
        with pytest.raises(ConfigError, match=match):
            TTAConfig.from_mapping(bad)
    reg = adapt(model, [(x, y)], TTAConfig(steps=1, loss={"w_orth": 1.0, "w_bij": 0.5}))
    assert (reg.model.loss_fn.w_orth, reg.model.loss_fn.w_bij) == (1.0, 0.5)
    assert model.loss_fn.w_orth == 0.0  # the model's own loss is not changed
    lstsq = RFMNetModule(
        **{**dict(model.hparams), "fmap": {"name": "lstsq"}, "loss": {"name": "fmap_sup"}}
    )
    with pytest.raises(ConfigError, match="soft map"):
        check_adaptable(lstsq)


def _eval_cfg(ckpt, folder, *overrides):
    extra = ("progress=false", f"ckpt_path={ckpt}", "n_color_pairs=0", *overrides)
    return generic_config("eval", folder.parent, folder.name, *extra)


def test_eval_refine_tta_writes_losses_and_times(tiny_ckpt, make_dataset, tmp_path):
    from rfmnet.cli.evaluate import run_evaluation

    folder = make_dataset("TTA", n_shapes=3, subdivisions=3)
    plain = run_evaluation(_eval_cfg(tiny_ckpt, folder), tmp_path / "plain", overrides=["data=x"])
    out = tmp_path / "tta"
    summary = run_evaluation(
        _eval_cfg(tiny_ckpt, folder, "refine=tta", "tta.steps=2", "tta.then=zoomout"),
        out,
        overrides=["data=x"],
    )
    assert summary["method"] == "rfmnet+tta+zoomout" and plain["method"] == "rfmnet"
    assert summary["tta"]["steps"] == 2 and summary["tta"]["then"] == "zoomout"
    assert summary["tta_s_per_pair"] > 0 and summary["tta_loss_first"] > 0
    assert json.loads((out / "summary.json").read_text()) == summary
    with open(out / "tta_losses.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6 * 2  # 6 ordered pairs, 2 steps each
    assert {r["step"] for r in rows} == {"0", "1"}
    # one adaptation on the whole set
    summary = run_evaluation(
        _eval_cfg(tiny_ckpt, folder, "refine=tta", "tta.steps=3", "tta.scope=set"),
        tmp_path / "set",
        overrides=["data=x"],
    )
    with open(tmp_path / "set" / "tta_losses.csv", newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 3
    assert summary["n_pairs"] == 6
    with pytest.raises(ConfigError, match="refine="):
        run_evaluation(_eval_cfg(tiny_ckpt, folder, "refine=icp"), tmp_path / "bad")
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("eval", overrides=["baseline=gt", "refine=tta"])
    with pytest.raises(ConfigError, match="ckpt_path"):
        run_evaluation(cfg, tmp_path / "bad2")
