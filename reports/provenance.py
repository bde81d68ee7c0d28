"""What produced a report's numbers: dates, code, machines, seeds, limits, suite, versions and configs.

:func:`collect_provenance` reads it from the compare folder: the results
table (``started_at``/``finished_at``, ``seed``, ``config``, ``config_hash``,
``code_version``, ``machine_*`` and ``version_*`` columns), each run's
``result.json`` (``versions``, ``machine``, ``config``, ``seed``, and
``details.harness``: the git commit, whether the tree had uncommitted edits,
the timeout and memory limit the run had) and ``compare.json`` (the last
compare's suite, with the suite file's path and SHA-256, its limits, its
wildbench version and git commit).  Nothing is guessed: a fact that only
``compare.json`` records (runs written before ``details.harness``) is
reported as the last compare's, and where runs disagree (two machines, two
commits, two versions of a package) every value is listed with its number of
runs, never one picked.

:func:`provenance_items` turns it into ``(label, text)`` lines shared by the
Markdown, HTML and LaTeX outputs; ``report.json`` holds the dict itself.
"""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Iterable

import pandas as pd

from reports.load import CompareResults
from reports.tables import reference_methods

MACHINE_KEYS = ("cpu", "cores", "memory_gb", "platform")


def _missing(value: Any) -> bool:
    try:
        return value is None or bool(pd.isna(value))
    except (TypeError, ValueError):  # lists, dicts
        return False


def _plain(value: Any) -> Any:
    """numpy scalars as Python values (JSON), integral floats as ints."""
    if hasattr(value, "item") and not isinstance(value, (list, dict, str)):
        value = value.item()
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def _counts(values: Iterable[Any]) -> list[dict[str, Any]]:
    """``[{"value": v, "runs": n}]`` of the distinct values, in first-seen order (missing values left out)."""
    counter: Counter = Counter()
    order: list[str] = []
    keep: dict[str, Any] = {}
    for value in values:
        if _missing(value):
            continue
        value = _plain(value)
        key = json.dumps(value, sort_keys=True, default=str)
        if key not in keep:
            keep[key] = value
            order.append(key)
        counter[key] += 1
    return [{"value": keep[k], "runs": counter[k]} for k in order]


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _prefixed(row: pd.Series, prefix: str) -> dict[str, Any]:
    return {k[len(prefix):]: _plain(v) for k, v in row.items() if k.startswith(prefix) and not _missing(v)}


def _run_records(results: CompareResults) -> list[dict[str, Any]]:
    """One record per run: the results-table row completed (and corrected) by its ``result.json``."""
    records = []
    for _, row in results.runs.iterrows():
        folder = results.run_dir(row)
        result = _read_json(folder / "result.json") if folder is not None else {}
        details = result.get("details") if isinstance(result.get("details"), dict) else {}
        harness = details.get("harness") if isinstance(details.get("harness"), dict) else {}
        machine = result.get("machine") if isinstance(result.get("machine"), dict) else _prefixed(row, "machine_")
        versions = result.get("versions") if isinstance(result.get("versions"), dict) else _prefixed(row, "version_")
        config = row.get("config")
        try:
            overrides = json.loads(config) if isinstance(config, str) and config else {}
        except ValueError:
            overrides = {"unparsed": config}
        records.append({
            "sequence": str(row["sequence"]), "method": str(row["method"]),
            "method_name": str(row.get("method_name", row["method"])) if not _missing(row.get("method_name"))
            else str(row["method"]),
            "seed": int(row["seed"]), "status": str(row["status"]),
            "started_at": row.get("started_at") if not _missing(row.get("started_at")) else result.get("started_at"),
            "finished_at": row.get("finished_at") if not _missing(row.get("finished_at"))
            else result.get("finished_at"),
            "overrides": overrides, "config_hash": _plain(row.get("config_hash")),
            "code_version": _plain(row.get("code_version")), "config_full": result.get("config"),
            "machine": machine, "versions": versions,
            "git_commit": harness.get("git_commit"), "git_dirty": harness.get("git_dirty"),
            "harness_recorded": bool(harness),
            "timeout_s": harness.get("timeout_s"), "memory_limit_gb": harness.get("memory_limit_gb"),
        })
    return records


