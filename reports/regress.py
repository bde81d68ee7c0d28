"""The CI regression gate: compare a compare's robustness metrics against a stored baseline.

Baseline file (JSON, ``wildbench-baseline/1``)::

    {"format": "wildbench-baseline/1", "created": "...", "metrics": [...],
     "entries": {"<sequence>|<method>": {"seeds": [0, 1], "status": ["ok", "ok"],
                                         "n_registered": [100, 100], ...}}}

Verdicts per (sequence, method, metric), with ``d`` the per-seed change
signed so that positive is *worse*, and ``tol`` the metric's tolerance:

* one seed (or no paired seeds): ``worse`` if ``d > tol``, ``better`` if ``d < -tol``, else ``equivalent``;
* several paired seeds: a paired bootstrap (seeded, 2000 resamples) of the
  mean of ``d`` gives a 95 % interval ``[lo, hi]``: ``worse`` if ``lo > tol``,
  ``better`` if ``hi < -tol``, ``equivalent`` if ``-tol <= lo`` and ``hi <= tol``,
  otherwise ``inconclusive``.

A run that was ok in the baseline and is not ok now is ``worse``.  Time and ATE are
compared as ratios: ``d = (current - baseline) / max(baseline, floor)`` (ATE's floor is a micrometre, so
floating-point noise around an exact result is no change).  The gate fails (exit 1)
when any verdict is ``worse``.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd

from wildbench.core.errors import InputError
from wildbench.core.fsutil import atomic_write_json

FORMAT = "wildbench-baseline/1"
Verdict = Literal["better", "worse", "equivalent", "inconclusive"]


@dataclass(kw_only=True, frozen=True)
class GateMetric:
    column: str
    better: Literal["higher", "lower"]
    tolerance: float
    relative: bool = False  # compare current / baseline - 1 instead of the difference
    #: with ``relative``: changes are measured against at least this value, so that values at the level of
    #: floating-point noise (an exact reference's ATE of 1e-15 m) never count as a relative change
    floor: float = 0.0


#: Gate metrics and default tolerances: no registered frame lost, no extra model, break or outlier frame,
#: ATE within 10 % relative (changes measured against at least a micrometre), time within 2x (ratio).
DEFAULT_GATE: tuple[GateMetric, ...] = (
    GateMetric(column="n_registered", better="higher", tolerance=0.0),
    GateMetric(column="n_models", better="lower", tolerance=0.0),
    GateMetric(column="n_breaks", better="lower", tolerance=0.0),
    GateMetric(column="n_outliers", better="lower", tolerance=0.0),
    GateMetric(column="ate_rmse", better="lower", tolerance=0.10, relative=True, floor=1e-6),
    GateMetric(column="wall_s", better="lower", tolerance=1.0, relative=True),
)


@dataclass(kw_only=True)
class Finding:
    sequence: str
    method: str
    metric: str
    verdict: Verdict
    baseline: float | None
    current: float | None
    interval: tuple[float, float] | None = None
    note: str = ""


def gate_metrics(overrides: dict[str, float] | None = None) -> tuple[GateMetric, ...]:
    """Default gate metrics with tolerances replaced from ``overrides`` (unknown names rejected)."""
    overrides = dict(overrides or {})
    known = {m.column for m in DEFAULT_GATE}
    unknown = set(overrides) - known
    if unknown:
        raise InputError(None, f"unknown gate metric(s) {', '.join(sorted(unknown))}; known: {', '.join(sorted(known))}")
    return tuple(dataclasses.replace(m, tolerance=float(overrides.get(m.column, m.tolerance))) for m in DEFAULT_GATE)


def _key(sequence: str, method: str) -> str:
    return f"{sequence}|{method}"


def baseline_from_runs(runs: pd.DataFrame, metrics: tuple[GateMetric, ...] = DEFAULT_GATE) -> dict:
    """The baseline document of a results table."""
    entries = {}
    for (sequence, method), group in runs.sort_values("seed").groupby(["sequence", "method"], sort=False):
        entry = {"seeds": [int(s) for s in group["seed"]], "status": [str(s) for s in group["status"]]}
        for m in metrics:
            if m.column in group:
                entry[m.column] = [None if pd.isna(v) else float(v) for v in group[m.column]]
        entries[_key(str(sequence), str(method))] = entry
    return {"format": FORMAT, "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "metrics": [m.column for m in metrics], "entries": entries}


def write_baseline(path: Path, runs: pd.DataFrame, *, merge: bool = False) -> None:
    """Write the baseline of ``runs``; with ``merge``, each value the worse of it and the existing file's
    (:func:`merge_worse`)."""
    document = baseline_from_runs(runs)
    if merge and Path(path).exists():
        document = merge_worse(read_baseline(path), document)
    atomic_write_json(Path(path), document)


def merge_worse(old: dict, new: dict, metrics: tuple[GateMetric, ...] = DEFAULT_GATE) -> dict:
    """A baseline whose every value is the worse of ``old``'s and ``new``'s for the same sequence, method and
    seed (a status that is not ``ok`` is worse than ``ok``): one baseline for machines whose floating point
    differs, which each then meet.  Entries or seeds in only one of them are taken as they are; a merged
    entry keeps the old entry's metrics."""
    better = {m.column: m.better for m in metrics}
    entries = dict(old["entries"])
    for key, entry in new["entries"].items():
        if key not in entries:
            entries[key] = entry
            continue
        columns = [c for c in better if c in entries[key]]
        rows = _rows(entries[key], columns)
        for seed, (status, values) in _rows(entry, columns).items():
            if seed not in rows:
                rows[seed] = (status, values)
                continue
            old_status, old_values = rows[seed]
            rows[seed] = (old_status if status == "ok" else status,
                          {c: _worse(better[c], old_values[c], values[c]) for c in columns})
        seeds = list(rows)
        entries[key] = {"seeds": seeds, "status": [rows[s][0] for s in seeds],
                        **{c: [rows[s][1][c] for s in seeds] for c in columns}}
    return {"format": FORMAT, "created": new["created"], "merged_from": [old.get("created"), new["created"]],
            "metrics": new["metrics"], "entries": entries}


