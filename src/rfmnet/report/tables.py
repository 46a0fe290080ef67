"""Runs -> a results table in the paper's layout: one row per method, one column per test setting,
each cell the mean ± sample standard deviation of ``geo_err_mean`` (x 100) over seeds.

Rows are the groups of runs whose configs differ only in keys that do not define a method: the
seed, which data (training and test sets, splits, where they live) and housekeeping (workers,
progress bars, devices). The data is in the column instead: a setting is ``FAUST_r`` (trained
and tested on it) or ``FAUST_r-on-SCAPE_r``, so Table 1's four runs are one row with four
columns, as in the paper. Each row is labelled by the fewest config keys that tell the rows
apart, taken in the order of ``KEY_PRIORITY`` (backbone, fmap block, loss, k, L, refinement) and
then alphabetically: a k sweep shows a ``k`` column, the stability sweep ``fmap`` and ``k``, the
ablation three Yes/No columns.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rfmnet.errors import ConfigError
from rfmnet.report.paper import reference_rows
from rfmnet.report.runs import Run

#: Config keys that never tell two methods apart (the data ones choose *which* data: the
#: setting column says it; how shapes are preprocessed, ``data.k``, ``data.preprocess.*``, does
#: define the method).
NON_IDENTITY_KEYS = frozenset(
    {
        "seed",
        "ckpt_path",
        "test_after_fit",
        "torch_threads",
        "nonfinite_policy",
        "data._target_",
        "data.name",
        "data.root",
        "data.train_split",
        "data.test_split",
        "data.test_name",
        "data.test_root",
        "data.full_name",
        "data.full_split",
        "data.pairs",
        "data.generate",
        "data.seed",
        "data.cache_dir",
        "data.n_workers",
        "data.num_workers",
        "data.progress",
        "data.max_val_pairs",
        "data.max_test_pairs",
        "trainer.accelerator",
        "trainer.devices",
        "trainer.strategy",
        "trainer.num_nodes",
        "trainer.enable_progress_bar",
        "trainer.default_root_dir",
    }
)
NON_IDENTITY_PREFIXES = ("paths.", "hydra.", "callbacks.", "logger.")

#: Row-label keys are chosen in this order (then alphabetically among the others).
KEY_PRIORITY = (
    "backbone.name",
    "fmap.name",
    "loss.name",
    "k",
    "fmap.n_scales",
    "refine",
    "backbone.input_features",
)

#: Column headers of row-label keys.
KEY_LABELS = {
    "backbone.name": "feature extractor",
    "fmap.name": "fmap",
    "loss.name": "loss",
    "k": "k",
    "fmap.n_scales": "L",
    "refine": "refinement",
    "backbone.input_features": "input",
}

#: Paper notation of values, for the markdown table and the plot legends.
VALUE_LABELS = {
    "backbone.name": {"diffusionnet": "DiffusionNet", "resmlp": "SHOT + ResMLP"},
    "fmap.name": {"lstsq": "Eq. (2)", "ot": "Eq. (4)", "wavelet": "Eq. (6)"},
    "loss.name": {"unsup": "Eq. (7)", "fmap_sup": "‖C − C_gt‖²", "fmnet_sup": "FMNet"},
    "refine": {None: "none", "zoomout": "ZoomOut", "mwp": "MWP"},
}

#: Table 7: which value of each block is "ours" (Yes); anything else is No.
ABLATION_BLOCKS = (
    ("backbone.name", "Feat. Extr.", "diffusionnet"),
    ("fmap.name", "Comp. Fun. M.", "wavelet"),
    ("loss.name", "Loss", "unsup"),
)

#: Column order of the Table 2 discretization variants (the test dataset's last ``_`` part).
VARIANT_ORDER = ("orig", "iso", "iso2k", "iso8k", "dense", "qes", "mc", "cloud")

LAYOUTS = ("auto", "plain", "ablation")


@dataclass(frozen=True)
class Stats:
    """Mean ± sample standard deviation of one cell.

    Attributes:
        mean: mean over seeds (NaN when there is no value).
        std: sample standard deviation (``ddof=1``); NaN with fewer than two values.
        n: number of values.
    """

    mean: float
    std: float
    n: int

    @classmethod
    def of(cls, values: list[float]) -> Stats:
        v = np.asarray([x for x in values if x is not None], dtype=np.float64)
        v = v[np.isfinite(v)]
        if v.size == 0:
            return cls(math.nan, math.nan, 0)
        std = float(v.std(ddof=1)) if v.size > 1 else math.nan
        return cls(float(v.mean()), std, int(v.size))

    def text(self, digits: int = 2) -> str:
        """``"1.04 ± 0.05"``; ``"1.04"`` for one value; ``"–"`` for none."""
        if self.n == 0:
            return "–"
        if self.n == 1:
            return f"{self.mean:.{digits}f}"
        return f"{self.mean:.{digits}f} ± {self.std:.{digits}f}"


@dataclass
class Row:
    """One method: its label values and its runs (one per seed).

    Attributes:
        values: row-label key -> raw config value.
        runs: the runs, sorted by seed.
    """

    values: dict[str, Any]
    runs: list[Run] = field(default_factory=list)

    def results(self, setting: str, metric: str = "geo_err_mean") -> list[float]:
        """``metric`` of every run that has a test result for ``setting``."""
        return [
            float(r.tests[setting].summary[metric])
            for r in self.runs
            if setting in r.tests and r.tests[setting].summary.get(metric) is not None
        ]

    def stats(self, setting: str, metric: str = "geo_err_mean") -> Stats:
        return Stats.of(self.results(setting, metric))

    @property
    def seeds(self) -> list[int | None]:
        """The distinct seeds of the row's runs, sorted (``None``: a run without a seed)."""
        return sorted({r.seed for r in self.runs}, key=lambda s: (s is None, s or 0))


