"""Clean shutdown: SIGTERM / an error during preprocessing ends the worker processes.

``eval.py`` is killed while its two preprocessing workers compute (each shape takes seconds), and
no child process may outlive it: without ``rfmnet.runtime.clean_shutdown`` SIGTERM ends the parent
at once and its pool workers keep computing their queued shapes.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from synthdata import write_dataset

from rfmnet.errors import ShapeError
from rfmnet.geometry.cache import OperatorCache
from rfmnet.geometry.io import read_shape, write_off
from rfmnet.geometry.preprocess import PreprocessConfig, preprocess_files
from rfmnet.runtime import Terminated, clean_shutdown, terminate_executor

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")


def _children(pid: int) -> set[int]:
    """Live (not zombie) direct children of ``pid``, from /proc."""
    out = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            out.add(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _workers(pid: int) -> set[int]:
    """The multiprocessing workers among the children of ``pid`` (not its resource tracker)."""
    out = set()
    for child in _children(pid):
        try:
            cmd = Path(f"/proc/{child}/cmdline").read_bytes()
        except OSError:
            continue
        if b"spawn_main" in cmd:
            out.add(child)
    return out


def _slow_dataset(root: Path) -> Path:
    # 2,562-vertex shapes: seconds of preprocessing each, far longer than the shutdown may take
    return write_dataset(root, "SLOW", n_shapes=8, subdivisions=4)


def _default_sigint() -> None:  # a child of a background shell may inherit SIGINT ignored
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _kill_during_preprocessing(cmd: list[str], tmp_path: Path, sig: int = signal.SIGTERM) -> None:
    with open(tmp_path / "output.txt", "wb") as out:  # the child keeps its own descriptor
        proc = subprocess.Popen(
            cmd,
            cwd=REPO,
            stdout=out,
            stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
            preexec_fn=_default_sigint,
        )
    workers: set[int] = set()
    try:
        deadline = time.time() + 180
        while time.time() < deadline and len(workers) < 2 and proc.poll() is None:
            time.sleep(0.2)
            workers = _workers(proc.pid)
        err = (tmp_path / "output.txt").read_text()[-3000:]
        assert len(workers) == 2, f"the two preprocessing workers never started:\n{err}"
        time.sleep(1.5)  # the workers are computing now
        assert all(_alive(w) for w in workers), "a worker ended before the signal"
        proc.send_signal(sig)
        t0 = time.time()
        proc.wait(timeout=15)
        exited_s = time.time() - t0
        survivors = {w for w in workers if _alive(w)}
        while survivors and time.time() < t0 + 4:
            time.sleep(0.1)
            survivors = {w for w in workers if _alive(w)}
    finally:  # leave nothing running, whatever happened
        for pid in workers | (_workers(proc.pid) if proc.poll() is None else set()):
            if _alive(pid):
                with contextlib.suppress(OSError):
                    os.kill(pid, signal.SIGKILL)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    name = signal.Signals(sig).name
    assert not survivors, f"workers {sorted(survivors)} survived {name} of their parent"
    assert exited_s < 10, f"the parent took {exited_s:.1f} s to exit"
    assert proc.returncode != 0
    if sig == signal.SIGTERM:  # an exit, not a crash (Ctrl-C keeps Python's traceback)
        err = (tmp_path / "output.txt").read_text()
        assert "Traceback" not in err and "received SIGTERM" in err, err[-3000:]


def _eval_overrides(root: Path, tmp_path: Path) -> list[str]:
    return [
        "baseline=gt",
        "data=generic",
        f"data.root={root}",
        "data.name=SLOW",
        "data.n_workers=2",
        f"data.cache_dir={tmp_path / 'cache'}",  # empty: every shape is computed
        "data.progress=false",
        "progress=false",
    ]


def test_sigterm_of_eval_ends_its_preprocessing_workers(tmp_path):
    """Needs ``with clean_shutdown():`` around ``run_evaluation`` in ``eval.py``."""
    root = tmp_path / "data"
    _slow_dataset(root)
    cmd = [
        sys.executable,
        "eval.py",
        *_eval_overrides(root, tmp_path),
        f"hydra.run.dir={tmp_path / 'run'}",
    ]
    _kill_during_preprocessing(cmd, tmp_path)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_clean_shutdown_around_run_evaluation_ends_the_workers(tmp_path, sig):
    """The mechanism alone: ``run_evaluation`` of a composed config inside ``clean_shutdown``."""
    root = tmp_path / "data"
    _slow_dataset(root)
    script = textwrap.dedent(
        f"""
        from pathlib import Path
        from hydra import compose, initialize_config_dir
        from rfmnet.cli.evaluate import run_evaluation
        from rfmnet.runtime import clean_shutdown

        with initialize_config_dir(config_dir={str(REPO / "conf")!r}, version_base="1.3"):
            cfg = compose("eval", overrides={_eval_overrides(root, tmp_path)!r})
        with clean_shutdown():
            run_evaluation(cfg, Path({str(tmp_path / "run")!r}))
        """
    )
    _kill_during_preprocessing([sys.executable, "-c", script], tmp_path, sig)


# ---------------------------------------------------------------- in-process
def _sleep(seconds: float) -> None:
    time.sleep(seconds)


def test_clean_shutdown_turns_sigterm_into_an_exit_and_ends_children():
    before = signal.getsignal(signal.SIGTERM)
    ctx = multiprocessing.get_context("spawn")
    child = ctx.Process(target=_sleep, args=(60,))
    cleaned = []
    with pytest.raises(Terminated) as err, clean_shutdown():
        child.start()
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # interrupted by the signal
        finally:
            cleaned.append(True)
    assert cleaned == [True]  # finally blocks ran
    assert err.value.code == 128 + signal.SIGTERM and "SIGTERM" in str(err.value)
    assert not child.is_alive() and child.exitcode is not None
    assert signal.getsignal(signal.SIGTERM) is before


def test_clean_shutdown_ends_children_on_any_error_and_keeps_ignored_signals():
    ctx = multiprocessing.get_context("spawn")
    child = ctx.Process(target=_sleep, args=(60,))
    old = signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        with pytest.raises(ValueError), clean_shutdown():
            assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN  # stays ignored
            child.start()
            raise ValueError("boom")
        assert not child.is_alive()
    finally:
        signal.signal(signal.SIGTERM, old)


def test_terminate_executor_does_not_wait_for_running_jobs():
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn"))
    futures = [pool.submit(_sleep, 30) for _ in range(4)]
    deadline = time.time() + 60
    while time.time() < deadline and sum(f.running() for f in futures) < 2:
        time.sleep(0.1)
    t0 = time.time()
    terminate_executor(pool)
    pool.shutdown(wait=True)  # returns at once: nothing left to wait for
    assert time.time() - t0 < 10
    assert not multiprocessing.active_children()


def test_a_failing_shape_stops_the_other_workers(tmp_path):
    """The first shape is invalid: its error must not wait for the seven queued shapes."""
    folder = write_dataset(tmp_path, "D", n_shapes=8, subdivisions=3)
    paths = sorted((folder / "off").glob("*.off"))
    v, f = read_shape(paths[0])
    v[3] = np.nan
    write_off(paths[0], v, f)
    cache = OperatorCache(tmp_path / "cache")
    with pytest.raises(ShapeError, match="shape_000"):
        preprocess_files(paths, PreprocessConfig(k=20), cache, n_workers=2, progress=False)
    assert not multiprocessing.active_children()
    done = list((tmp_path / "cache").glob("*.npz"))
    # the pool's `with` block used to finish the running and queued shapes first (4 entries)
    assert len(done) <= 2, f"{len(done)} shapes were preprocessed after the error"


def test_the_humans_command_ends_its_workers_on_sigterm(tmp_path, monkeypatch):
    """``python -m rfmnet.data.humans`` runs the generator inside ``clean_shutdown`` (the
    generator itself is replaced by a stand-in that starts a worker and is then killed)."""
    from rfmnet.data.humans import __main__ as cli

    children = []

    def fake_ensure_humans(root, config, n_workers=None, progress=True):
        child = multiprocessing.get_context("spawn").Process(target=_sleep, args=(60,))
        child.start()
        children.append(child)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(10)  # interrupted
        raise AssertionError("SIGTERM did not interrupt the generator")

    monkeypatch.setattr(cli, "ensure_humans", fake_ensure_humans)
    with pytest.raises(Terminated):
        cli.main(["--root", str(tmp_path), "--small", "--quiet"])
    assert children and not children[0].is_alive()
