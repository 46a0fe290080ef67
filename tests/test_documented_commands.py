"""Every command in the shell blocks of README.md and docs/reproducing.md runs, on tiny data.

One test per documented command, named ``<doc>:<line>: <command>``:

1. ``doc_commands`` reads every fenced block whose language is bash / sh / shell / console /
   zsh, or none when it holds commands; it joins ``\\`` continuations, drops comments, and in a
   block with ``$`` prompts keeps only the prompted lines (the rest is output). A command in a
   table cell (``| ... | `python train.py ...` |``, the README's table of paper results) counts
   too, as a block of its own.
2. ``python train.py`` / ``python eval.py`` / ``python -m rfmnet...`` commands run. Their
   placeholders are replaced by what ``PLACEHOLDERS`` says (a data root, a checkpoint, a run
   folder, a sweep folder), benchmark splits shrink (``last:20`` -> ``last:2``), and the tiny
   overrides of ``TINY`` are appended for every key the command does not set itself. Every
   dataset a command reaches (named, or through an experiment file) is a tiny synthetic stand-in
   of the same layout (``STANDINS``) under one temporary data root.
3. A ``-m`` sweep runs as a real Hydra multirun of its first job (the first value of every
   swept key, the sweep file's ``hydra.sweeper.params`` included); each of its other methods
   (jobs up to the seed) is composed.
4. Commands run in this process through ``runpy`` (the script's own ``__main__`` block, Hydra
   and all, without the interpreter's start-up), except those in ``SUBPROCESS``, which run as
   real ``python`` processes.
5. A block is a script: a command runs after the commands above it in its block (each once), so
   ``python -m rfmnet.report multirun/<time>`` reads the sweep that the ``train.py -m`` above it
   wrote. A trained model or a run folder comes from one tiny ``python train.py`` run (``BASE``).

``make`` targets are not run (they install, lint or run this suite): their tests check that the
Makefile has them. A command fails its test when it exits non-zero, and when this file cannot run
it: an unknown program, a placeholder that ``PLACEHOLDERS`` lacks, a dataset without a stand-in.
Extend the tables then (or fix the docs), so a documented command cannot rot unnoticed.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import logging
import os
import re
import runpy
import shlex
import shutil
import subprocess
import sys
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from synthdata import write_dataset, write_partial_datasets

REPO = Path(__file__).resolve().parents[1]
CONF = REPO / "conf"
DOCS = ("README.md", "docs/reproducing.md")
SHELL_LANGUAGES = ("bash", "sh", "shell", "console", "zsh", "")
ENTRY_POINTS = ("train.py", "eval.py", "match.py")

# ----------------------------------------------------------------------------------- tables
#: The command whose run stands in for "a trained model" and "a run folder" (the README's first).
BASE = "python train.py"

#: Documented placeholder -> what the test puts there (a regex that must match a whole argument,
#: the replacement, and why). ``{root}``: the stand-ins' data root; ``{ckpt}``: ``last.ckpt`` of
#: the BASE run; ``{run}``: a fresh copy of the BASE run's folder; ``{sweep}``: the sweep folder
#: of the nearest ``train.py -m`` above the command in its block.
PLACEHOLDERS: list[tuple[str, str, str]] = [
    (r"ckpt_path=(\.\.\.|CKPT|outputs/.*\.ckpt)", "ckpt_path={ckpt}", "BASE's last.ckpt"),
    (r"hydra\.run\.dir=RUN", "hydra.run.dir={run}", "a copy of BASE's run folder"),
    (r"data\.(test_)?root=(PATH|ROOT|/path/to/\S+)", r"data.\1root={root}", "the stand-ins"),
    (r"data/MY_DATASET", "{root}/MY_DATASET", "the MY_DATASET stand-in"),
    (r"source\.(off|ply|obj)", "{root}/HUMANS/off/shape_000.off", "a user's shape file"),
    (r"target\.(off|ply|obj)", "{root}/HUMANS_cloud/off/shape_001.off", "a user's point cloud"),
    (r"multirun/\S+", "{sweep}", "the sweep of the train.py -m above"),
    # not a placeholder, a size: the stand-ins hold 2 training, 2 validation and 2 test shapes
    (r"(data\.\w*split)=(first|last):\d+", r"\1=\2:2", "stand-ins are small"),
]
#: what is left after the substitution and still looks like a placeholder (besides a last word
#: in capitals that is not a stand-in's name, such as PATH, RUN or DIR)
UNRESOLVED = re.compile(r"\.\.\.|<[^>]*>|/path/to|(^|=)(outputs|multirun)/")

#: Overrides appended to every command of a program unless the command sets the key itself.
TINY: dict[str, list[str]] = {
    "train.py": [
        "debug=tiny",
        "data.root={root}",
        "paths.cache_dir={cache}",
        "paths.output_dir={out}/outputs",
        "data.generate=null",
        "data.n_workers=1",
        "data.train_split=auto",
        "data.test_split=auto",
        "data.max_test_pairs=1",
        "torch_threads=1",  # many threads on a few shared cores are several times slower
        "trainer.accelerator=cpu",  # trainer=gpu keeps its schedule, runs on the CPU
    ],
    "eval.py": [
        "data.root={root}",
        "paths.cache_dir={cache}",
        "paths.output_dir={out}/outputs",
        "data.generate=null",
        "data.n_workers=1",
        "data.test_split=auto",
        "data.max_test_pairs=2",
        "data.progress=false",
        "progress=false",
        "k=16",  # a checkpoint's own k wins
        "zoomout.k_init=8",
        "zoomout.k_end=16",
        "n_color_pairs=1",
        "torch_threads=1",
    ],
}
TINY["match.py"] = [
    "ckpt_path={ckpt}",  # BASE's model (tests/test_match.py tests the shipped one)
    "paths.cache_dir={cache}",
    "paths.output_dir={out}/outputs",
    "torch_threads=1",
]
#: extra overrides of a resume (``ckpt_path=last``): continue two steps past BASE's end
RESUME = ["trainer.max_steps=4"]

#: ``python -m`` modules this file runs (others, e.g. the humans generator, it refuses)
MODULES = ("rfmnet.report", "rfmnet.data.geodesics")

#: Run as real ``python`` processes (documented text): the default run, the resume (a second
#: process on the run's folder, as after a kill) and one evaluation; the rest run in-process.
SUBPROCESS = {
    BASE,
    "python train.py hydra.run.dir=RUN ckpt_path=last",
    "python eval.py baseline=gt data=faust_r",
}

#: Synthetic stand-ins (community layout, exact ground truth), one folder per dataset name the
#: docs and configs use. Training sets: 6 shapes, train / val / test lists of 2 each; test-only
#: sets (Table 2's re-discretizations): 4 shapes, train / test lists of 2.
_TRAIN_SETS = ("HUMANS", "FAUST_r", "SCAPE_r", "SMAL_r", "TOSCA_r")
_HUMAN_VARIANTS = ("iso2k", "iso8k", "dense", "qes", "mc", "cloud", "kids")
PARTIAL = ("SHREC16_cuts", "SHREC16_holes")  # partial cuts of the two SHREC16_null shapes
HUMAN_PARTIAL = ("HUMANS_cuts", "HUMANS_holes")  # the same, of two HUMANS_null shapes
STANDINS = (
    *_TRAIN_SETS,
    "MY_DATASET",  # "your data" (4 small shapes: the geodesics writer computes full matrices)
    *(f"HUMANS_{v}" for v in _HUMAN_VARIANTS),
    "SHREC16_null",
    *PARTIAL,
    "HUMANS_null",
    *HUMAN_PARTIAL,
)


# ------------------------------------------------------------------------------ extraction
@dataclass(frozen=True)
class DocCommand:
    """One documented command: where it is and its words (comments and prompt removed)."""

    doc: str
    block: int  # index of its fenced block in the doc
    line: int  # 1-based line of its first line
    argv: tuple[str, ...]

    @property
    def text(self) -> str:
        return shlex.join(self.argv)

    @property
    def program(self) -> str:
        """``train.py``, ``eval.py``, ``-m MODULE``, ``make`` or the first word."""
        words = _without_env(self.argv)
        if words[:1] == ["make"]:
            return "make"
        if len(words) >= 2 and words[0] in ("python", "python3"):
            if words[1] in ENTRY_POINTS:
                return words[1]
            if words[1] == "-m" and len(words) >= 3:
                return f"-m {words[2]}"
        return words[0] if words else ""

    def __str__(self) -> str:
        return f"{self.doc}:{self.line}: {self.text}"


def _without_env(argv) -> list[str]:
    words = list(argv)
    while words and re.fullmatch(r"[A-Za-z_]\w*=\S*", words[0]):
        words.pop(0)
    return words


def fenced_blocks(text: str) -> list[tuple[str, int, list[str]]]:
    """``(language, line of the first content line, lines)`` of every fenced code block."""
    blocks, lines, i = [], text.splitlines(), 0
    while i < len(lines):
        m = re.match(r"^\s*(`{3,}|~{3,})\s*([\w+-]*)", lines[i])
        if not m:
            i += 1
            continue
        fence, lang, start, i = m.group(1), m.group(2).lower(), i + 1, i + 1
        while i < len(lines) and not lines[i].strip().startswith(fence):
            i += 1
        blocks.append((lang, start + 1, lines[start:i]))
        i += 1
    return blocks


def _strip_comment(line: str) -> str:
    """Drop a shell comment: ``#`` at the start or after a blank, outside quotes."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i]
    return line


