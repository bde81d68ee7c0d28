"""Run a plan: resume, a local process pool or a Dask cluster, the live view, Ctrl-C, the tables.

Scheduling is never done here: ``--jobs N`` is a
:class:`concurrent.futures.ThreadPoolExecutor` of N slots, each driving one
isolated worker process (:func:`wildbench.app.runner.isolate.run_isolated`);
``--cluster`` submits the same function to a Dask distributed scheduler
(``local``: a :class:`distributed.LocalCluster` of N single-threaded
workers), results going through the shared compare folder.
"""

from __future__ import annotations

import fcntl
import json
import os
import shutil
import socket
import threading
import time
import uuid
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Collection, Iterable, Protocol, TextIO

import pandas as pd

from wildbench.app.runner.isolate import WORKER_MODULE, kill_tree, run_isolated, run_on_dask_worker
from wildbench.app.runner.plan import Plan, RunTask, is_done
from wildbench.app.runner.view import FINAL, LiveView, MatrixState
from wildbench.core.errors import ConfigError, InputError
from wildbench.core.fsutil import atomic_write_json, check_writable

FORMAT = "wildbench-compare/1"
#: Statuses of finished runs that ``--retry`` can run again (``all``: every one of them).
RETRYABLE = ("failed", "timeout", "oom", "killed")
MARKER = "compare.json"
INTERRUPT_GRACE_S = 15.0
#: What a worker's command line names: the worker module, and its name before the runner moved into
#: ``wildbench.app`` (a compare killed then may have left such workers running).
WORKER_MODULES = (WORKER_MODULE, "wildbench.runner.worker")


class Backend(Protocol):
    slots: int

    def submit(self, task: RunTask) -> Any: ...

    def stop(self) -> None: ...

    def close(self) -> None: ...


class LocalBackend:
    """N isolated runs at a time on this machine."""

    def __init__(self, jobs: int):
        self.slots = jobs
        self._stop = threading.Event()
        self._pool = ThreadPoolExecutor(max_workers=jobs, thread_name_prefix="wildbench-run")

    def submit(self, task: RunTask) -> Any:
        return self._pool.submit(run_isolated, task, self._stop.is_set)

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskBackend:
    """The same runs on a Dask distributed scheduler (``local``: a LocalCluster with ``jobs`` workers)."""

    def __init__(self, address: str, jobs: int):
        import logging

        from distributed import Client, Event, LocalCluster

        self.cluster = None
        try:
            if address == "local":
                self.cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                            dashboard_address=None, memory_limit=0, silence_logs=logging.ERROR)
                self.client = Client(self.cluster)
            else:
                self.client = Client(address, timeout="10s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise InputError(None, f"--cluster {address}: cannot reach a Dask scheduler ({exc})") from None
        workers = self.client.scheduler_info().get("workers", {})
        self.slots = max(1, sum(int(w.get("nthreads", 1)) for w in workers.values())) if workers else jobs
        self.event_name = f"wildbench-stop-{uuid.uuid4().hex}"
        self._event = Event(self.event_name, client=self.client)
        self._futures: list[Any] = []

    def submit(self, task: RunTask) -> Any:
        future = self.client.submit(run_on_dask_worker, task, self.event_name, pure=False,
                                    key=f"wildbench-run-{task.key}-{uuid.uuid4().hex[:8]}")
        self._futures.append(future)
        return future

    def stop(self) -> None:
        try:
            self._event.set()
            queued = [f for f in self._futures if f.status == "pending"]
            self.client.cancel(queued)
        except Exception:  # noqa: BLE001 - the scheduler may already be gone
            pass

    def close(self) -> None:
        try:
            self.client.close()
        finally:
            if self.cluster is not None:
                self.cluster.close()


@dataclass(kw_only=True)
class CompareSummary:
    plan: Plan
    statuses: dict[str, str]  # key -> final status (ok/failed/timeout/oom/killed), "skipped:<status>", or unfinished
    interrupted: bool = False
    errors: dict[str, str] = field(default_factory=dict)  # key -> harness error (no run folder)
    retried: dict[str, str] = field(default_factory=dict)  # key -> the status it had before this compare
    runs: pd.DataFrame | None = None
    aggregate: pd.DataFrame | None = None
    written: list[Path] = field(default_factory=list)

    def keys_with(self, *statuses: str) -> list[str]:
        return [k for k, s in self.statuses.items() if s in statuses]

    @property
    def ran(self) -> list[str]:
        return self.keys_with(*FINAL)

    @property
    def skipped(self) -> list[str]:
        return [k for k, s in self.statuses.items() if s.startswith("skipped:")]

    @property
    def unfinished(self) -> list[str]:
        return [k for k, s in self.statuses.items() if s not in FINAL and not s.startswith("skipped:")]


class OutputLock:
    """An exclusive ``flock`` on ``DIR/.lock``: one compare per folder (released even by ``kill -9``)."""

    def __init__(self, out_dir: Path):
        self.path = Path(out_dir) / ".lock"
        self._fd: int | None = None

    def __enter__(self) -> "OutputLock":
        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(self._fd, 200).decode(errors="replace").strip()
            os.close(self._fd)
            raise InputError(self.path.parent, f"another compare is running on this folder ({holder or 'unknown'})")
        os.ftruncate(self._fd, 0)
        os.write(self._fd, f"pid {os.getpid()} on {socket.gethostname()}\n".encode())
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)


