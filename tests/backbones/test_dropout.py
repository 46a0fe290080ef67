"""FastDropout: the distribution and scaling of nn.Dropout, from cheaper random generators."""

import pytest
import torch

from rfmnet.backbones.dropout import FastDropout, dropout_mask, fast_dropout
from rfmnet.errors import ConfigError


@pytest.mark.parametrize("p", [0.5, 0.2, 0.8])
def test_mask_keeps_one_minus_p_independently(p):
    torch.manual_seed(0)
    mask = dropout_mask(torch.empty(400, 250), p).float()
    n = mask.numel()
    assert mask.shape == (400, 250)
    assert abs(mask.mean().item() - (1 - p)) < 4 * (p * (1 - p) / n) ** 0.5
    # no structure along either axis (the p = 0.5 path unpacks 32 bits per random word)
    cols, rows = mask.mean(0), mask.mean(1)
    assert cols.std().item() < 2 * (p * (1 - p) / 400) ** 0.5
    assert rows.std().item() < 2 * (p * (1 - p) / 250) ** 0.5
    # neighbouring entries (bits of one word) are uncorrelated
    flat = mask.flatten() - (1 - p)
    assert abs((flat[1:] * flat[:-1]).mean().item()) < 4 * p * (1 - p) / n**0.5


def test_scaling_gradient_and_eval_mode():
    torch.manual_seed(1)
    x = torch.randn(1000, 64, requires_grad=True)
    y = fast_dropout(x, 0.5)
    kept = y != 0
    assert torch.allclose(y[kept], 2.0 * x[kept])
    y.sum().backward()
    assert torch.equal(x.grad, 2.0 * kept.float())
    module = FastDropout(0.3).eval()
    assert module(x) is x
    assert fast_dropout(x, 0.0) is x


def test_expectation_matches_nn_dropout():
    x = torch.randn(2000, 32)
    torch.manual_seed(2)
    ratio = torch.stack([fast_dropout(x, 0.3) for _ in range(200)]).mean(0) / x
    # E[dropout(x)] = x; the mean of 200 draws of mask / (1 - p) has std sqrt(p / (1 - p) / 200)
    assert abs(ratio.mean().item() - 1.0) < 0.005
    assert abs(ratio.std().item() / (0.3 / 0.7 / 200) ** 0.5 - 1.0) < 0.05
    torch.manual_seed(3)
    a = fast_dropout(x, 0.5)
    torch.manual_seed(3)
    assert torch.equal(a, fast_dropout(x, 0.5))  # seeded


def test_rejects_bad_probability():
    with pytest.raises(ConfigError, match=r"\[0, 1\)"):
        FastDropout(1.0)