def block_commands(doc: str, block: int, first_line: int, lines: list[str]) -> list[DocCommand]:
    """The commands of one shell block (``&&`` / ``;`` separate commands on a line)."""
    prompted = any(s.lstrip().startswith("$ ") for s in lines)
    out, i = [], 0
    while i < len(lines):
        line_no, s = first_line + i, lines[i].strip()
        i += 1
        if prompted:
            if not s.startswith("$ "):
                continue
            s = s[2:]
        s = _strip_comment(s).rstrip()
        while s.endswith("\\") and i < len(lines):
            s = s[:-1] + " " + _strip_comment(lines[i].strip()).rstrip()
            i += 1
        words = shlex.split(s)
        for is_sep, group in itertools.groupby(words, lambda w: w in ("&&", ";")):
            if not is_sep:
                out.append(DocCommand(doc, block, line_no, tuple(group)))
    return out


def _holds_commands(lines: list[str]) -> bool:
    return any(
        re.match(r"^\s*(\$ )?(python3?|make|bash|sh|pip|[A-Z_]+=\S*)\s", s + " ") for s in lines
    )


def doc_commands(doc: str, text: str) -> list[DocCommand]:
    """Every command of the shell blocks of one markdown text, then those of its tables."""
    out = []
    blocks = fenced_blocks(text)
    for b, (lang, first, lines) in enumerate(blocks):
        if lang not in SHELL_LANGUAGES or (lang == "" and not _holds_commands(lines)):
            continue
        out += block_commands(doc, b, first, lines)
    inside = {n for _, first, lines in blocks for n in range(first - 1, first + len(lines) + 1)}
    for n, line in enumerate(text.splitlines(), start=1):
        if n in inside or not line.lstrip().startswith("|"):
            continue
        for span in re.findall(r"`([^`]+)`", line):  # a table cell's command: a block of its own
            if re.match(r"(python3?|make) ", span):
                out.append(DocCommand(doc, len(blocks) + n, n, tuple(shlex.split(span))))
    return out


