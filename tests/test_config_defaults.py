"""Defaults that one config choice implies for another: ``fmap=lstsq`` picks a loss it can train.

Eq. (2) gives no soft map P, so Eq. (7) (``loss=unsup``, the default) cannot train it; the paper
pairs it with the supervised ``||C - C_gt||^2`` (Tables 6 and 7), which ``conf/fmap/lstsq.yaml``
selects unless the command line or an experiment file names a loss.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from rfmnet.errors import ConfigError

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def _choice(*overrides: str) -> tuple[str, str]:
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("train", overrides=list(overrides))
    return cfg.fmap.name, cfg.loss.name


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [
        ((), ("wavelet", "unsup")),  # the default run keeps Eq. (7)
        (("fmap=ot",), ("ot", "unsup")),
        (("fmap=lstsq",), ("lstsq", "fmap_sup")),  # README: python train.py fmap=lstsq k=64
        (("fmap=lstsq", "k=64"), ("lstsq", "fmap_sup")),
        (("fmap=lstsq", "loss=fmnet_sup"), ("lstsq", "fmnet_sup")),  # a loss given wins
        (("loss=fmnet_sup", "fmap=lstsq"), ("lstsq", "fmnet_sup")),
        (("fmap=lstsq", "loss=unsup"), ("lstsq", "unsup")),  # even a wrong one (it then fails)
        (("experiment=table7_dn_lstsq_sup",), ("lstsq", "fmap_sup")),
        (("experiment=table6_eq2_k64",), ("lstsq", "fmap_sup")),
        (("experiment=table7_dn_wavelet_unsup",), ("wavelet", "unsup")),
    ],
)
def test_fmap_lstsq_selects_the_supervised_loss_unless_one_is_given(overrides, expected):
    assert _choice(*overrides) == expected


def test_lstsq_with_the_unsupervised_loss_is_one_config_error_naming_the_fix(tmp_path):
    from rfmnet.cli.train import build_model

    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("train", overrides=["fmap=lstsq", "loss=unsup", "k=16"])
    with pytest.raises(ConfigError, match=r"fmap=lstsq.*loss=fmap_sup") as err:
        build_model(cfg)
    assert "\n" not in str(err.value)