def _rows(entry: dict, columns: list[str]) -> dict[int, tuple[str, dict[str, float | None]]]:
    """A baseline entry as seed -> (status, {column: value}) (None where the entry lacks the column)."""
    return {seed: (entry["status"][k], {c: (entry.get(c) or [None] * len(entry["seeds"]))[k] for c in columns})
            for k, seed in enumerate(entry["seeds"])}


def _worse(better: str, a: float | None, b: float | None) -> float | None:
    if a is None or b is None:
        return a if b is None else b
    return min(a, b) if better == "higher" else max(a, b)


def read_baseline(path: Path) -> dict:
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(path, "baseline file does not exist (create it with --update)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"cannot read baseline ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(path, f"not a {FORMAT} file: expected a JSON object with format and entries, "
                               f"got a {type(data).__name__} (write one with --update)")
    if data.get("format") != FORMAT:
        raise InputError(path, f"format: {data.get('format')!r}, expected {FORMAT!r} (write one with --update)")
    if not isinstance(data.get("entries"), dict):
        raise InputError(path, f"entries: expected an object of 'sequence|method' entries, got {data.get('entries')!r}")
    for key, entry in data["entries"].items():
        _check_entry(path, key, entry)
    return data


def _check_entry(path: Path, key: str, entry: object) -> None:
    """Raise :class:`InputError` naming ``entries.<key>.<field>`` unless ``entry`` is a well-formed entry."""
    where = f"entries.{key}"
    if not isinstance(entry, dict):
        raise InputError(path, f"{where}: expected an object with seeds and status, got {entry!r}")
    seeds, status = entry.get("seeds"), entry.get("status")
    if not isinstance(seeds, list) or not all(isinstance(s, int) and not isinstance(s, bool) for s in seeds):
        raise InputError(path, f"{where}.seeds: expected a list of integer seeds, got {seeds!r}")
    if not isinstance(status, list) or len(status) != len(seeds) or not all(isinstance(v, str) for v in status):
        raise InputError(path, f"{where}.status: expected a list of {len(seeds)} status names, got {status!r}")
    for metric in DEFAULT_GATE:
        values = entry.get(metric.column)
        if values is None:
            continue
        if (not isinstance(values, list) or len(values) != len(seeds)
                or not all(v is None or (isinstance(v, (int, float)) and not isinstance(v, bool)) for v in values)):
            raise InputError(path, f"{where}.{metric.column}: expected a list of {len(seeds)} numbers or nulls, "
                                   f"got {values!r}")


def _signed_change(metric: GateMetric, base: np.ndarray, cur: np.ndarray) -> np.ndarray:
    if metric.relative:
        scale = np.maximum(np.abs(base), metric.floor)
        change = (cur - base) / np.where(scale == 0, np.nan, scale)
    else:
        change = cur - base
    return change if metric.better == "lower" else -change


def paired_bootstrap(d: np.ndarray, seed: int = 0, resamples: int = 2000) -> tuple[float, float]:
    """95 % bootstrap interval of the mean of paired differences ``d``."""
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, len(d), size=(resamples, len(d)))].mean(axis=1)
    return float(np.quantile(means, 0.025)), float(np.quantile(means, 0.975))