COMMANDS = [c for doc in DOCS for c in doc_commands(doc, (REPO / doc).read_text())]


# ---------------------------------------------------------------------------- stand-ins
def _write_lists(folder: Path, splits: tuple[str, ...]) -> None:
    """Two shapes per split, in this order (train first and test last, as ``first:N`` /
    ``last:N`` of the benchmarks)."""
    for i, split in enumerate(splits):
        names = [f"shape_{j:03d}" for j in (2 * i, 2 * i + 1)]
        (folder / f"{split}.txt").write_text("\n".join(names) + "\n")


def write_standins(root: Path) -> None:
    """Every dataset of ``STANDINS`` under ``root`` (a few hundred vertices per shape)."""
    for seed, name in enumerate(_TRAIN_SETS):
        _write_lists(write_dataset(root, name, n_shapes=6, seed=seed), ("train", "val", "test"))
    folder = write_dataset(root, "MY_DATASET", n_shapes=4, subdivisions=2, seed=7)
    _write_lists(folder, ("train", "test"))
    for seed, v in enumerate(_HUMAN_VARIANTS, start=10):
        folder = write_dataset(root, f"HUMANS_{v}", n_shapes=4, seed=seed, cloud=v == "cloud")
        _write_lists(folder, ("train", "test"))
    write_partial_datasets(root, "SHREC16_null", {k: k.split("_")[1] for k in PARTIAL})
    write_partial_datasets(root, "HUMANS_null", {k: k.split("_")[1] for k in HUMAN_PARTIAL})


