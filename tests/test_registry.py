"""One registry mechanism for the config choices: backbones, fmap blocks, losses, optimizers."""

from __future__ import annotations

import sys

import pytest
import torch
from torch import nn

from rfmnet.backbones import BACKBONES, build_backbone
from rfmnet.errors import ConfigError
from rfmnet.fmap import FMAP_REGISTRY
from rfmnet.lit.optim import OPTIMIZERS, build_optimizer
from rfmnet.losses import LOSSES, FmapLoss
from rfmnet.registry import Registry


class _Toy(nn.Module):
    """A throwaway backbone: one linear layer, reads no shape field."""

    required_fields: tuple[str, ...] = ()

    def __init__(self, in_channels: int, out_channels: int = 4) -> None:
        super().__init__()
        self.lin = nn.Linear(in_channels, out_channels)

    def forward(self, x: torch.Tensor, **fields: torch.Tensor) -> torch.Tensor:
        return self.lin(x)


@pytest.fixture
def toy_backbone():
    """``_Toy`` registered as the backbone ``toynet`` for one test, removed afterwards."""
    BACKBONES.register("toynet")(_Toy)
    yield _Toy
    del BACKBONES["toynet"]


def test_a_decorated_backbone_builds_by_name_and_the_errors_name_the_fix(toy_backbone):
    net = build_backbone("ToyNet", in_channels=3, out_channels=2)  # names are case-insensitive
    assert isinstance(net, toy_backbone) and net(torch.zeros(5, 3)).shape == (5, 2)
    with pytest.raises(ConfigError, match=r"unknown backbone 'pointnet'; valid choices: .*toynet"):
        build_backbone("pointnet")
    with pytest.raises(ConfigError, match="'toynet' does not take widht; it accepts in_channels"):
        build_backbone("toynet", in_channels=3, widht=8)
    with pytest.raises(ConfigError, match="'toynet' needs in_channels; it accepts in_channels"):
        build_backbone("toynet")
    with pytest.raises(ConfigError, match="registered twice"):
        BACKBONES.register("TOYNET")(nn.Identity)


def test_the_fixture_leaves_the_registry_as_it_was():
    assert "toynet" not in BACKBONES and {"diffusionnet", "resmlp"} <= set(BACKBONES)


def test_a_fresh_registry_checks_arguments_through_kwargs_of_subclasses():
    reg = Registry("widget")

    @reg.register("base")
    class Base:
        def __init__(self, a: int, b: int = 2) -> None:
            self.a, self.b = a, b

    @reg.register("child")
    class Child(Base):
        def __init__(self, c: int = 3, **kwargs: int) -> None:
            super().__init__(**kwargs)
            self.c = c

    assert reg.names() == ["base", "child"] and "Base" not in reg  # case-sensitive by default
    assert reg.build("child", a=1, c=4).c == 4
    with pytest.raises(ConfigError, match="widget 'child' does not take d; it accepts c, a, b"):
        reg.build("child", a=1, d=0)
    with pytest.raises(ConfigError, match="widget 'child' needs a"):
        reg.build("child")
    with pytest.raises(ConfigError, match="unknown widget 'Base'; valid choices: base, child"):
        reg.build("Base")


def test_a_registry_imports_the_modules_of_its_package_on_first_use(tmp_path, monkeypatch):
    pkg = tmp_path / "plugins_for_test"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("from rfmnet.registry import Registry\nREG = Registry('x')\n")
    (pkg / "mine.py").write_text(
        "from plugins_for_test import REG\n\n@REG.register('mine')\nclass Mine:\n    pass\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    reg = Registry("plugin", package="plugins_for_test")
    import plugins_for_test

    monkeypatch.setattr(plugins_for_test, "REG", reg)  # the module registers into this one
    try:
        assert "plugins_for_test.mine" not in sys.modules
        assert reg.names() == ["mine"] and "plugins_for_test.mine" in sys.modules
    finally:
        for name in ("plugins_for_test", "plugins_for_test.mine"):
            sys.modules.pop(name, None)


def test_the_builtin_choices_are_registered():
    assert FMAP_REGISTRY.names() == ["lstsq", "ot", "wavelet"]
    assert [n for n in FMAP_REGISTRY if FMAP_REGISTRY[n].gives_soft_map] == ["ot", "wavelet"]
    assert LOSSES.names() == ["unsup", "fmap_sup", "fmnet_sup"]
    assert all(issubclass(LOSSES[name], FmapLoss) for name in LOSSES)
    assert {"adam", "adamw", "sgd"} <= set(OPTIMIZERS)


def test_the_optimizer_registry_builds_torch_optimizers():
    params = list(nn.Linear(2, 2).parameters())
    opt = build_optimizer("adam", params, lr=0.01, weight_decay=0.0)
    assert type(opt) is torch.optim.Adam and opt.param_groups[0]["lr"] == 0.01
    assert type(build_optimizer("sgd", params, lr=0.1, momentum=0.9)) is torch.optim.SGD
    with pytest.raises(ConfigError, match="unknown optimizer 'lbfgs'; valid choices: adam"):
        build_optimizer("lbfgs", params)
    with pytest.raises(ConfigError, match="'adam' does not take momentum; it accepts lr, betas"):
        build_optimizer("adam", params, lr=0.01, momentum=0.9)


@pytest.mark.parametrize(("name", "cls"), [("adam", torch.optim.Adam), ("sgd", torch.optim.SGD)])
def test_the_module_builds_the_configured_optimizer(name, cls):
    from rfmnet.lit.module import RFMNetModule

    backbone = {"name": "resmlp", "input_features": "shot", "width": 8, "n_blocks": 1}
    optim = {"name": name, "lr": 0.02, "weight_decay": 0.0}
    model = RFMNetModule(backbone, {"name": "lstsq"}, {"name": "fmap_sup"}, optim=optim)
    opt = model.configure_optimizers()
    assert type(opt) is cls and opt.param_groups[0]["lr"] == 0.02
    model.optim_cfg = {"name": "rmsprop"}
    with pytest.raises(ConfigError, match="unknown optimizer 'rmsprop'"):
        model.configure_optimizers()