def check_out_dir(out_dir: Path) -> None:
    """``out_dir`` must be new (and creatable), empty, or an earlier compare folder."""
    check_writable(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(out_dir, "exists and is not a folder")
    if out_dir.is_dir() and any(out_dir.iterdir()) and not (out_dir / MARKER).is_file():
        raise InputError(out_dir, f"exists, is not empty and is not a compare folder (no {MARKER}); "
                         "choose a new or empty folder")


def cleanup_stale(out_dir: Path) -> list[int]:
    """Kill workers a killed compare left running on this host and remove half-written folders; returns killed pids."""
    import psutil

    killed = []
    state_root = out_dir / ".state"
    for progress in state_root.glob("*/progress.json"):
        try:
            data = json.loads(progress.read_text())
            pid = int(data["pid"])
            if data.get("host") != socket.gethostname():
                continue
            proc = psutil.Process(pid)
            if any(name in part for part in proc.cmdline() for name in WORKER_MODULES):
                kill_tree(pid)
                killed.append(pid)
        except (OSError, ValueError, KeyError, TypeError, psutil.Error):
            continue
    shutil.rmtree(state_root, ignore_errors=True)
    runs = out_dir / "runs"
    if runs.is_dir():
        for pattern in ("*/*/.*.staging-*", "*/*/.*.work-*", "*/*/.*.old-*"):
            for path in runs.glob(pattern):
                shutil.rmtree(path, ignore_errors=True)
    return killed


def write_marker(plan: Plan) -> None:
    """``compare.json``: the suite as run, the versions and the list of runs (key, folder)."""
    from wildbench import __version__
    from wildbench.app.runner.provenance import git_commit, git_dirty

    atomic_write_json(plan.out_dir / MARKER, {
        "format": FORMAT, "updated_at": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "wildbench": __version__, "git_commit": git_commit(), "git_dirty": git_dirty(), "suite": plan.suite,
        "sequences": [vars(s) for s in plan.sequences],
        "runs": [{"key": t.key, "run_dir": t.rel_dir, "sequence": t.sequence, "method": t.label, "seed": t.seed}
                 for t in plan.tasks]})


def _result_status(task: RunTask) -> str:
    try:
        return json.loads((task.run_dir / "result.json").read_text())["status"]
    except (OSError, ValueError, KeyError):
        return "failed"


def parse_retry(values: Iterable[str]) -> frozenset[str]:
    """The statuses named by ``--retry`` values (repeated and/or comma lists; ``all``: every retryable one)."""
    wanted: set[str] = set()
    for value in values:
        for name in (part.strip().lower() for part in str(value).split(",")):
            if not name:
                continue
            if name == "all":
                wanted.update(RETRYABLE)
            elif name in RETRYABLE:
                wanted.add(name)
            else:
                raise ConfigError(f"--retry {value}: {name!r} is not one of {', '.join(RETRYABLE)}, all")
    return frozenset(wanted)


def make_backend(jobs: int, cluster: str | None) -> Backend:
    return DaskBackend(cluster, jobs) if cluster else LocalBackend(jobs)


def run_compare(plan: Plan, *, jobs: int = 1, cluster: str | None = None, overwrite: bool = False,
                retry: Collection[str] = (), stream: TextIO | None = None) -> CompareSummary:
    """Run every run of ``plan`` not finished before (all with ``overwrite``), then write the tables.

    ``retry``: statuses (of :data:`RETRYABLE`) whose finished runs are run
    again, e.g. ``{"timeout", "oom"}`` after raising the limits.

    Ctrl-C (KeyboardInterrupt) stops the running workers, keeps what finished,
    writes the tables of the finished runs and returns with ``interrupted``.
    """
    out = plan.out_dir
    check_out_dir(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = CompareSummary(plan=plan, statuses={})
    with OutputLock(out):
        cleanup_stale(out)
        write_marker(plan)
        todo: list[RunTask] = []
        state = MatrixState(plan=plan, slots=jobs)
        for task in plan.tasks:
            if not overwrite and is_done(task):
                status = _result_status(task)
                if status in retry:
                    summary.retried[task.key] = status
                    todo.append(task)
                else:
                    state.skip(task, status)
            else:
                todo.append(task)
        view = LiveView(state, stream)
        n_skipped = len(plan.tasks) - len(todo)
        retried = ""
        if retry:
            counts = Counter(summary.retried.values())
            retried = f" ({len(summary.retried)} retried" + (": " if counts else "") + \
                ", ".join(f"{n} {s}" for s, n in sorted(counts.items())) + ")"
        view.event(f"compare: {len(plan.tasks)} runs ({len(plan.sequences)} sequences x {len(plan.labels)} methods "
                   f"x {len(plan.seeds)} seeds), {n_skipped} finished before, {len(todo)} to run{retried} -> {out}")
        pending: dict[Any, RunTask] = {}
        backend: Backend | None = None
        try:
            if todo:
                backend = make_backend(jobs, cluster)
                state.slots = backend.slots
                pending = {backend.submit(task): task for task in todo}
            while pending:
                _collect_finished(pending, state, summary, view)
                state.poll(list(pending.values()))
                view.draw()
                time.sleep(0.2)
        except KeyboardInterrupt:
            summary.interrupted = True
            view.event("interrupted: stopping the running runs (their results are not kept; a rerun redoes them)")
            if backend is not None:
                backend.stop()
            deadline = time.monotonic() + INTERRUPT_GRACE_S
            while pending and time.monotonic() < deadline:
                _collect_finished(pending, state, summary, view)
                time.sleep(0.1)
            for task in pending.values():
                state.status[task.key] = "interrupted"
                state.running.pop(task.key, None)
        finally:
            if backend is not None:
                backend.close()
        for task in plan.tasks:
            summary.statuses[task.key] = state.status[task.key]
        view.close()
        summary.runs, summary.aggregate, summary.written = _tables(plan)
        try:
            (out / ".state").rmdir()  # only when empty: nothing is running any more
        except OSError:
            pass
    return summary


def _tables(plan: Plan):
    from wildbench.app.runner.results import write_tables

    return write_tables(plan)


def _collect_finished(pending: dict[Any, RunTask], state: MatrixState, summary: CompareSummary,
                      view: LiveView) -> None:
    for future in [f for f in pending if f.done()]:
        task = pending.pop(future)
        try:
            if getattr(future, "cancelled", lambda: False)() or getattr(future, "status", "") == "cancelled":
                raise RuntimeError("cancelled")
            outcome = future.result()
            status, wall = outcome["status"], float(outcome.get("wall_s", 0.0))
        except Exception as exc:  # noqa: BLE001 - a harness/cluster error for one run must not stop the others
            if str(exc) == "cancelled" or type(exc).__name__ == "CancelledError":
                state.status[task.key] = "interrupted"
                state.running.pop(task.key, None)
                continue
            status, wall = "error", 0.0
            summary.errors[task.key] = f"{type(exc).__name__}: {exc}"
        state.finish(task, status, wall)
        if status == "interrupted":
            continue
        done = state.counts()["done"]
        text = f"[{done}/{len(state.plan.tasks)}] {status:<7} {task.name} ({wall:.1f} s)"
        if status == "error":
            text += f": harness error, no run folder: {summary.errors[task.key]}"
        view.event(text)