# ------------------------------------------------------------------------------- running
def _unresolved(arg: str) -> bool:
    tail = re.split(r"[=/,]", arg)[-1]
    caps = re.fullmatch(r"[A-Z][A-Z0-9_]*", tail) is not None and tail not in STANDINS
    return caps or UNRESOLVED.search(arg) is not None


class CannotRun(Exception):
    """This file does not know how to run a documented command (extend the tables)."""


@dataclass
class Result:
    rc: int
    argv: list[str]
    output: str
    seconds: float
    run_dir: Path | None = None  # train.py / eval.py without -m
    sweep_dir: Path | None = None  # with -m


def override_key(arg: str) -> str | None:
    """``data.root`` of ``data.root=X`` / ``+data.root=X`` (``None``: not an override)."""
    return arg.lstrip("+~").split("=", 1)[0] if "=" in arg and not arg.startswith("-") else None


def compose_config(overrides: list[str], name: str = "train", hydra: bool = False):
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(name, overrides=overrides, return_hydra_config=hydra)


def _standin_also(args: list[str]) -> list[str]:
    """The datasets of ``data.train_also`` that a command reaches (through its experiment file),
    on the stand-ins' list files: their benchmark splits (``first:51``) are too large for them."""
    plain = [a for a in args if "=" in a and not a.startswith("hydra.")]
    also = compose_config(plain).data.get("train_also") or []
    if not also:
        return []
    entries = ",".join(f"{{name:{e['name']},train_split:file,test_split:file}}" for e in also)
    return [f"data.train_also=[{entries}]"]


def first_job(overrides: list[str]) -> tuple[list[str], list[list[str]]]:
    """The first job of a ``-m`` command (every swept key at its first value, the sweep file's
    ``hydra.sweeper.params`` included: a command-line value of a key replaces the file's) and
    every job up to the seed (the sweep's methods)."""
    parser = OverridesParser.create()
    parsed = parser.parse_overrides([o for o in overrides if not o.startswith("hydra.")])
    axes: dict[str, list[str]] = {}
    for o in parsed:
        if o.is_sweep_override():
            axes[o.key_or_group] = list(o.sweep_string_iterator())
    sweep_file = next((o.value() for o in parsed if o.key_or_group == "sweep"), None)
    fixed = [o for o in overrides if override_key(o) not in axes]
    if sweep_file:
        params = compose_config(fixed, hydra=True).hydra.sweeper.params or {}
        set_here = {override_key(o) for o in overrides}
        for o in parser.parse_overrides([f"{k}={v}" for k, v in params.items()]):
            if o.key_or_group not in set_here:
                values = o.sweep_string_iterator() if o.is_sweep_override() else [o.value()]
                axes[o.key_or_group] = [str(v) for v in values]
    first = fixed + [f"{k}={v[0]}" for k, v in axes.items()]
    methods = {k: v for k, v in axes.items() if k != "seed"}
    jobs = [
        [o for o in first if override_key(o) not in methods]
        + [f"{k}={v}" for k, v in zip(methods, values, strict=True)]
        for values in itertools.product(*methods.values())
    ]
    return first, jobs