@dataclass
class ResultTable:
    """Rows x settings.

    Attributes:
        keys: row-label config keys (may be empty: a single method).
        rows: the methods, in display order.
        settings: test settings (columns), in display order.
        layout: ``plain`` or ``ablation`` (Table 7's Yes/No columns).
    """

    keys: list[str]
    rows: list[Row]
    settings: list[str]
    layout: str = "plain"

    def label(self, row: Row, sep: str = ", ") -> str:
        """A short human label of a row (``"Eq. (2), k=32"``), for legends."""
        if not self.keys:
            return row.runs[0].method if row.runs else "method"
        parts = []
        for key in self.keys:
            text = value_text(key, row.values[key])
            parts.append(f"{KEY_LABELS.get(key, key)}={text}" if _bare(key) else text)
        return sep.join(parts)


def _bare(key: str) -> bool:
    """Keys whose values mean nothing without their name (numbers, flags)."""
    return key not in VALUE_LABELS and key != "backbone.input_features"


def value_text(key: str, value: Any) -> str:
    """Paper notation of a config value (``lstsq`` -> ``Eq. (2)``)."""
    labels = VALUE_LABELS.get(key, {})
    if value in labels:
        return labels[value]
    return "none" if value is None else str(value)


def identity(run: Run) -> dict[str, Any]:
    """The config keys that define the method of a run."""
    return {
        k: v
        for k, v in run.config.items()
        if k not in NON_IDENTITY_KEYS and not k.startswith(NON_IDENTITY_PREFIXES)
    }


def build_table(runs: list[Run], layout: str = "auto") -> ResultTable:
    """Group runs into rows (methods) and columns (test settings).

    Args:
        runs: the runs of a sweep (or any runs).
        layout: ``auto`` (ablation when the rows differ only in backbone / fmap / loss, and in
            at least two of them), ``plain`` or ``ablation``.

    Raises:
        ConfigError: no runs, or an unknown layout.
    """
    if layout not in LAYOUTS:
        raise ConfigError(f"layout={layout!r}; use one of {LAYOUTS}")
    if not runs:
        raise ConfigError("no runs to tabulate")
    ids = [identity(r) for r in runs]
    all_keys = sorted(set().union(*ids))
    varying = [k for k in all_keys if len({_key(i.get(k)) for i in ids}) > 1]
    groups: dict[tuple, list[Run]] = {}
    for run, ident in zip(runs, ids, strict=True):
        groups.setdefault(tuple(_key(ident.get(k)) for k in varying), []).append(run)
    keys = _label_keys(varying, list(groups))
    rows = []
    for members in groups.values():
        members.sort(key=lambda r: (r.seed is None, r.seed or 0, str(r.path)))
        rows.append(Row({k: identity(members[0]).get(k) for k in keys}, members))
    if layout == "auto":
        blocks = {b[0] for b in ABLATION_BLOCKS}
        layout = "ablation" if len(keys) >= 2 and set(keys) <= blocks else "plain"
    if layout == "ablation":
        rows.sort(key=lambda row: tuple(_is_ours(row, b) for b in ABLATION_BLOCKS))
    else:
        rows.sort(key=lambda row: tuple(_sort_key(k, row.values[k]) for k in keys))
    settings = sorted({s for r in runs for s in r.tests}, key=_setting_order)
    return ResultTable(keys=keys, rows=rows, settings=settings, layout=layout)


