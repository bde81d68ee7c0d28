"""The child process of one run: ``python -m wildbench.app.runner.worker STATE_DIR/task.json``.

It builds the reconstructor, limits its own address space
(``RLIMIT_AS``: the address space it has after imports plus the run's
memory limit, inherited by the programs it starts), runs
:func:`wildbench.app.execute.execute` into the run folder, reports progress in
``STATE_DIR/progress.json`` (stage, frames done, frame rate) and computes the
run's results-table row.  A watchdog thread ends the run (and every program
it started) when its parent dies, so a ``kill -9`` of the compare leaves no
orphans behind.  The worker adopts the orphans of the programs it starts
(a child subreaper), so a program that daemonises (``setsid``, double fork)
is still ended when the run ends.
"""

from __future__ import annotations

import json
import os
import resource
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Collection

from wildbench.core.fsutil import atomic_write_json

PROGRESS_FILE = "progress.json"
PROGRESS_INTERVAL_S = 0.5
#: Set to 0 to skip the address-space cap (CUDA reserves far more address space than it uses);
#: the RSS watchdog of the parent still enforces the memory limit.
RLIMIT_ENV = "WILDBENCH_RLIMIT_AS"
PR_SET_CHILD_SUBREAPER = 36


class ProgressFile:
    """A progress callback that writes the current stage, counts and frame rate to a JSON file (throttled)."""

    def __init__(self, path: Path, interval: float = PROGRESS_INTERVAL_S):
        self.path = Path(path)
        self.interval = interval
        self.started = time.time()
        self._stage: str | None = None
        self._stage_t0 = self.started
        self._stage_done0 = 0
        self._last_write = 0.0
        self.write("starting", 0, None)

    def write(self, stage: str, done: int, total: int | None, rate: float | None = None, **info: object) -> None:
        atomic_write_json(self.path, {"pid": os.getpid(), "host": socket.gethostname(), "started": self.started,
                                      "updated": time.time(), "stage": stage, "done": done, "total": total,
                                      "rate": rate, "info": {k: str(v) for k, v in info.items()}})
        self._last_write = time.monotonic()

    def __call__(self, stage: str, done: int, total: int | None = None, **info: object) -> None:
        now = time.monotonic()
        if stage != self._stage:
            self._stage, self._stage_t0, self._stage_done0 = stage, now, done
        elapsed = now - self._stage_t0
        rate = (done - self._stage_done0) / elapsed if elapsed > 0 and done > self._stage_done0 else None
        finished = total is not None and done >= total
        if finished or now - self._last_write >= self.interval or done == self._stage_done0:
            try:
                self.write(stage, done, total, rate, **info)
            except OSError:  # progress is a courtesy; never fail a run for it
                pass


def become_subreaper() -> bool:
    """Make this process adopt its orphaned descendants (Linux ``PR_SET_CHILD_SUBREAPER``).

    A program the run starts that daemonises (``setsid``, a double fork) then
    stays a descendant of this process instead of leaving for init, so that
    :func:`kill_descendants` and the runner's process-tree kill reach it.
    Returns whether it worked (False off Linux).
    """
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_CHILD_SUBREAPER, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def descendants() -> set[int]:
    """The pids of this process's descendants now."""
    import psutil

    try:
        return {child.pid for child in psutil.Process().children(recursive=True)}
    except psutil.Error:
        return set()


def kill_descendants(keep: Collection[int] = ()) -> list[int]:
    """SIGKILL every descendant of this process but ``keep`` and reap the orphans it adopted; returns the pids
    killed."""
    import psutil

    try:
        children = [c for c in psutil.Process().children(recursive=True) if c.pid not in keep]
    except psutil.Error:
        return []
    killed = []
    for child in children:
        try:
            if child.status() != psutil.STATUS_ZOMBIE:
                child.kill()
                killed.append(child.pid)
        except psutil.Error:
            pass
    psutil.wait_procs(children, timeout=5)
    for child in children:  # adopted orphans are this process's children now: collect their exit status
        try:
            os.waitpid(child.pid, os.WNOHANG)
        except ChildProcessError:
            pass
    return killed


def _watch_parent(parent: int, interval: float = 0.5) -> None:
    """End this process and its descendants as soon as the parent process is gone."""
    while True:
        time.sleep(interval)
        if os.getppid() != parent:
            kill_descendants()
            os._exit(3)


def _limit_address_space(limit_bytes: int) -> int:
    """Cap the address space at what the process already maps plus ``limit_bytes``; returns the cap."""
    import psutil

    cap = int(psutil.Process().memory_info().vms + limit_bytes)
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    cap = min(cap, 2**63 - 1)  # a limit beyond any machine (memory_limit = 1e10 GB): the largest setrlimit takes
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    return cap


def main(argv: list[str]) -> int:
    """Run the task described by ``argv[0]`` (a task.json); exit 0 once its run folder is written."""
    parent = os.getppid()
    become_subreaper()
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True, name="parent-watchdog").start()
    task_file = Path(argv[0])
    spec = json.loads(task_file.read_text())
    from wildbench.app.runner.plan import RunTask

    task = RunTask.from_dict(spec["task"])
    progress = ProgressFile(task_file.parent / PROGRESS_FILE)

    from wildbench.app import registry
    from wildbench.app.execute import execute
    from wildbench.core.sequence import Sequence

    reconstructor = registry.build(task.method, task.overrides)
    sequence = Sequence.load(task.sequence_path, check="none")
    if spec.get("memory_limit_bytes") and os.environ.get(RLIMIT_ENV, "1") != "0":
        cap = _limit_address_space(int(spec["memory_limit_bytes"]))
        print(f"worker: address space limited to {cap / 2**30:.2f} GiB", flush=True)
    print(f"worker: {task.name}: {task.method} {task.overrides}", flush=True)
    from wildbench.app.runner.provenance import harness_details

    result = execute(reconstructor, sequence, task.run_dir, seed=task.seed, progress=progress, label=task.label,
                     extra={"compare": task.identity(), "harness": harness_details(task)})
    print(f"worker: {task.name}: {result.status} in {result.wall_s:.2f} s", flush=True)
    left = kill_descendants()
    if left:
        print(f"worker: ended {len(left)} process(es) the run left behind (pids {', '.join(map(str, left))})",
              flush=True)
    progress.write("metrics", 0, None)
    try:
        from wildbench.app.runner.results import cached_row

        cached_row(task, sequence)
    except Exception as exc:  # noqa: BLE001 - the parent computes the row again; the run itself is done
        print(f"worker: metrics row not computed here ({type(exc).__name__}: {exc})", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