def _logging_state():
    names = ["", "lightning", "lightning.pytorch", "lightning.fabric"]
    names += ["lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero"]
    loggers = [logging.getLogger(n) for n in names]
    return [(lg, list(lg.handlers), list(lg.filters), lg.level, lg.propagate) for lg in loggers]


@contextlib.contextmanager
def _in_this_process(env: dict[str, str], out: io.StringIO):
    """What a fresh ``python`` would have: its own argv, environment, Hydra and logging."""
    saved_argv, saved_env, saved_log = list(sys.argv), dict(os.environ), _logging_state()
    saved_cwd = os.getcwd()
    os.environ.update(env)
    os.chdir(REPO)
    GlobalHydra.instance().clear()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
            yield
    finally:
        GlobalHydra.instance().clear()
        os.chdir(saved_cwd)
        sys.argv[:] = saved_argv
        os.environ.clear()
        os.environ.update(saved_env)
        for lg, handlers, filters, level, propagate in saved_log:
            for h in lg.handlers:
                if h not in handlers:
                    h.close()
            lg.handlers[:], lg.filters[:] = handlers, filters
            lg.setLevel(level)
            lg.propagate = propagate


class DocRunner:
    """Runs documented commands once each, in block order, on the stand-ins."""

    def __init__(self, base: Path, commands: list[DocCommand]):
        self.root, self.cache, self.out = base / "data", base / "cache", base / "runs"
        self.out.mkdir(parents=True)
        write_standins(self.root)
        self.commands = commands
        self.results: dict[DocCommand, Result | Exception] = {}
        base_cmd = [c for c in commands if c.text == BASE]
        self.base = base_cmd[0] if base_cmd else DocCommand("BASE", -1, 0, tuple(BASE.split()))

    # -------------------------------------------------------------- public
    def result(self, cmd: DocCommand) -> Result:
        """The command's result (run once, after the commands above it in its block)."""
        if cmd not in self.results:
            for before in self._above(cmd):
                with contextlib.suppress(Exception):  # its own test reports it
                    self.result(before)
            try:
                self.results[cmd] = self._run(cmd)
            except Exception as exc:  # CannotRun, or a dependency that failed
                self.results[cmd] = exc
        got = self.results[cmd]
        if isinstance(got, Exception):
            raise got
        return got

    # -------------------------------------------------------------- helpers
    def _above(self, cmd: DocCommand) -> list[DocCommand]:
        same = [c for c in self.commands if (c.doc, c.block) == (cmd.doc, cmd.block)]
        return same[: same.index(cmd)] if cmd in same else []

    def _env(self) -> dict[str, str]:
        return {
            "RFMNET_DATA": str(self.root),
            "RFMNET_CACHE": str(self.cache),
            "HYDRA_FULL_ERROR": "1",
        }

    def _context(self, cmd: DocCommand, needed: set[str], slug: str) -> dict[str, str]:
        ctx = {"root": str(self.root), "cache": str(self.cache), "out": str(self.out)}
        if needed & {"ckpt", "run"}:
            base = self.result(self.base)
            if base.rc != 0 or base.run_dir is None:
                raise AssertionError(f"{cmd} needs a trained model, but {self.base} failed")
            ctx["ckpt"] = str(base.run_dir / "checkpoints" / "last.ckpt")
            if "run" in needed:
                run = self.out / f"{slug}-run"
                shutil.copytree(base.run_dir, run)
                ctx["run"] = str(run)
        if "sweep" in needed:
            above = self._above(cmd)
            sweeps = [
                self.results.get(c) for c in above if c.program == "train.py" and "-m" in c.argv
            ]
            if not sweeps or not isinstance(sweeps[-1], Result) or sweeps[-1].sweep_dir is None:
                raise CannotRun(f"{cmd}: a sweep folder, but no train.py -m runs above it")
            ctx["sweep"] = str(sweeps[-1].sweep_dir)
        return ctx

    def _substitute(self, cmd: DocCommand, args: list[str], slug: str) -> list[str]:
        """Placeholders replaced (``PLACEHOLDERS``); fails on any that it does not know."""
        subs, needed = [], set()
        for arg in args:
            for pattern, repl, _ in PLACEHOLDERS:
                if re.fullmatch(pattern, arg):
                    arg = re.sub(pattern, repl, arg)
                    needed |= set(re.findall(r"\{(\w+)\}", repl))
                    break
            if _unresolved(arg):
                raise CannotRun(
                    f"{cmd}: {arg!r} looks like a placeholder that PLACEHOLDERS does not replace"
                )
            subs.append(arg)
        ctx = self._context(cmd, needed, slug)
        return [a.format(**ctx) if "{" in a else a for a in subs]

    def _run(self, cmd: DocCommand) -> Result:
        program, words = cmd.program, _without_env(cmd.argv)
        env_words = list(cmd.argv[: len(cmd.argv) - len(words)])
        if program == "make":
            return self._make(cmd, words)
        slug = (
            f"{Path(cmd.doc).stem}-{cmd.line}-{self.commands.index(cmd)}"
            if cmd in self.commands
            else "base"
        )
        shell = [w for w in words if w in ("|", ">", ">>", "<", "&", "2>&1", "||")]
        if shell:
            raise CannotRun(f"{cmd}: shell syntax {shell} (document one plain command per line)")
        if program in ENTRY_POINTS:
            args = self._hydra_args(cmd, program, words[2:], slug)
            argv = ["python", program, *args]
        elif program.removeprefix("-m ") in MODULES:
            argv = ["python", "-m", program[3:], *self._substitute(cmd, words[3:], slug)]
        else:
            raise CannotRun(f"{cmd}: no runner for {program!r} (add one, or fix the docs)")
        env = self._env() | dict(w.split("=", 1) for w in env_words)
        start = time.perf_counter()
        if cmd.text in SUBPROCESS or cmd is self.base:
            proc = subprocess.run(
                [sys.executable, *argv[1:]],
                cwd=REPO,
                env=os.environ | env,
                capture_output=True,
                text=True,
                timeout=600,
            )
            rc, output = proc.returncode, proc.stdout + proc.stderr
        else:
            rc, output = self._in_process(argv, env)
        result = Result(rc, argv, output, time.perf_counter() - start)
        dirs = {override_key(a): a.split("=", 1)[1] for a in argv if a.startswith("hydra.")}
        if program in ENTRY_POINTS and "-m" in argv:
            result.sweep_dir = Path(dirs["hydra.sweep.dir"])
        elif program in ENTRY_POINTS:
            result.run_dir = Path(dirs["hydra.run.dir"])
        return result

    def _hydra_args(self, cmd: DocCommand, program: str, words: list[str], slug: str):
        multirun = "-m" in words or "--multirun" in words
        args = self._substitute(cmd, [w for w in words if w not in ("-m", "--multirun")], slug)
        ctx = {"root": self.root, "cache": self.cache, "out": self.out}
        keys = {override_key(a) for a in args}
        tiny = [t for t in TINY[program] if override_key(t) not in keys]
        if any("{ckpt}" in t for t in tiny):  # match.py: BASE's model unless the command names one
            ctx |= self._context(cmd, {"ckpt"}, slug)
        tiny = [t.format(**ctx) for t in tiny]
        if program == "train.py" and "ckpt_path=last" in args:
            tiny += RESUME
        out_key = "hydra.sweep.dir" if multirun else "hydra.run.dir"
        if out_key not in keys:
            tiny.append(f"{out_key}={self.out / slug}")
        args = args + tiny
        if program == "train.py" and "data.train_also" not in keys:
            args += _standin_also(first_job(args)[0] if multirun else args)
        first, jobs = first_job(args) if multirun else (args, [args])
        self._check_jobs(cmd, program.removesuffix(".py"), jobs)
        return (["-m"] if multirun else []) + first

    def _check_jobs(self, cmd: DocCommand, config: str, jobs: list[list[str]]) -> None:
        """Every job composes, on stand-ins only."""
        for job in jobs:
            if config == "match":  # two files, no dataset
                compose_config([o for o in job if "=" in o and not o.startswith("hydra.")], config)
                continue
            cfg = compose_config([o for o in job if not o.startswith("hydra.")], config)
            data = cfg.data
            assert Path(data.root) == self.root and not data.get("generate"), (cmd, job)
            also = [e["name"] for e in data.get("train_also") or []]
            for name in (data.name, data.get("test_name"), data.get("full_name"), *also):
                if name is not None and name not in STANDINS:
                    raise CannotRun(f"{cmd}: no stand-in for dataset {name!r}; add it to STANDINS")

    def _in_process(self, argv: list[str], env: dict[str, str]) -> tuple[int, str]:
        out = io.StringIO()
        rc = 0
        with _in_this_process(env, out):
            try:
                if argv[1] == "-m":
                    sys.argv[:] = [argv[2], *argv[3:]]
                    runpy.run_module(argv[2], run_name="__main__", alter_sys=True)
                else:
                    sys.argv[:] = argv[1:]
                    runpy.run_path(str(REPO / argv[1]), run_name="__main__")
            except SystemExit as exc:
                code = exc.code
                rc = code if isinstance(code, int) else (0 if code is None else 1)
                if code not in (None, 0) and not isinstance(code, int):
                    out.write(f"{code}\n")
            except Exception:  # what the interpreter would print, and exit 1
                out.write(traceback.format_exc())
                rc = 1
        return rc, out.getvalue()

    def _make(self, cmd: DocCommand, words: list[str]) -> Result:
        makefile = (REPO / "Makefile").read_text()
        targets = [w for w in words[1:] if "=" not in w and not w.startswith("-")] or ["help"]
        missing = [t for t in targets if not re.search(rf"^{re.escape(t)}:", makefile, re.M)]
        output = f"not run (make targets are out of scope); missing targets: {missing}"
        return Result(1 if missing else 0, words, output, 0.0)