def _date_range(records: list[dict[str, Any]]) -> tuple[str | None, str | None]:
    starts = pd.to_datetime(pd.Series([r["started_at"] for r in records], dtype=object), utc=True, errors="coerce")
    ends = pd.to_datetime(pd.Series([r["finished_at"] for r in records], dtype=object), utc=True, errors="coerce")
    first = starts.min() if starts.notna().any() else None
    last = ends.max() if ends.notna().any() else None
    fmt = lambda t: t.isoformat() if t is not None and not pd.isna(t) else None  # noqa: E731
    return fmt(first), fmt(last)


def _machine_key(machine: dict[str, Any]) -> dict[str, Any]:
    return {k: _plain(machine.get(k)) for k in MACHINE_KEYS}


def _suite(compare: dict[str, Any], root: Path) -> dict[str, Any] | None:
    suite = compare.get("suite")
    if not isinstance(suite, dict):
        return None
    source = suite.get("source")
    path = suite.get("source_path")
    sha = suite.get("source_sha256")
    out: dict[str, Any] = {"source": source, "path": path, "sha256": sha, "sha256_recorded": sha is not None}
    if sha is None and isinstance(source, str) and not source.startswith("<"):
        # compare.json written before the hash was recorded: the file as it is now, said to be so
        candidates = [Path(source)] if Path(source).is_absolute() else [Path.cwd() / source, root / source]
        for candidate in candidates:
            try:
                now = hashlib.sha256(candidate.read_bytes()).hexdigest()
            except OSError:
                continue
            if now:
                out["path"], out["sha256_now"] = str(candidate.resolve()), now
                break
    return out


