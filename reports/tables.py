"""Aggregation over seeds, best-of ranking, and the per-sequence tables shared by every output format.

Input is the compare results table: one row per run with at least the
columns ``sequence``, ``method`` (the method label), ``seed``, ``status``,
``error`` and metric columns (see :mod:`reports.columns`).  Failed runs stay
in the tables as *failed* with their reason; they never get a rank.

A method whose runs are not monocular (column ``input``: ``rgbd``,
``simulated-depth``, ``learned-depth``; see :mod:`reconstructors.priors.settings`)
is shown with its input beside its label, e.g. ``wildslam [RGB-D]``
(:data:`INPUT_TAGS`, :func:`method_inputs`, :meth:`SequenceTable.header`).

References (the oracle, which reads the ground truth: results column
``reference``, or a run of the ``oracle`` reconstructor) are shown with
``(reference)`` beside their label and are never ranked.  A cell whose runs
all failed shows how they failed (``timeout``, ``oom``, ``killed``,
``failed``: :func:`failure_kind`).  Timings rank only outside the noise
(:func:`noise_ranks`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from reports.columns import MetricSpec

ID_COLUMNS = ("sequence", "method")
#: Input condition (results column ``input``) -> (tag shown beside the method label, what it means).
#: Monocular runs (and methods that record no priors) are not tagged.
INPUT_TAGS = {
    "rgbd": ("RGB-D", "depth files read beside the images (depth=file: a sensor's depth/, or depth_folder=)"),
    "simulated-depth": ("simulated depth", "ground-truth depth corrupted like a learned model (depth=oracle)"),
    "learned-depth": ("learned depth", "a monocular depth model run on the images (depth=learned)"),
}


def method_inputs(runs: pd.DataFrame) -> dict[str, str]:
    """Method label -> the tag of its input condition, for methods whose runs are not monocular.

    Several conditions in one label's runs are joined with ``/``; unknown
    conditions are shown as recorded.
    """
    if "input" not in runs:
        return {}
    out: dict[str, str] = {}
    for method, values in runs.groupby("method", sort=False)["input"]:
        conditions = [str(v) for v in dict.fromkeys(values.dropna()) if str(v) and str(v) != "monocular"]
        if conditions:
            out[str(method)] = "/".join(INPUT_TAGS.get(c, (c, ""))[0] for c in conditions)
    return out


def display_label(method: str, inputs: dict[str, str], reference: bool = False) -> str:
    """``method``, with its input tag in brackets when it is not monocular (``wildslam [RGB-D]``), and
    ``(reference)`` after it when it is a reference such as the oracle."""
    tag = inputs.get(method)
    label = f"{method} [{tag}]" if tag else method
    return f"{label} (reference)" if reference else label


#: Reconstructor of reference runs in results tables that have no ``reference`` column.
REFERENCE_METHODS = ("oracle",)


def reference_methods(runs: pd.DataFrame) -> set[str]:
    """Method labels whose runs are references (the oracle reads the ground truth): never ranked."""
    flagged = pd.Series(False, index=runs.index)
    if "reference" in runs:
        flagged |= pd.to_numeric(runs["reference"], errors="coerce").fillna(0) > 0
    name = runs["method_name"] if "method_name" in runs else runs["method"]
    flagged |= name.astype(str).isin(REFERENCE_METHODS)
    return set(runs.loc[flagged, "method"].astype(str))


#: Failure kinds recognised in an error text when a run's status says only ``failed``.
_TIMEOUT = re.compile(r"time ?limit|timed? ?out|wall-time limit", re.IGNORECASE)
_OOM = re.compile(r"out of memory|memoryerror|memory limit|bad_alloc|\boom\b", re.IGNORECASE)


def failure_kind(status: object, error: object = None) -> str:
    """How a run failed, as a cell shows it: its status (``timeout``, ``oom``, ``killed``, ...), or for a
    plain ``failed`` run whose error names a time or memory limit, ``timeout`` / ``oom``."""
    status = "failed" if status is None or status != status or not str(status).strip() else str(status).strip()
    if status != "failed":
        return status
    text = "" if error is None or error != error else str(error)
    if _TIMEOUT.search(text):
        return "timeout"
    if _OOM.search(text):
        return "oom"
    return "failed"


@dataclass(kw_only=True)
class Cell:
    """One table cell: a metric of one method on one sequence, aggregated over seeds."""

    mean: float | None = None
    std: float | None = None
    minimum: float | None = None
    maximum: float | None = None
    n_ok: int = 0
    n_runs: int = 0
    failure: str | None = None  # first failure reason, when any run failed
    #: How the failed runs failed (:func:`failure_kind`), ``/``-joined when they differ, e.g. ``timeout``.
    failure_kinds: str | None = None
    rank: int | None = None  # 1, 2, 3 for the best three distinct values
    published: bool = False
    reference: bool = False

    @property
    def failed(self) -> bool:
        return self.n_ok == 0

    @property
    def failed_text(self) -> str:
        """What a failed cell says: ``timeout``, ``oom``, ``killed``, ``failed`` (or several, ``/``-joined)."""
        return self.failure_kinds or "failed"

    def text(self, spec: MetricSpec, with_std: bool = True) -> str:
        if self.failed:
            return self.failed_text if self.n_runs else "–"
        if self.mean is None:  # the runs succeeded but this metric does not apply to them
            return "–"
        value = spec.fmt.format(self.mean * spec.scale)
        if with_std and self.n_ok > 1 and self.std is not None:
            spread = spec.fmt.format(self.std * spec.scale)
            if float(spread) != 0.0:  # a spread that rounds to zero is not shown
                value += " ± " + spread
        if self.n_ok < self.n_runs:
            value += f" ({self.n_runs - self.n_ok}/{self.n_runs} {self.failed_text})"
        return value


@dataclass(kw_only=True)
class SequenceTable:
    """Cells of one sequence: ``cells[metric_column][method]``."""

    sequence: str
    n_frames: int | None
    methods: list[str]
    cells: dict[str, dict[str, Cell]] = field(default_factory=dict)
    #: Methods that are references (ground truth): shown, never ranked.
    references: set[str] = field(default_factory=set)
    #: Method -> input tag where it is not monocular (:func:`method_inputs`).
    inputs: dict[str, str] = field(default_factory=dict)

    def header(self, method: str) -> str:
        """The column heading of ``method``: its label, with its input tag when it is not monocular and
        ``(reference)`` when it is a reference (the oracle)."""
        return display_label(method, self.inputs, method in self.references)


def first_failure(errors: pd.Series) -> str | None:
    for error in errors.dropna():
        text = str(error).strip()
        if text:
            return text.splitlines()[0][:200]
    return None


def dense_ranks(values: dict[str, float], better: str) -> dict[str, int]:
    """Rank 1..3 of each key by value (ties share a rank; the next distinct value takes the next rank)."""
    finite = {k: v for k, v in values.items() if v is not None and np.isfinite(v)}
    distinct = sorted(set(np.round(list(finite.values()), 9)), reverse=(better == "higher"))
    rank_of = {v: i + 1 for i, v in enumerate(distinct[:3])}
    return {k: rank_of[np.round(v, 9)] for k, v in finite.items() if np.round(v, 9) in rank_of}


def _within_noise(a: Cell, b: Cell, tolerance: float) -> bool:
    """Whether ``a`` and ``b`` differ by no more than their noise: the seeds' ranges overlap when both have
    several seeds, else the means differ by at most ``tolerance`` of the larger one."""
    if a.n_ok >= 2 and b.n_ok >= 2 and None not in (a.minimum, a.maximum, b.minimum, b.maximum):
        return a.minimum <= b.maximum and b.minimum <= a.maximum
    return abs(a.mean - b.mean) <= tolerance * max(abs(a.mean), abs(b.mean))


def noise_ranks(cells: dict[str, Cell], better: str, tolerance: float,
                shown: dict[str, float] | None = None) -> dict[str, int]:
    """Ranks 1..3 that only count differences outside the noise (:func:`_within_noise`).

    Values are taken best first; one that is within the noise of the best value of the current group
    (or shows the same as displayed, ``shown``) shares its rank, any other starts the next rank.
    """
    sign = -1.0 if better == "higher" else 1.0
    order = sorted(((m, c) for m, c in cells.items() if c.mean is not None and np.isfinite(c.mean)),
                   key=lambda mc: sign * mc[1].mean)
    ranks: dict[str, int] = {}
    rank, leader = 0, None
    for method, cell in order:
        same = leader is not None and (_within_noise(leader[1], cell, tolerance)
                                       or (shown is not None and shown.get(leader[0]) == shown.get(method)))
        if not same:
            rank, leader = rank + 1, (method, cell)
            if rank > 3:
                break
        ranks[method] = rank
    return ranks


def build_tables(runs: pd.DataFrame, specs: tuple[MetricSpec, ...], methods: list[str] | None = None,
                 published: dict[str, dict[str, dict[str, float]]] | None = None) -> list[SequenceTable]:
    """Per-sequence tables of ``specs`` for every method, ranked among measured and published values.

    ``published[sequence][method][column]`` adds the paper's numbers as extra
    methods named ``"<method> (published)"``.
    """
    methods = methods or list(dict.fromkeys(runs["method"]))
    # references (the oracle: ground truth) are shown but never ranked against methods
    references = reference_methods(runs)
    inputs = method_inputs(runs)
    tables = []
    for sequence, group in runs.groupby("sequence", sort=False):
        ok = group[group["status"] == "ok"]
        n_frames = int(group["n_frames"].dropna().iloc[0]) if "n_frames" in group and group["n_frames"].notna().any() \
            else None
        table = SequenceTable(sequence=str(sequence), n_frames=n_frames, methods=list(methods),
                              references=set(references), inputs=dict(inputs))
        pub = (published or {}).get(str(sequence), {})
        pub_methods = [f"{m} (published)" for m in pub]
        table.methods = list(methods) + pub_methods
        for spec in specs:
            row: dict[str, Cell] = {}
            for method in methods:
                runs_m = group[group["method"] == method]
                ok_m = ok[ok["method"] == method]
                values = pd.to_numeric(ok_m[spec.column], errors="coerce").dropna() if spec.column in ok_m \
                    else pd.Series(dtype=float)
                failed_m = runs_m[runs_m["status"] != "ok"]
                kinds = [failure_kind(st, er) for st, er in
                         zip(failed_m["status"], failed_m["error"] if "error" in failed_m else [None] * len(failed_m))]
                cell = Cell(n_runs=len(runs_m), n_ok=len(ok_m),
                            failure=first_failure(failed_m["error"]) if "error" in runs_m else None,
                            failure_kinds="/".join(dict.fromkeys(kinds)) or None, reference=method in references)
                if len(values):
                    cell.mean, cell.minimum, cell.maximum = float(values.mean()), float(values.min()), float(values.max())
                    cell.std = float(values.std(ddof=0))
                row[method] = cell
            for name, method in zip(pub_methods, pub):
                value = pub[method].get(spec.column)
                # a metric the paper does not report is no failure: an empty cell
                row[name] = Cell(mean=value, n_ok=1 if value is not None else 0, n_runs=1 if value is not None else 0,
                                 published=True)
            # rank what the reader sees: values rounded as displayed, so equal-looking cells tie
            rankable = {m: c for m, c in row.items() if spec.ranked and not c.failed and c.mean is not None
                        and m not in references and (spec.rank_published or not c.published)}
            shown = {m: float(spec.fmt.format(c.mean * spec.scale)) for m, c in rankable.items()}
            if spec.noise_tolerance is not None:
                ranks = noise_ranks(rankable, spec.better, spec.noise_tolerance, shown)
            else:
                ranks = dense_ranks(shown, spec.better)
            for m, rank in ranks.items():
                row[m].rank = rank
            if any(c.mean is not None for c in row.values()):
                table.cells[spec.column] = row
        tables.append(table)
    return tables


def markdown_table(table: SequenceTable, specs: tuple[MetricSpec, ...]) -> str:
    """A GitHub-markdown table: metrics as rows, methods as columns; the best value bold and the
    best three marked with superscripts ¹ ² ³ (ties share a rank; references such as the oracle are not
    ranked). Failure reasons are listed
    separately (see :mod:`reports.build`)."""
    marks = {1: "**{}**¹", 2: "{}²", 3: "{}³"}
    header = "| Metric | " + " | ".join(table.header(m).replace("|", "\\|") for m in table.methods) + " |"
    lines = [header, "|" + "---|" * (len(table.methods) + 1)]
    for spec in specs:
        row = table.cells.get(spec.column)
        if row is None:
            continue
        texts = []
        for method in table.methods:
            cell = row.get(method, Cell())
            text = cell.text(spec)
            if cell.rank:
                text = marks[cell.rank].format(text)
            texts.append(text.replace("|", "\\|"))
        lines.append(f"| {spec.label} | " + " | ".join(texts) + " |")
    return "\n".join(lines)