def _key(value: Any) -> str:
    return repr(value)


def _label_keys(varying: list[str], groups: list[tuple]) -> list[str]:
    """The fewest varying keys (in priority order) whose values tell every group apart."""
    order = [k for k in KEY_PRIORITY if k in varying] + sorted(
        k for k in varying if k not in KEY_PRIORITY
    )
    index = {k: i for i, k in enumerate(varying)}
    chosen: list[str] = []
    distinct = 1
    for key in order:
        if distinct == len(groups):
            break
        trial = chosen + [key]
        n = len({tuple(g[index[k]] for k in trial) for g in groups})
        if n > distinct:
            chosen, distinct = trial, n
    return chosen


def _is_ours(row: Row, block: tuple[str, str, str]) -> bool:
    key, _, ours = block
    value = row.values.get(key, row.runs[0].config.get(key) if row.runs else None)
    return value == ours


def _sort_key(key: str, value: Any) -> tuple:
    if value is None:
        return (0, 0.0, "")
    if isinstance(value, bool):
        return (1, float(value), "")
    if isinstance(value, int | float):
        return (1, float(value), "")
    return (2, 0.0, str(value))


def _setting_order(setting: str) -> tuple:
    train, _, test = setting.partition("-on-")
    if not test:
        return (0, 0, setting)
    suffix = test.rsplit("_", 1)[-1] if "_" in test else ""
    rank = VARIANT_ORDER.index(suffix) if suffix in VARIANT_ORDER else len(VARIANT_ORDER)
    return (1, rank, setting)


def setting_label(setting: str) -> str:
    """Column header of a setting: ``"FAUST_r-on-SCAPE_r"`` -> ``"FAUST_r on SCAPE_r"``."""
    return setting.replace("-on-", " on ")


def _row_cells(table: ResultTable, row: Row) -> list[str]:
    if table.layout == "ablation":
        return ["Yes" if _is_ours(row, b) else "No" for b in ABLATION_BLOCKS]
    if not table.keys:
        return [table.label(row)]
    return [value_text(k, row.values[k]) for k in table.keys]


def _row_headers(table: ResultTable) -> list[str]:
    if table.layout == "ablation":
        return [b[1] for b in ABLATION_BLOCKS]
    if not table.keys:
        return ["method"]
    return [KEY_LABELS.get(k, k) for k in table.keys]


#: A validation error within this fraction of the run's final one counts as "reached".
CONVERGENCE_TOL = 0.05
#: Validations a run needs for the convergence column.
MIN_VALIDATIONS = 3


def convergence_step(curve, tol: float = CONVERGENCE_TOL) -> tuple[int | None, int]:
    """When a run reached its final validation error, and whether it had settled.

    Returns:
        ``(step, last)``: ``step`` is the first validation step from which every later
        validation error is within ``tol`` (relative) of the last one, ``None`` when that
        step lies in the last quarter of the schedule (the error was still moving: not
        converged); ``last`` is the last validation step.
    """
    ok = np.isfinite(curve.values)
    steps, values = curve.steps[ok], curve.values[ok]
    if len(steps) < MIN_VALIDATIONS:
        return None, int(steps[-1]) if len(steps) else 0
    final, last = float(values[-1]), int(steps[-1])
    within = np.abs(values - final) <= tol * abs(final)
    first = len(values) - 1
    while first > 0 and within[first - 1]:
        first -= 1
    step = int(steps[first])
    return (None if step > 0.75 * last else step), last


def convergence_text(row: Row) -> str:
    """``"600, 700"`` (per seed), ``"not by 1000"`` for a seed still moving, ``""`` without
    validation curves."""
    out = []
    for run in row.runs:
        if np.isfinite(run.val_error.values).sum() < MIN_VALIDATIONS:
            continue
        step, last = convergence_step(run.val_error)
        out.append(f"not by {last}" if step is None else str(step))
    return ", ".join(out)