def collect_provenance(results: CompareResults, built_at: str | None = None) -> dict[str, Any]:
    """The provenance of a compare folder's runs (see the module docstring); JSON-serialisable."""
    records = _run_records(results)
    compare = _read_json(results.root / "compare.json")
    suite_limits = compare.get("suite") if isinstance(compare.get("suite"), dict) else {}
    references = reference_methods(results.runs)
    first, last = _date_range(records)
    disagreements: list[str] = []

    commits = _counts(r["git_commit"] for r in records)
    unrecorded = sum(1 for r in records if not r["git_commit"])
    dirty = sum(1 for r in records if r["git_dirty"])
    if len(commits) > 1:
        disagreements.append("runs come from %d git commits: " % len(commits)
                             + ", ".join(f"{c['value'][:12]} ({_n(c['runs'])})" for c in commits))
    machines = []
    for entry in _counts(_machine_key(r["machine"]) for r in records if r["machine"]):
        hosts = sorted({str(r["machine"]["hostname"]) for r in records if r["machine"].get("hostname")
                        and _machine_key(r["machine"]) == entry["value"]})
        machines.append(entry["value"] | {"hostnames": hosts, "runs": entry["runs"]})
    if len(machines) > 1:
        disagreements.append(f"runs ran on {len(machines)} different machines (see Machine)")

    packages = list(dict.fromkeys(k for r in records for k in r["versions"]))
    versions = {p: _counts(r["versions"].get(p) for r in records) for p in packages}
    for package, values in versions.items():
        if len(values) > 1:
            disagreements.append(f"{package} differs between runs: "
                                 + ", ".join(f"{v['value']} ({_n(v['runs'])})" for v in values))
    wildbench_versions = versions.get("wildbench") or _counts([compare.get("wildbench")])

    # each run's limits as it recorded them, else the last compare's (compare.json)
    n_harness = sum(1 for r in records if r["harness_recorded"])
    suite_memory = (suite_limits.get("memory_limit") or "default") if suite_limits else None
    limits = {
        "source": ("result.json (details.harness)" if n_harness == len(records) else
                   "compare.json (the last compare's limits)" if not n_harness else
                   f"result.json (details.harness) for {n_harness} runs, compare.json (the last compare's) for "
                   f"{len(records) - n_harness}") if (n_harness or suite_limits) else "not recorded",
        "timeout_s": _counts(r["timeout_s"] if r["harness_recorded"] else suite_limits.get("timeout")
                             for r in records),
        "memory_limit_gb": _counts((r["memory_limit_gb"] if r["memory_limit_gb"] is not None else "default")
                                   if r["harness_recorded"] else suite_memory for r in records),
    }
    if len(limits["timeout_s"]) > 1:
        disagreements.append("runs had different timeouts: "
                             + ", ".join(f"{v['value']} s ({_n(v['runs'])})" for v in limits["timeout_s"]))
    if len(limits["memory_limit_gb"]) > 1:
        disagreements.append("runs had different memory limits: "
                             + ", ".join(f"{v['value']} ({_n(v['runs'])})" for v in limits["memory_limit_gb"]))

    methods: dict[str, Any] = {}
    for label in dict.fromkeys(r["method"] for r in records):
        mine = [r for r in records if r["method"] == label]
        overrides = _counts(r["overrides"] for r in mine)
        config_hashes = _counts(r["config_hash"] for r in mine)
        code_versions = _counts(r["code_version"] for r in mine)
        full = _counts(r["config_full"] for r in mine)
        method_versions = {p: [v["value"] for v in _counts(r["versions"].get(p) for r in mine)] for p in packages}
        methods[label] = {
            "reconstructor": mine[0]["method_name"], "reference": label in references,
            "config": overrides[0]["value"] if len(overrides) == 1 else [v["value"] for v in overrides],
            "config_hash": [v["value"] for v in config_hashes], "code_version": [v["value"] for v in code_versions],
            "config_full": full[0]["value"] if len(full) == 1 else [v["value"] for v in full],
            "versions": {p: (v[0] if len(v) == 1 else v) for p, v in method_versions.items() if v},
            "seeds": sorted({r["seed"] for r in mine}), "runs": len(mine),
        }
        if len(config_hashes) > 1 or len(overrides) > 1:
            disagreements.append(f"{label}: its runs have {max(len(config_hashes), len(overrides))} different "
                                 "configs")
        if len(code_versions) > 1:
            disagreements.append(f"{label}: its runs come from {len(code_versions)} code versions: "
                                 + ", ".join(f"{v['value']} ({_n(v['runs'])})" for v in code_versions))

    return {
        "built_at": built_at or datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "runs": {"count": len(records), "statuses": dict(Counter(r["status"] for r in records)),
                 "started_first": first, "finished_last": last},
        "wildbench": wildbench_versions,
        "git": {"commits": commits, "runs_without_commit": unrecorded, "runs_with_uncommitted_edits": dirty,
                "last_compare": {"git_commit": compare.get("git_commit"), "git_dirty": compare.get("git_dirty"),
                                 "updated_at": compare.get("updated_at"), "wildbench": compare.get("wildbench")}
                if compare else None},
        "suite": _suite(compare, results.root),
        "machines": machines,
        "seeds": sorted({r["seed"] for r in records}),
        "limits": limits,
        "versions": versions,
        "methods": methods,
        "disagreements": disagreements,
    }


def _n(count: int) -> str:
    return f"{count} run" if count == 1 else f"{count} runs"


def _values(entries: list[dict[str, Any]], unit: str = "", total: int | None = None) -> str:
    if not entries:
        return "not recorded"
    if len(entries) == 1 and (total is None or entries[0]["runs"] == total):
        return f"{entries[0]['value']}{unit}"
    return "; ".join(f"{e['value']}{unit} ({_n(e['runs'])})" for e in entries) + (
        " — runs disagree" if len(entries) > 1 else "")


def _machine_text(machine: dict[str, Any]) -> str:
    memory = machine.get("memory_gb")
    parts = [str(machine.get("cpu") or "unknown CPU"), f"{machine.get('cores', '?')} cores",
             f"{memory} GiB memory" if memory is not None else "memory unknown", str(machine.get("platform") or "")]
    return ", ".join(p for p in parts if p)