# ---------------------------------------------------------------------------------- tests
@pytest.fixture(scope="module")
def runner(tmp_path_factory):
    return DocRunner(tmp_path_factory.mktemp("docs"), COMMANDS)


def _short(cmd: DocCommand) -> str:
    text = cmd.text if len(cmd.text) <= 90 else cmd.text[:87] + "..."
    return f"{cmd.doc}:{cmd.line}: {text}"


@pytest.mark.parametrize("cmd", COMMANDS, ids=[_short(c) for c in COMMANDS])
def test_documented_command_runs(cmd, runner):
    try:
        result = runner.result(cmd)
    except CannotRun as exc:
        pytest.fail(f"cannot run a documented command: {exc}")
    assert result.rc == 0, (
        f"documented command failed (exit {result.rc}): {cmd}\n"
        f"ran as: {shlex.join(result.argv)}\n--- output (tail) ---\n{result.output[-6000:]}"
    )


def test_the_docs_have_their_commands():
    """The extraction still finds the commands (a broken parser would test nothing)."""
    per_doc = {d: [c for c in COMMANDS if c.doc == d] for d in DOCS}
    assert len(per_doc["README.md"]) >= 25 and len(per_doc["docs/reproducing.md"]) >= 15
    programs = {c.program for c in COMMANDS}
    assert {"train.py", "eval.py", "-m rfmnet.report", "make"} <= programs
    assert any("-m" in c.argv for c in COMMANDS)  # sweeps
    assert BASE in {c.text for c in COMMANDS}


