"""Runs are never lost: SIGKILL + resume, atomic checkpoints, determinism."""

from __future__ import annotations

import csv
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from synthdata import write_dataset

REPO = Path(__file__).resolve().parents[1]


def _train_cmd(root: Path, run: Path, *extra: str) -> list[str]:
    return [
        sys.executable,
        "train.py",
        "data=generic",
        f"data.root={root}",
        "data.name=TINY",
        "debug=tiny",
        "data.n_workers=1",
        "callbacks.periodic.every_n_train_steps=1",
        "trainer.max_epochs=1000",
        "trainer.val_check_interval=1000",
        "trainer.limit_val_batches=0",
        f"hydra.run.dir={run}",
        *extra,
    ]


def _losses(run: Path) -> list[float]:
    with open(run / "csv" / "metrics.csv") as fh:
        return [float(r["train/loss"]) for r in csv.DictReader(fh) if r.get("train/loss")]


def _steps_and_losses(run: Path) -> list[tuple[int, float]]:
    with open(run / "csv" / "metrics.csv") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("train/loss")]
    return [(int(r["step"]), float(r["train/loss"])) for r in rows]


def test_sigkill_mid_training_then_resume_continues_from_last_checkpoint(tmp_path):
    root = tmp_path / "data"
    write_dataset(root, "TINY", n_shapes=4, split=(3, 1))
    run = tmp_path / "run"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        _train_cmd(root, run, "trainer.max_steps=100000"),
        cwd=REPO,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    last = run / "checkpoints" / "last.ckpt"
    try:
        deadline = time.time() + 300
        step = 0
        while time.time() < deadline and step < 4:
            time.sleep(0.5)
            if last.exists():
                try:
                    step = torch.load(last, map_location="cpu", weights_only=False)["global_step"]
                except Exception:  # pragma: no cover - must not happen: writes are atomic
                    pytest.fail("last.ckpt was unreadable while the run was writing it")
        assert step >= 4, "training did not reach 4 steps in time"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    killed = torch.load(last, map_location="cpu", weights_only=False)  # still readable
    target = killed["global_step"] + 3
    resume = subprocess.run(
        _train_cmd(root, run, f"trainer.max_steps={target}", "ckpt_path=last"),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert resume.returncode == 0, resume.stderr[-3000:]
    final = torch.load(last, map_location="cpu", weights_only=False)
    assert final["global_step"] == target
    assert final["optimizer_states"][0]["state"], "optimizer state was not restored"
    assert final["hyper_parameters"]["config"]["data"]["name"] == "TINY"
    # the same run: the loss of the uninterrupted run at every step (RNG states and the
    # sampler's position restored), and metrics.csv kept the rows logged before the kill
    straight = tmp_path / "straight"
    out = subprocess.run(
        _train_cmd(root, straight, f"trainer.max_steps={target}"),
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    resumed, uninterrupted = _steps_and_losses(run), _steps_and_losses(straight)
    assert [s for s, _ in resumed] == list(range(target))
    assert [s for s, _ in resumed] == [s for s, _ in uninterrupted]
    diff = max(abs(a - b) for (_, a), (_, b) in zip(resumed, uninterrupted, strict=True))
    assert diff <= 1e-6, f"resumed loss curve differs by {diff:g}"


def test_resume_from_missing_last_checkpoint_says_how(tmp_path):
    from rfmnet.cli.checkpoints import find_checkpoint
    from rfmnet.errors import ConfigError

    with pytest.raises(ConfigError, match="hydra.run.dir"):
        find_checkpoint("last", tmp_path)


def test_same_seed_gives_the_same_loss_curve(tmp_path):
    root = tmp_path / "data"
    write_dataset(root, "TINY", n_shapes=3, split=(3, 0))
    (root / "TINY" / "test.txt").write_text("shape_000\nshape_001\n")
    curves = []
    for r in ("a", "b"):
        run = tmp_path / r
        cmd = _train_cmd(
            root,
            run,
            "trainer.max_steps=4",
            "trainer.deterministic=true",
            "data.test_in_train=true",
        )
        out = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
        assert out.returncode == 0, out.stderr[-3000:]
        curves.append(_losses(run))
    assert len(curves[0]) == 4
    assert curves[0] == pytest.approx(curves[1], rel=1e-5)


def test_atomic_checkpoint_io_never_leaves_a_partial_file(tmp_path, monkeypatch):
    from rfmnet.lit.checkpoint_io import AtomicCheckpointIO

    io = AtomicCheckpointIO()
    path = tmp_path / "last.ckpt"
    io.save_checkpoint({"global_step": 1}, path)

    def crash(obj, fh, *a, **k):
        fh.write(b"partial")
        raise KeyboardInterrupt  # a kill during the save

    monkeypatch.setattr(torch, "save", crash)
    with pytest.raises(KeyboardInterrupt):
        io.save_checkpoint({"global_step": 2}, path)
    monkeypatch.undo()
    assert torch.load(path, weights_only=False)["global_step"] == 1
    assert not list(tmp_path.glob(".*.tmp"))


def test_atomic_checkpoint_io_follows_the_umask(tmp_path):
    from rfmnet.lit.checkpoint_io import AtomicCheckpointIO

    path = tmp_path / "last.ckpt"
    old = os.umask(0o022)
    try:
        AtomicCheckpointIO().save_checkpoint({"global_step": 1}, path)
    finally:
        os.umask(old)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~0o022  # 0o644, not mkstemp's 0o600
    assert torch.load(path, weights_only=False)["global_step"] == 1
