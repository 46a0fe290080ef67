"""``train.py`` prints every log line once, no litlogger tip and no warning per checkpoint."""

from __future__ import annotations

import collections
import logging
import re
import subprocess
import sys
from pathlib import Path

from synthdata import write_dataset

from rfmnet.cli.hydra_logging import TIP_PREFIX, DropLightningTip

REPO = Path(__file__).resolve().parents[1]
HYDRA_LINE = re.compile(r"^\[[^\]]+\]\[(?P<name>[^\]]+)\]\[(?P<level>\w+)\] - (?P<msg>.*)$")


def test_train_prints_each_info_line_once_without_tip_or_checkpoint_warning(tmp_path):
    root = tmp_path / "data"
    write_dataset(root, "TINY", n_shapes=4, subdivisions=2, split=(2, 2))
    run = tmp_path / "run"
    cmd = [
        sys.executable,
        "train.py",
        "data=generic",
        f"data.root={root}",
        "data.name=TINY",
        "debug=tiny",
        "data.n_workers=1",
        f"paths.cache_dir={tmp_path / 'cache'}",
        "callbacks.periodic.every_n_train_steps=1",  # a periodic checkpoint at every step
        f"hydra.run.dir={run}",
    ]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = (proc.stdout + proc.stderr).splitlines()
    # Lightning's own handler ("INFO: ...") is gone, its records come once through Hydra's
    assert not [s for s in lines if s.startswith("INFO: ")]
    infos = [m["msg"] for s in lines if (m := HYDRA_LINE.match(s)) and m["level"] == "INFO"]
    twice = [msg for msg, n in collections.Counter(infos).items() if n > 1]
    assert not twice, twice
    lightning = [m for s in lines if (m := HYDRA_LINE.match(s)) and "lightning" in m["name"]]
    assert any("max_steps=2" in m["msg"] for m in lightning)  # not lost: once on the console
    log_file = (run / "train.log").read_text()
    assert log_file.count("`Trainer.fit` stopped") == 1  # and once in the run's log
    assert "litlogger" not in proc.stdout + proc.stderr
    assert "Using ModelCheckpoint with manual optimization" not in proc.stderr
    assert (run / "checkpoints" / "last.ckpt").exists()


def test_the_tip_filter_drops_only_the_tip():
    def record(msg):
        return logging.LogRecord("lightning.pytorch", logging.INFO, __file__, 1, msg, (), None)

    f = DropLightningTip()
    assert not f.filter(record(TIP_PREFIX + " and experiment tracking, try installing ..."))
    assert f.filter(record("GPU available: False, used: False"))