def test_every_table_entry_is_used():
    """No stale entries: each placeholder and each subprocess command occurs in the docs."""
    args = [a for c in COMMANDS for a in c.argv]
    for pattern, _, why in PLACEHOLDERS:
        assert any(re.fullmatch(pattern, a) for a in args), (pattern, why)
    assert {c.text for c in COMMANDS} >= SUBPROCESS
    assert {f"-m {m}" for m in MODULES} <= {c.program for c in COMMANDS}


@pytest.mark.parametrize(
    ("words", "why"),
    [
        ("bash benchmarks/gpu_check.sh out", "no runner for 'bash'"),
        ("python benchmarks/bench.py", "no runner for 'python'"),
        ("python -m rfmnet.data.humans", "no runner for '-m rfmnet.data.humans'"),
        ("python train.py data.root=SOMEWHERE", "'data.root=SOMEWHERE' looks like a placeholder"),
        ("python eval.py ckpt_path=<yours>", "looks like a placeholder"),
        ("python train.py data=generic data.name=NEW_r", "no stand-in for dataset 'NEW_r'"),
        ("python train.py | tee log", "shell syntax"),
        ("python -m rfmnet.report multirun/x", "no train.py -m runs above it"),
    ],
)
def test_a_command_this_file_cannot_run_fails_its_test(words, why, runner):
    cmd = DocCommand("NEW.md", 0, 1, tuple(shlex.split(words)))
    with pytest.raises(CannotRun, match=re.escape(why)):
        runner.result(cmd)


