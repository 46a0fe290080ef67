"""``RFMNetModule``: what it takes from the backbone, the loss, the geometry and the data."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from torch import nn

from rfmnet.backbones import BACKBONES
from rfmnet.errors import ConfigError
from rfmnet.geometry.descriptors import DESCRIPTOR_DIMS
from rfmnet.lit.module import RFMNetModule

SMALL = {"name": "diffusionnet", "width": 8, "n_blocks": 1, "out_channels": 8}


class _Recorder(nn.Module):
    """A backbone that records what it was called with."""

    required_fields: tuple[str, ...] = ("mass", "evals")

    def __init__(self, in_channels: int, reads: tuple[str, ...] | None = None):
        super().__init__()
        self.lin = nn.Linear(in_channels, 4)
        if reads is not None:
            self.required_fields = reads
        self.calls: list[tuple[torch.Tensor, dict]] = []

    def forward(self, x, **fields):
        self.calls.append((x, fields))
        return self.lin(x)


def _shape(v: int = 10, k: int = 6, feat: int = 16) -> dict:
    g = torch.Generator().manual_seed(v)
    return {
        "name": f"s{v}",
        "feat": torch.randn(v, feat, generator=g),
        "mass": torch.full((v,), 1.0 / v),
        "evals": torch.linspace(0, 1, k),
        "evecs": torch.linalg.qr(torch.randn(v, k, generator=g))[0],
        "gradX": None,
        "gradY": None,
    }


def test_features_pass_exactly_the_backbones_required_fields(monkeypatch):
    monkeypatch.setitem(BACKBONES, "recorder", _Recorder)
    model = RFMNetModule({"name": "recorder"}, {"name": "lstsq"}, {"name": "fmap_sup"}, k=4)
    shape = _shape()
    model.features(shape)
    x, fields = model.backbone.calls[-1]
    assert x is shape["feat"]
    assert set(fields) == {"mass", "evals"}
    assert fields["mass"] is shape["mass"] and fields["evals"] is shape["evals"]


def test_a_backbone_reading_a_field_the_data_lacks_fails_at_construction(monkeypatch):
    monkeypatch.setitem(BACKBONES, "recorder", _Recorder)
    with pytest.raises(ConfigError, match=r"reads the shape fields \['normals'\]"):
        RFMNetModule(
            {"name": "recorder", "reads": ("mass", "normals")},
            {"name": "lstsq"},
            {"name": "fmap_sup"},
        )


def test_a_backbone_must_declare_the_fields_it_reads(monkeypatch):
    class Silent(nn.Linear):
        def __init__(self, in_channels: int):
            super().__init__(in_channels, 4)

    monkeypatch.setitem(BACKBONES, "silent", Silent)
    with pytest.raises(ConfigError, match="declares no required_fields"):
        RFMNetModule({"name": "silent"}, {"name": "lstsq"}, {"name": "fmap_sup"})


@pytest.mark.parametrize("feature", sorted(DESCRIPTOR_DIMS))
def test_input_channels_come_from_the_geometry_table(feature):
    bb = {**SMALL, "input_features": feature}
    model = RFMNetModule(bb, {"name": "lstsq"}, {"name": "fmap_sup"}, k=4)
    assert model.backbone.in_channels == DESCRIPTOR_DIMS[feature]


def test_an_unknown_input_descriptor_is_a_config_error():
    with pytest.raises(ConfigError, match="input_features='sihks'"):
        RFMNetModule({**SMALL, "input_features": "sihks"}, {"name": "lstsq"}, {"name": "fmap_sup"})


@pytest.mark.parametrize("w_bij", [0.0, 1.0])
def test_the_reversed_map_is_computed_only_when_the_loss_needs_it(monkeypatch, w_bij):
    monkeypatch.setitem(BACKBONES, "recorder", _Recorder)
    loss = {"name": "unsup", "w_bij": w_bij}
    model = RFMNetModule({"name": "recorder"}, {"name": "ot"}, loss, k=4)
    calls = []
    real = model.fmap.forward
    model.fmap.forward = lambda *a, **kw: calls.append(a) or real(*a, **kw)
    batch = {"x": _shape(10), "y": _shape(12)}
    out, fx, fy, spec_x, spec_y = model(batch)
    _, parts = model.compute_loss(batch, out, fx, fy, spec_x, spec_y)
    assert len(calls) == 1 + (w_bij > 0)
    assert ("bij" in parts) == (w_bij > 0)
    assert calls[0][2] is spec_x and calls[0][3] is spec_y
    assert (spec_x.k, spec_y.k) == (4, 4)  # truncated to the model's k
    if w_bij:  # the reversed pair: features and spectra of y first
        assert calls[1][0] is fy and calls[1][1] is fx
        assert calls[1][2] is spec_y and calls[1][3] is spec_x
        assert spec_y.mass is batch["y"]["mass"] and spec_x.mass is batch["x"]["mass"]


def test_geodesic_rows_come_from_the_data_module():
    model = RFMNetModule(SMALL, {"name": "ot"}, {"name": "fmnet_sup"}, k=4)
    with pytest.raises(ConfigError, match=r"needs \['geo_rows'\].*datamodule="):
        model._with_loss_inputs({"x": _shape(), "y": _shape()})
    plain = RFMNetModule(SMALL, {"name": "ot"}, {"name": "unsup", "w_bij": 1.0}, k=4)
    batch = {"x": _shape(), "y": _shape()}
    assert plain._with_loss_inputs(batch) is batch  # the reversed map is the module's own


def test_the_guard_settings_stay_readable_on_the_module():
    model = RFMNetModule(SMALL, {"name": "ot"}, {"name": "unsup"}, nonfinite_policy="skip")
    assert model.n_skipped == 0 and model.nonfinite_policy == "skip"
    model.nonfinite_policy = "raise"
    assert model.guard.policy == "raise"
    assert model.hparams["nonfinite_policy"] == "skip"  # the checkpoint keeps the argument


def test_fmnet_sup_trains_on_a_seeded_subset_of_the_ground_truth_rows(tmp_path, monkeypatch):
    """More ground-truth rows than the cap: the data module cuts both sides' rows to the subset
    seeded by the step, so the loss sees rows and distances that agree."""
    from hydra import compose, initialize_config_dir
    from synthdata import write_dataset

    import rfmnet.data.datamodule as datamodule
    from rfmnet.cli.train import run_training
    from rfmnet.data.pairs import add_geo_rows

    seen = []

    def capped(batch, target, max_rows=100, seed=0):
        seen.append(seed)
        out = add_geo_rows(batch, target, max_rows=100, seed=seed)
        assert len(out["x"]["corres"]) == len(out["y"]["corres"]) == len(out["y"]["geo_rows"])
        return out

    monkeypatch.setattr(datamodule, "add_geo_rows", capped)
    root = tmp_path / "data"
    write_dataset(root, "TINY", n_shapes=3, split=(2, 1))  # 642 vertices, every row valid
    conf = str(Path(__file__).resolve().parents[2] / "conf")
    with initialize_config_dir(config_dir=conf, version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[
                "data=generic",
                f"data.root={root}",
                "data.name=TINY",
                "debug=tiny",
                "data.n_workers=1",
                "loss=fmnet_sup",
            ],
        )
    result = run_training(cfg, tmp_path / "run")
    assert seen == [0, 1]  # the global step of each of the two steps
    assert Path(result["best_ckpt"]).exists()