def provenance_items(prov: dict[str, Any]) -> list[tuple[str, str]]:
    """``(label, text)`` lines of :func:`collect_provenance`'s dict, as every report format shows them."""
    n = prov["runs"]["count"]
    items: list[tuple[str, str]] = [("Report built", prov["built_at"])]
    statuses = ", ".join(f"{k} {v}" for k, v in prov["runs"]["statuses"].items())
    items.append(("Runs", f"{_n(n)} ({statuses}); the first started {prov['runs']['started_first'] or 'unknown'}, "
                          f"the last finished {prov['runs']['finished_last'] or 'unknown'}"))
    git = prov["git"]
    if git["commits"]:
        text = _values([{"value": c["value"], "runs": c["runs"]} for c in git["commits"]], total=n)
        if git["runs_without_commit"]:
            text += f"; {git['runs_without_commit']} runs record no commit"
        if git["runs_with_uncommitted_edits"]:
            text += f"; {git['runs_with_uncommitted_edits']} runs ran with uncommitted edits in the tree"
    else:
        text = "not recorded by the runs"
    last = git.get("last_compare")
    if last and last.get("git_commit"):
        text += (f" (the last compare, {last.get('updated_at')}, ran at {last['git_commit']}"
                 + (", with uncommitted edits" if last.get("git_dirty") else "") + ")")
    items.append(("Code", f"wildbench {_values(prov['wildbench'], total=n)}; git commit {text}"))
    suite = prov["suite"]
    if suite is None:
        items.append(("Suite", "not recorded (no compare.json)"))
    elif suite.get("sha256"):
        items.append(("Suite", f"{suite.get('path') or suite.get('source')}, sha256 {suite['sha256']}"))
    elif suite.get("sha256_now"):
        items.append(("Suite", f"{suite.get('path')}, sha256 {suite['sha256_now']} (of the file now: compare.json "
                               "records no hash, so the file may have changed since the runs)"))
    else:
        items.append(("Suite", f"{suite.get('source')} (no suite file, or its hash was not recorded)"))
    machines = prov["machines"]
    if not machines:
        items.append(("Machine", "not recorded"))
    elif len(machines) == 1:
        items.append(("Machine", _machine_text(machines[0]) + f" (every run: {_n(machines[0]['runs'])})"))
    else:
        items.append(("Machine", f"runs disagree, {len(machines)} machines: " + "; ".join(
            f"{_machine_text(m)} ({_n(m['runs'])})" for m in machines)))
    seeds = {label: m["seeds"] for label, m in prov["methods"].items()}
    if len({tuple(s) for s in seeds.values()}) <= 1:
        items.append(("Seeds", ", ".join(map(str, prov["seeds"])) + " (every method)"))
    else:
        items.append(("Seeds", "; ".join(f"{label}: {', '.join(map(str, s))}" for label, s in seeds.items())))
    limits = prov["limits"]
    memory = [{"value": ("80 % of the machine's memory (default)" if e["value"] == "default" else f"{e['value']} GiB"),
               "runs": e["runs"]} for e in limits["memory_limit_gb"]]
    items.append(("Limits", f"timeout {_values(limits['timeout_s'], ' s', total=n)} per run, memory limit "
                            f"{_values(memory, total=n)} per run (from {limits['source']})"))
    common = {p: v[0]["value"] for p, v in prov["versions"].items() if len(v) == 1}
    differing = {p: v for p, v in prov["versions"].items() if len(v) > 1}
    text = ", ".join(f"{p} {v}" for p, v in common.items()) or "not recorded"
    if differing:
        text += "; differing between runs: " + "; ".join(f"{p} {_values(v)}" for p, v in differing.items())
    items.append(("Package versions", text + (" (every run of every method)" if common and not differing else "")))
    for label, method in prov["methods"].items():
        config = method["config"]
        config_text = json.dumps(config, sort_keys=True) if not isinstance(config, list) else \
            " or ".join(json.dumps(c, sort_keys=True) for c in config) + " (runs disagree)"
        own = {p: v for p, v in method["versions"].items() if isinstance(v, list) or common.get(p) != v}
        text = (f"reconstructor {method['reconstructor']}" + (" (reference: reads the ground truth)"
                                                              if method["reference"] else "")
                + f"; config overrides {config_text}"
                + (f" (config hash {', '.join(map(str, method['config_hash']))})" if method["config_hash"] else "")
                + (f"; code {', '.join(map(str, method['code_version']))}" if method["code_version"] else "")
                + f"; seeds {', '.join(map(str, method['seeds']))} ({_n(method['runs'])})"
                + ("; package versions as above" if not own else
                   "; package versions " + ", ".join(f"{p} {v}" for p, v in own.items())))
        items.append((f"Method {label}", text))
    if prov["disagreements"]:
        items.append(("Runs disagree", "; ".join(prov["disagreements"])))
    return items