def test_extraction_of_continuations_comments_and_prompts():
    text = "\n".join(
        [
            "```bash",
            "python train.py a=1 \\",
            "    b=2   # a comment",
            "# a whole-line comment",
            "make lint && python eval.py x=#y",
            "```",
            "```console",
            "$ python -m rfmnet.report DIR",
            "output line",
            "```",
            "| table | `python train.py -m k=1,2` and `python eval.py x=1` | `k` |",
            "```",
            "<root>/<NAME>/off/*.off   a layout, no command",
            "```",
            "```python",
            "import rfmnet",
            "```",
        ]
    )
    cmds = doc_commands("X.md", text)
    assert [(c.line, c.text) for c in cmds] == [
        (2, "python train.py a=1 b=2"),
        (5, "make lint"),
        (5, "python eval.py 'x=#y'"),
        (8, "python -m rfmnet.report DIR"),
        (11, "python train.py -m k=1,2"),
        (11, "python eval.py x=1"),
    ]
    assert [c.program for c in cmds][:4] == ["train.py", "make", "eval.py", "-m rfmnet.report"]
    assert cmds[-1].block == cmds[-2].block != cmds[-3].block  # a table line: a block of its own


def test_first_job_of_a_sweep_and_its_methods():
    first, jobs = first_job(["sweep=stability", "data=faust_r", "seed=0,1", "debug=tiny"])
    assert {"fmap=lstsq", "k=32", "seed=0", "data=faust_r", "loss=fmap_sup"} <= set(first)
    assert len(jobs) == 6  # {lstsq, wavelet} x {32, 64, 128}, one seed
    assert all("data=faust_r" in j and "seed=0" in j for j in jobs)
    first, jobs = first_job(["experiment=a,b", "seed=0,1,2"])
    assert first == ["experiment=a", "seed=0"] and jobs == [
        ["seed=0", "experiment=a"],
        ["seed=0", "experiment=b"],
    ]