def to_markdown(table: ResultTable, digits: int = 2) -> str:
    """The table as GitHub markdown: row labels, one ``mean ± std`` column per setting, the
    number of seeds (``(n=2)`` after a cell with fewer results than the row has seeds) and,
    when the runs logged validation curves, the step at which each seed reached its final
    validation error (``convergence_step``). Below our rows, in italics, the published rows
    for the same settings (:mod:`rfmnet.report.paper`), each with its normalization."""
    conv = [convergence_text(row) for row in table.rows]
    headers = _row_headers(table) + [setting_label(s) for s in table.settings] + ["seeds"]
    if any(conv):
        headers.append(f"steps to final val. error (±{100 * CONVERGENCE_TOL:.0f} %)")
    lines = ["| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]
    for row, steps in zip(table.rows, conv, strict=True):
        cells = _row_cells(table, row)
        for setting in table.settings:
            st = row.stats(setting)
            text = st.text(digits)
            if 0 < st.n < len(row.seeds):
                text += f" (n={st.n})"
            cells.append(text)
        cells.append(str(len(row.seeds)))
        if any(conv):
            cells.append(steps or "—")
        lines.append("| " + " | ".join(cells) + " |")
    n_label = len(_row_headers(table))
    for label, numbers in reference_rows(list(table.settings)):  # the published rows beside ours
        cells = [f"*{label}*"] + [""] * (n_label - 1)
        cells += [f"{numbers[s]:g}" if s in numbers else "" for s in table.settings]
        cells.append("—")
        if any(conv):
            cells.append("")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def to_csv(table: ResultTable) -> str:
    """The table as CSV with raw config values: the row-label keys (the three Yes/No blocks for
    the ablation), then ``<setting> mean``, ``<setting> std``, ``<setting> n`` per setting."""
    if table.layout == "ablation":
        key_cols = [b[1] for b in ABLATION_BLOCKS]
    else:
        key_cols = list(table.keys) or ["method"]
    header = key_cols + [f"{s} {x}" for s in table.settings for x in ("mean", "std", "n")]
    header.append("seeds")
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in table.rows:
        if table.layout == "ablation":
            out: list = ["Yes" if _is_ours(row, b) else "No" for b in ABLATION_BLOCKS]
        elif table.keys:
            out = ["" if row.values[k] is None else row.values[k] for k in table.keys]
        else:
            out = [table.label(row)]
        for setting in table.settings:
            st = row.stats(setting)
            out += [_num(st.mean), _num(st.std), st.n]
        out.append(" ".join("" if s is None else str(s) for s in row.seeds))
        writer.writerow(out)
    return buf.getvalue()


def _num(x: float) -> str:
    return "" if not math.isfinite(x) else repr(float(x))


def runs_csv(runs: list[Run], root=None) -> str:
    """One CSV line per run and test setting (a run without a test result: one line, empty
    setting): path, seed, method, the result numbers, final and best logged values."""
    header = [
        "run",
        "seed",
        "method",
        "k",
        "train",
        "setting",
        "geo_err_mean",
        "geo_err_median",
        "pck_auc",
        "n_pairs",
        "last_train_loss",
        "best_val_geo_err",
        "skipped_steps",
        "overrides",
    ]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for run in runs:
        path = run.path if root is None else _relative(run.path, root)
        loss = run.train_loss.values[np.isfinite(run.train_loss.values)]
        val = run.val_error.values[np.isfinite(run.val_error.values)]
        common = [
            str(path),
            "" if run.seed is None else run.seed,
            run.method,
            run.config.get("k", ""),
            run.train_name,
        ]
        tail = [
            _num(float(loss[-1])) if loss.size else "",
            _num(float(val.min())) if val.size else "",
            run.skipped_steps,
            " ".join(run.overrides),
        ]
        if not run.tests:
            writer.writerow(common + ["", "", "", "", ""] + tail)
        for setting in sorted(run.tests, key=_setting_order):
            s = run.tests[setting].summary
            writer.writerow(
                common
                + [
                    setting,
                    _opt(s.get("geo_err_mean")),
                    _opt(s.get("geo_err_median")),
                    _opt(s.get("pck_auc")),
                    s.get("n_pairs", ""),
                ]
                + tail
            )
    return buf.getvalue()


def _opt(value) -> str:
    return "" if value is None else _num(float(value))


def _relative(path, root):
    try:
        return path.relative_to(root)
    except ValueError:
        return path
