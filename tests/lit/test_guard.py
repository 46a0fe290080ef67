"""``NonFiniteGuard``: a NaN/Inf loss or gradient never reaches the weights (CPU, no trainer)."""

from __future__ import annotations

import logging

import pytest
import torch
from torch import nn

from rfmnet.errors import ConfigError
from rfmnet.lit.guard import NonFiniteError, NonFiniteGuard


class _Module:
    """What the guard uses of a LightningModule: parameters, backward, step count, ``log``."""

    def __init__(self):
        torch.manual_seed(0)
        self.net = nn.Linear(3, 1)
        self.device = torch.device("cpu")
        self.global_step = 7
        self._trainer = None
        self.logged: dict[str, float] = {}

    def parameters(self):
        return self.net.parameters()

    def manual_backward(self, loss):
        loss.backward()

    def log(self, name, value, **kw):
        self.logged[name] = value


class _Opt:
    """A Lightning optimizer's surface: ``zero_grad``, ``step`` and the wrapped ``optimizer``."""

    def __init__(self, module: _Module, **kw):
        self.optimizer = torch.optim.Adam(module.parameters(), lr=0.1, **kw)

    def zero_grad(self, set_to_none=True):
        self.optimizer.zero_grad(set_to_none=set_to_none)

    def step(self):
        self.optimizer.step()


def _loss(module: _Module, kind: str) -> torch.Tensor:
    out = module.net(torch.ones(1, 3)).sum()
    if kind == "loss":
        return out * float("nan")
    if kind == "gradient":  # finite value, NaN gradient: d sqrt(w * 0) / dw = 0 * inf
        return torch.sqrt(module.net.weight.sum() * 0.0) + out.detach()
    return out**2


def _weights(module: _Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


@pytest.mark.parametrize("check", ["eager", "deferred"])
def test_finite_steps_step_and_non_finite_ones_leave_the_weights(check, caplog):
    module, guard = _Module(), NonFiniteGuard("skip", check)
    opt = _Opt(module, **guard.optimizer_options(module.device))
    assert guard.deferred(module.device) == (check == "deferred")
    before = _weights(module)
    assert guard.step(module, opt, _loss(module, "finite"), "a -> b")
    guard.resolve_pending(module)
    after = _weights(module)
    assert all(not torch.equal(a, b) for a, b in zip(before, after, strict=True))
    with caplog.at_level(logging.WARNING):
        for kind in ("loss", "gradient"):
            stepped = guard.step(module, opt, _loss(module, kind), f"{kind} -> pair")
            assert stepped == (check == "deferred")  # the device skips a deferred step
            guard.resolve_pending(module, in_step=True)
    assert all(torch.equal(a, b) for a, b in zip(after, _weights(module), strict=True))
    assert guard.n_skipped == 2 and module.logged["train/skipped_steps"] == 2.0
    messages = [r.getMessage() for r in caplog.records]
    assert any("on pair loss -> pair at step 7" in m for m in messages)


def test_policy_raise_and_too_many_skips_in_a_row_stop():
    module = _Module()
    guard = NonFiniteGuard("raise", "eager")
    with pytest.raises(NonFiniteError, match="non-finite loss on pair p at step 7.*=raise"):
        guard.step(module, _Opt(module), _loss(module, "loss"), "p")
    guard = NonFiniteGuard("skip", "eager", max_skips_in_a_row=3)
    opt = _Opt(module)
    for _ in range(2):
        assert not guard.step(module, opt, _loss(module, "loss"), "p")
    assert guard.step(module, opt, _loss(module, "finite"), "p")  # a finite step resets the run
    for _ in range(2):
        guard.step(module, opt, _loss(module, "loss"), "p")
    with pytest.raises(NonFiniteError, match="3 non-finite steps in a row"):
        guard.step(module, opt, _loss(module, "loss"), "p")


def test_settings_are_checked_and_auto_defers_only_on_a_gpu():
    with pytest.raises(ConfigError, match="nonfinite_policy='ignore'"):
        NonFiniteGuard("ignore")
    with pytest.raises(ConfigError, match="nonfinite_check='lazy'"):
        NonFiniteGuard("skip", "lazy")
    guard = NonFiniteGuard()
    assert not guard.deferred(torch.device("cpu")) and guard.deferred(torch.device("cuda"))
    assert guard.optimizer_options(torch.device("cpu")) == {}
    assert guard.optimizer_options(torch.device("cuda")) == {"fused": True}
    opt = torch.optim.Adam(nn.Linear(2, 2).parameters(), foreach=True)
    NonFiniteGuard("skip", "deferred").prepare_optimizers([opt], torch.device("cpu"))
    assert all(g["fused"] and not g["foreach"] for g in opt.param_groups)
