"""Soak test (slow): a few thousand training steps with memory that stays flat.

Run with ``make test-slow``; ``RFMNET_SOAK_STEPS`` sets the length (default 3000).
"""

from __future__ import annotations

import os
from pathlib import Path

import lightning as L
import pytest
from hydra import compose, initialize_config_dir
from lightning.pytorch.loggers import CSVLogger
from synthdata import write_dataset

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def _rss_mb() -> float:
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


class RSSRecorder(L.Callback):
    def __init__(self, every: int = 100):
        self.every, self.samples = every, []

    def on_train_batch_end(self, trainer, *args) -> None:
        if trainer.global_step % self.every == 0:
            self.samples.append((trainer.global_step, _rss_mb()))


@pytest.mark.slow
def test_long_training_keeps_memory_flat(tmp_path):
    from rfmnet.cli.builders import build_datamodule
    from rfmnet.cli.train import build_model

    steps = int(os.environ.get("RFMNET_SOAK_STEPS", "3000"))
    root = tmp_path / "data"
    write_dataset(root, "TINY", n_shapes=6, split=(4, 2))
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[
                "data=generic",
                f"data.root={root}",
                "data.name=TINY",
                "k=30",
                "data.progress=false",
                "data.n_workers=1",
                "data.max_val_pairs=2",
            ],
        )
    L.seed_everything(0)
    model = build_model(cfg)
    dm = build_datamodule(cfg.data)
    rss = RSSRecorder(every=max(steps // 30, 10))
    trainer = L.Trainer(
        max_steps=steps,
        max_epochs=-1,
        val_check_interval=max(steps // 5, 1),
        check_val_every_n_epoch=None,
        callbacks=[rss],
        logger=CSVLogger(tmp_path, name="csv"),
        enable_checkpointing=False,
        enable_progress_bar=False,
        num_sanity_val_steps=0,
        log_every_n_steps=1,
    )
    trainer.fit(model, datamodule=dm)
    assert trainer.global_step == steps
    assert model.n_skipped == 0
    samples = [mb for step, mb in rss.samples if step >= steps // 5]  # after warm-up
    growth = samples[-1] - min(samples)
    assert growth < 100, f"RSS grew by {growth:.0f} MB over the run: {rss.samples}"
