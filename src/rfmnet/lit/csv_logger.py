"""``CSVLogger`` that keeps the log of a resumed run.

Lightning's ``CSVLogger`` deletes ``metrics.csv`` when its folder is not empty, so every resume
wiped the rows logged before the kill (and the report's best validation figure no longer matched
the best checkpoint). This one appends: on a resume from step ``s`` it keeps the rows logged
before ``s`` (those after it were logged by the killed process after its last checkpoint and
are logged again by the resumed one), rewrites that file atomically, and appends from there.
"""

from __future__ import annotations

import csv
import io
import os

from lightning.fabric.utilities.cloud_io import get_filesystem
from lightning.pytorch.loggers import CSVLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter

from rfmnet.atomic import atomic_write_text


class ResumableCSVLogger(CSVLogger):
    """``CSVLogger`` (same arguments) whose ``metrics.csv`` survives resumes.

    ``resume_step``: set by ``train.py`` before training when it resumes a checkpoint of that
    global step; rows of steps ``>= resume_step`` are dropped, all earlier rows kept.
    """

    resume_step: int | None = None

    @property
    def experiment(self) -> ExperimentWriter:
        if self._experiment is None:
            self._fs = get_filesystem(self.root_dir)
            self._experiment = _AppendingWriter(self.log_dir, self.resume_step)
        return self._experiment


class _AppendingWriter(ExperimentWriter):
    def __init__(self, log_dir: str, resume_step: int | None) -> None:
        self._resume_step = resume_step
        super().__init__(log_dir)

    def _check_log_dir_exists(self) -> None:  # Lightning's deletes metrics.csv here
        path = self.metrics_file_path
        if not os.path.isfile(path):
            return
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            keys = list(reader.fieldnames or [])
            rows = list(reader)
        if self._resume_step is not None:
            rows = [r for r in rows if _step(r) < self._resume_step]
        self.metrics_keys = keys
        out = io.StringIO()
        writer = csv.DictWriter(out, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
        atomic_write_text(path, out.getvalue())


def _step(row: dict) -> float:
    try:
        return float(row.get("step") or 0)
    except ValueError:
        return 0.0
