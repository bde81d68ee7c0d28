"""The results table of a compare: one tidy row per run, and the aggregate over seeds.

Columns of a row:

* identity: ``sequence``, ``method`` (the method *label* of the suite),
  ``method_name`` (the reconstructor), ``seed``, ``config`` (the suite's
  overrides as JSON), ``config_hash``, ``code_version``, ``run_key``,
  ``sequence_hash``, ``sequence_spec``, ``sequence_path``, ``n_frames``, ``run_dir``
  (relative to the compare folder);
* the run: ``status``, ``error``, ``reference``, ``input`` (the input
  condition the run recorded in ``details.priors``: ``monocular``, ``rgbd``,
  ``simulated-depth`` or ``learned-depth``, see
  :mod:`reconstructors.priors.settings`; empty for methods that record no
  priors), ``n_models``, ``n_registered``, timings ``wall_s``, ``cpu_s``,
  ``peak_rss_mb``, ``started_at``, ``finished_at``;
* every column of ``metrics.evaluate.evaluate_run(run_dir, sequence).to_flat()``
  (they take precedence over the run columns of the same name), per-stage
  timings ``time_<stage>_s`` / ``cpu_<stage>_s`` among them;
* ``machine_<key>`` (where the run ran) and ``version_<package>``.

The aggregate has ``n_runs``, ``n_ok``, ``seeds``, ``statuses``, ``inputs``
(the input conditions of the label's runs) and ``<column>_mean/std/min/max``
per numeric column.

The table holds the rows of the compare's own runs, then those of the other
finished run folders earlier compares left under ``runs/`` (a compare of a
subset of methods, sequences or seeds keeps them; delete a run folder to
drop its row).

Rows are cached in ``.rows/<key>.json`` beside the run folders, keyed by the
bytes of ``result.json`` and the metrics code, so a rerun does not
recompute metrics of finished runs.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from wildbench.core.fsutil import atomic_write_bytes, atomic_write_json

if TYPE_CHECKING:
    import pandas as pd

    from wildbench.app.runner.plan import Plan, RunTask
    from wildbench.core.sequence import Sequence

RESULTS = "results"
AGGREGATE = "aggregate"
GROUP_COLUMNS = ["sequence", "method", "method_name"]
#: Numeric columns that are not results to aggregate over seeds (also every ``machine_`` and ``version_`` column).
NOT_AGGREGATED = {"seed", "n_frames", "reference", "has_gt", "n_gt_frames"}
#: Version of the row layout: part of a cached row's fingerprint, so rows cached before a column was added are redone.
ROW_FORMAT = "2"
#: ``details.priors.depth.depth`` -> input condition, for run folders written before priors recorded ``input``.
INPUT_OF_DEPTH = {"off": "monocular", "file": "rgbd", "oracle": "simulated-depth", "learned": "learned-depth"}
IDENTITY_COLUMNS = ("sequence", "method", "method_name", "seed", "config", "config_hash", "code_version",
                    "run_key", "sequence_hash", "sequence_spec", "sequence_path", "n_frames", "run_dir")


def metrics_fingerprint() -> str:
    """A hash of the metrics code: the ``metrics`` package sources and the PSNR protocol below them
    (:mod:`wildbench.core.psnr_protocol`, shared with the nerfstudio export)."""
    import metrics
    from wildbench.core import psnr_protocol

    h = hashlib.sha256()
    for path in sorted(Path(metrics.__file__).parent.rglob("*.py")) + [Path(psnr_protocol.__file__)]:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def _first_line(text: str | None) -> str | None:
    return text.strip().splitlines()[0] if text and text.strip() else None


def input_condition(result: dict[str, Any]) -> str | None:
    """The input condition a run recorded (``details.priors.input``), or ``None`` when it records no priors."""
    priors = (result.get("details") or {}).get("priors")
    if not isinstance(priors, dict):
        return None
    if priors.get("input"):
        return str(priors["input"])
    depth = (priors.get("depth") or {}).get("depth") if isinstance(priors.get("depth"), dict) else None
    return INPUT_OF_DEPTH.get(str(depth)) if depth is not None else None


def base_row(task: "RunTask", result: dict[str, Any]) -> dict[str, Any]:
    """The columns that come from the task and ``result.json``."""
    row: dict[str, Any] = {
        "sequence": task.sequence, "method": task.label, "method_name": task.method, "seed": task.seed,
        "config": json.dumps(task.overrides, sort_keys=True), "config_hash": task.config_hash,
        "code_version": task.code_version, "run_key": task.key, "sequence_hash": task.sequence_hash,
        "sequence_spec": task.sequence_spec, "sequence_path": task.sequence_path, "n_frames": task.n_frames,
        "run_dir": task.rel_dir,
        "status": result.get("status"), "error": _first_line(result.get("error")),
        "reference": int(bool(result.get("reference", False))), "input": input_condition(result),
        "n_models": len(result.get("models") or []),
        "n_registered": (result.get("models") or [{}])[0].get("n_images", 0) if result.get("models") else 0,
        "wall_s": result.get("wall_s"), "cpu_s": result.get("cpu_s"), "peak_rss_mb": result.get("peak_rss_mb"),
        "started_at": result.get("started_at"), "finished_at": result.get("finished_at"),
    }
    return row


def metrics_columns(run_dir: Path, sequence: "Sequence | None", psnr: bool = False) -> dict[str, Any]:
    """``evaluate_run(...).to_flat()``, also written as the run's ``metrics.json``, plus the PSNR proxy
    columns of ``psnr.json`` (computed first when ``psnr`` is asked for and the file is missing).
    """
    from metrics.evaluate import evaluate_run, write_metrics

    metrics = evaluate_run(run_dir, sequence)
    write_metrics(run_dir, metrics)
    flat = dict(metrics.to_flat())
    from metrics.psnr import psnr_for_run, read_psnr, write_psnr

    result = read_psnr(run_dir)
    if result is None and psnr:
        result = psnr_for_run(run_dir, sequence)
        write_psnr(run_dir, result)
    if result is not None:
        flat.update(result.columns())
    return flat


def make_row(task: "RunTask", sequence: "Sequence | None") -> dict[str, Any]:
    """The full results-table row of a finished run."""
    result = json.loads((task.run_dir / "result.json").read_text())
    row = base_row(task, result)
    try:
        metrics = metrics_columns(task.run_dir, sequence, psnr=task.psnr)
        row["metrics_error"] = None
    except Exception as exc:  # noqa: BLE001 - a metrics bug must not lose the run's row
        metrics = {}
        row["metrics_error"] = f"{type(exc).__name__}: {exc}"
    identity = set(IDENTITY_COLUMNS)
    row.update({k: v for k, v in metrics.items() if k not in identity})
    for key, value in (result.get("machine") or {}).items():
        row[f"machine_{key}"] = value
    for key, value in (result.get("versions") or {}).items():
        row[f"version_{key}"] = value
    return row


def _row_path(task: "RunTask") -> Path:
    return Path(task.out_dir) / ".rows" / f"{task.key}.json"


def _fingerprint(task: "RunTask") -> str:
    data = (task.run_dir / "result.json").read_bytes()
    psnr_file = task.run_dir / "psnr.json"
    if task.psnr or psnr_file.is_file():  # a row with PSNR columns is current only with the same psnr.json
        data += b"psnr:" + (psnr_file.read_bytes() if psnr_file.is_file() else b"to compute")
    return hashlib.sha256(data).hexdigest()[:16] + "-" + metrics_fingerprint() + "-r" + ROW_FORMAT


def cached_row(task: "RunTask", sequence: "Sequence | None") -> dict[str, Any]:
    """The row of a finished run, from ``.rows/`` when it is current, else computed and cached."""
    path = _row_path(task)
    fingerprint = _fingerprint(task)
    try:
        cached = json.loads(path.read_text())
        if cached.get("fingerprint") == fingerprint:
            return cached["row"]
    except (OSError, ValueError, KeyError):
        pass
    row = make_row(task, sequence)
    atomic_write_json(path, {"fingerprint": fingerprint, "row": row})
    return row


def collect(plan: "Plan") -> "pd.DataFrame":
    """One row per finished run of ``plan`` (plan order); runs not finished are left out.

    The rows of finished runs that earlier compares left in the same folder (other methods,
    sequences or seeds) follow, so a compare of a subset does not drop them from the table.
    """
    import pandas as pd

    from wildbench.app.runner.plan import is_done
    from wildbench.core.sequence import Sequence

    sequences: dict[str, Sequence | None] = {}

    def sequence_of(task: "RunTask") -> "Sequence | None":
        if task.sequence_path not in sequences:
            try:
                sequences[task.sequence_path] = Sequence.load(task.sequence_path, check="none")
            except Exception:  # noqa: BLE001 - the sequence may have moved; metrics then go without it
                sequences[task.sequence_path] = None
        return sequences[task.sequence_path]

    rows = []
    for task in plan.tasks:
        if is_done(task):
            rows.append(cached_row(task, sequence_of(task)))
    for task in earlier_tasks(plan):
        try:
            rows.append(cached_row(task, sequence_of(task)))
        except (OSError, ValueError):  # the folder went away or was rewritten meanwhile
            continue
    return pd.DataFrame(rows, columns=_column_order(rows))


def earlier_tasks(plan: "Plan") -> list["RunTask"]:
    """Tasks of the finished run folders under ``plan.out_dir/runs`` that are not runs of ``plan``.

    A task is rebuilt from the run's cached row (``.rows/<key>.json``, which holds the suite's
    overrides) or, without one, from the identity its ``result.json`` records.
    """
    from wildbench.app.runner.plan import RunTask, completed_key

    out = Path(plan.out_dir)
    own = {task.rel_dir for task in plan.tasks}
    tasks = []
    for result_file in sorted((out / "runs").glob("*/*/seed-*/result.json")):
        run_dir = result_file.parent
        rel = run_dir.relative_to(out).as_posix()
        key = completed_key(run_dir)
        if rel in own or key is None:
            continue
        try:
            result = json.loads(result_file.read_text())
            identity = result["details"]["compare"]
            try:
                cached = json.loads((out / ".rows" / f"{key}.json").read_text())["row"]
            except (OSError, ValueError, KeyError, TypeError):
                cached = {}
            if cached.get("run_key") != key or cached.get("run_dir") != rel:
                cached = {}
            sequence = result.get("sequence") or {}
            tasks.append(RunTask(
                key=key, sequence=identity["sequence"], sequence_spec=identity.get("sequence_spec", ""),
                sequence_path=cached.get("sequence_path") or sequence.get("path", ""),
                sequence_hash=identity["sequence_hash"], n_frames=int(sequence.get("n_frames", 0)),
                label=identity["label"], method=identity["method"],
                overrides=json.loads(cached["config"]) if cached.get("config") else {},
                config=result.get("config") or {}, config_hash=identity["config_hash"], seed=int(identity["seed"]),
                code_version=identity["code_version"], out_dir=str(out), timeout_s=0.0))
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if tasks[-1].rel_dir != rel:  # not where this identity's runs live: not a run of a compare here
            tasks.pop()
    return tasks


def _column_order(rows: list[dict[str, Any]]) -> list[str]:
    """Identity and run columns first, then metrics, stages, machine and versions (first-seen order within each)."""
    seen = list(dict.fromkeys(k for row in rows for k in row))

    def is_stage(c: str) -> bool:  # metrics.evaluate's per-stage timings
        return c.startswith(("time_", "cpu_")) and c != "cpu_s"

    rank = [lambda c: not is_stage(c) and not c.startswith(("machine_", "version_")), is_stage,
            lambda c: c.startswith("machine_"), lambda c: c.startswith("version_")]
    return [c for test in rank for c in seen if test(c)]


def aggregate(runs: "pd.DataFrame") -> "pd.DataFrame":
    """Per (sequence, method label): ``n_runs``, ``n_ok`` and mean/std/min/max over seeds of every numeric column."""
    import pandas as pd

    if runs.empty:
        return pd.DataFrame(columns=GROUP_COLUMNS + ["n_runs", "n_ok"])
    numeric = [c for c in runs.columns if c not in NOT_AGGREGATED and c not in GROUP_COLUMNS
               and not c.startswith(("machine_", "version_"))
               and pd.api.types.is_numeric_dtype(runs[c]) and not pd.api.types.is_bool_dtype(runs[c])]
    grouped = runs.groupby(GROUP_COLUMNS, sort=False, dropna=False)
    out = grouped.agg(n_runs=("seed", "size"), n_ok=("status", lambda s: int((s == "ok").sum())),
                      seeds=("seed", lambda s: ",".join(str(int(v)) for v in sorted(s))),
                      statuses=("status", lambda s: ",".join(sorted(set(map(str, s)))))).reset_index()
    if "input" in runs.columns:  # the input conditions of the label's runs (one, unless its runs differ)
        inputs = grouped["input"].agg(lambda s: ",".join(sorted(set(map(str, s.dropna())))) or None)
        out = out.merge(inputs.rename("inputs").reset_index(), on=GROUP_COLUMNS, how="left")
    if numeric:
        stats = grouped[numeric].agg(["mean", "std", "min", "max"])
        stats.columns = [f"{col}_{stat}" for col, stat in stats.columns]
        stats = stats.copy()  # one block: reset_index on the many-block frame of agg() warns and is slow
        out = out.merge(stats.reset_index(), on=GROUP_COLUMNS, how="left")
    return out


def arrow_safe(df: "pd.DataFrame") -> "pd.DataFrame":
    """Object columns made uniform for Parquet: numbers (and booleans) as numbers, anything else as text."""
    import pandas as pd

    out = df.copy()
    for col in out.columns:
        if out[col].dtype != object:
            continue
        values = out[col].dropna()
        if len(values) and all(isinstance(v, (bool, int, float)) for v in values):
            out[col] = pd.to_numeric(out[col].map(lambda v: float(v) if isinstance(v, bool) else v))
        elif len(values) and not all(isinstance(v, str) for v in values):
            out[col] = out[col].map(lambda v: v if v is None or isinstance(v, str) or v != v else json.dumps(v)
                                    if isinstance(v, (list, dict)) else str(v))
    return out


def _write_table(df: "pd.DataFrame", out_dir: Path, stem: str) -> list[Path]:
    import io

    df = arrow_safe(df)
    parquet, csv = out_dir / f"{stem}.parquet", out_dir / f"{stem}.csv"
    buffer = io.BytesIO()
    df.to_parquet(buffer, index=False)
    atomic_write_bytes(parquet, buffer.getvalue())
    atomic_write_bytes(csv, df.to_csv(index=False).encode())
    return [parquet, csv]


def write_tables(plan: "Plan") -> tuple["pd.DataFrame", "pd.DataFrame", list[Path]]:
    """Collect the rows of ``plan`` and write ``results`` and ``aggregate`` as Parquet and CSV."""
    runs = collect(plan)
    agg = aggregate(runs)
    written = _write_table(runs, plan.out_dir, RESULTS) + _write_table(agg, plan.out_dir, AGGREGATE)
    return runs, agg, written


def volatile_columns(df: "pd.DataFrame") -> list[str]:
    """Columns that differ between two identical runs (timings, memory, dates, machine)."""
    out = []
    for col in df.columns:
        if (col in ("wall_s", "cpu_s", "peak_rss_mb", "started_at", "finished_at") or col.startswith("machine_")
                or col.startswith("stage_") or "time" in col or col.endswith("_s") or "rss" in col
                or col.startswith("wall_s_") or col.startswith("cpu_s_") or col.startswith("peak_rss")):
            out.append(col)
    return out


def stable_view(df: "pd.DataFrame") -> "pd.DataFrame":
    """``df`` without volatile columns, sorted by run, for comparing two compares."""
    keep = [c for c in df.columns if c not in volatile_columns(df)]
    return df[keep].sort_values(["sequence", "method", "seed"]).reset_index(drop=True)
