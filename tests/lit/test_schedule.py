"""The learning-rate schedule (``optim.schedule``): a constant rate by default (the paper), a
cosine from ``lr`` to ``final_lr_ratio * lr`` over the run's steps, stepped with the optimizer
under manual optimization, saved in the checkpoint and checked before any work."""

from __future__ import annotations

import math

import pytest
from configs import tiny_train_config
from synthdata import write_dataset

from rfmnet.errors import ConfigError
from rfmnet.lit.checkpoint_io import read_checkpoint
from rfmnet.lit.optim import check_schedule, lr_factor, schedule_length


def test_cosine_goes_from_one_to_the_final_ratio_and_holds():
    assert lr_factor(0, 10, 0.01) == 1.0
    assert lr_factor(5, 10, 0.01) == pytest.approx(0.505)  # halfway: the mean
    assert lr_factor(10, 10, 0.01) == pytest.approx(0.01)
    assert lr_factor(25, 10, 0.01) == pytest.approx(0.01)  # held after the end
    values = [lr_factor(s, 10, 0.1) for s in range(11)]
    assert all(a > b for a, b in zip(values, values[1:], strict=False))
    assert values[3] == pytest.approx(0.1 + 0.9 * 0.5 * (1 + math.cos(math.pi * 0.3)))


@pytest.mark.parametrize(
    "schedule,steps,ratio,match",
    [
        ("linear", 10, 0.01, "optim.schedule='linear': use null"),
        ("cosine", None, 0.01, "needs a length"),
        ("cosine", 0, 0.01, "needs a length"),
        ("cosine", 10, 0.0, "final_lr_ratio=0.0"),
        ("cosine", 10, 1.5, "final_lr_ratio=1.5"),
    ],
)
def test_bad_schedules_are_config_errors(schedule, steps, ratio, match):
    assert schedule_length(None, -1) is None and schedule_length(None, 40) == 40
    assert schedule_length(12, 40) == 12  # an explicit length wins
    with pytest.raises(ConfigError, match=match):
        check_schedule(schedule, steps, ratio)
    check_schedule(None, None, None)  # a constant rate needs nothing


def test_a_cosine_run_ends_at_the_final_rate_and_saves_its_schedule(tmp_path):
    from rfmnet.cli.train import run_training

    write_dataset(tmp_path, "TINY", n_shapes=4, subdivisions=2, split=(3, 1))
    cfg = tiny_train_config(
        tmp_path,
        "TINY",
        "data.val_split=none",
        f"data.cache_dir={tmp_path / 'cache'}",
        "trainer.max_steps=4",
        "optim.schedule=cosine",
        "optim.final_lr_ratio=0.1",
    )
    result = run_training(cfg, tmp_path / "run")
    ckpt = read_checkpoint(result["best_ckpt"])  # weights only: the schedule's state loads
    assert ckpt["global_step"] == 4
    lr = ckpt["optimizer_states"][0]["param_groups"][0]["lr"]
    assert lr == pytest.approx(1e-3 * 0.1)  # 4 of 4 steps: the final rate
    assert ckpt["lr_schedulers"][0]["last_epoch"] == 4


def test_a_schedule_without_a_length_fails_before_any_work(tmp_path):
    from rfmnet.cli.train import run_training

    cfg = tiny_train_config(tmp_path, "TINY", "optim.schedule=cosine", "trainer.max_steps=-1")
    with pytest.raises(ConfigError, match="needs a length"):
        run_training(cfg, tmp_path / "run")
    assert not (tmp_path / "run").exists()