def verdict_for(d: np.ndarray, tolerance: float) -> tuple[Verdict, tuple[float, float] | None]:
    d = d[np.isfinite(d)]
    if len(d) == 0:
        return "inconclusive", None
    if len(d) == 1:
        value = float(d[0])
        return ("worse" if value > tolerance else "better" if value < -tolerance else "equivalent"), None
    lo, hi = paired_bootstrap(d)
    if lo > tolerance:
        return "worse", (lo, hi)
    if hi < -tolerance:
        return "better", (lo, hi)
    if -tolerance <= lo and hi <= tolerance:
        return "equivalent", (lo, hi)
    return "inconclusive", (lo, hi)


def compare_to_baseline(runs: pd.DataFrame, baseline: dict,
                        metrics: tuple[GateMetric, ...] = DEFAULT_GATE) -> list[Finding]:
    """Findings for every (sequence, method) present in both, plus missing entries as ``worse``."""
    current = baseline_from_runs(runs, metrics)["entries"]
    findings: list[Finding] = []
    for key, base in baseline["entries"].items():
        sequence, _, method = key.partition("|")
        cur = current.get(key)
        if cur is None:
            findings.append(Finding(sequence=sequence, method=method, metric="run", verdict="worse", baseline=None,
                                    current=None, note="missing from this compare"))
            continue
        base_status = dict(zip(base["seeds"], base["status"]))
        cur_status = dict(zip(cur["seeds"], cur["status"]))
        newly_failed = [s for s, st in cur_status.items() if st != "ok" and base_status.get(s) == "ok"]
        if newly_failed:
            findings.append(Finding(sequence=sequence, method=method, metric="status", verdict="worse",
                                    baseline=None, current=None, note=f"seed(s) {newly_failed} no longer ok"))
        paired = [s for s in cur["seeds"] if s in base_status and base_status[s] == "ok" and cur_status[s] == "ok"]
        for metric in metrics:
            if metric.column not in base or metric.column not in cur:
                continue
            b = dict(zip(base["seeds"], base[metric.column]))
            c = dict(zip(cur["seeds"], cur[metric.column]))
            pairs = [(b[s], c[s]) for s in paired if b.get(s) is not None and c.get(s) is not None]
            if not pairs:
                continue
            bv, cv = np.array(pairs, dtype=float).T
            verdict, interval = verdict_for(_signed_change(metric, bv, cv), metric.tolerance)
            findings.append(Finding(sequence=sequence, method=method, metric=metric.column, verdict=verdict,
                                    baseline=float(bv.mean()), current=float(cv.mean()), interval=interval))
    return findings


def format_findings(findings: list[Finding], only_changes: bool = False) -> str:
    """A readable diff: one line per finding, worse first."""
    order = {"worse": 0, "inconclusive": 1, "better": 2, "equivalent": 3}
    lines = []
    for f in sorted(findings, key=lambda f: (order[f.verdict], f.sequence, f.method, f.metric)):
        if only_changes and f.verdict == "equivalent":
            continue
        values = ""
        if f.baseline is not None:
            values = f"  baseline {f.baseline:.6g} -> current {f.current:.6g}"
        if f.interval is not None:
            values += f"  (95% CI of change [{f.interval[0]:+.4g}, {f.interval[1]:+.4g}])"
        mark = {"worse": "WORSE", "better": "better", "equivalent": "same", "inconclusive": "inconclusive"}[f.verdict]
        lines.append(f"{mark:>12}  {f.sequence} / {f.method} / {f.metric}{values}{'  ' + f.note if f.note else ''}")
    return "\n".join(lines)
