"""One run in its own process, under a wall-time and a memory limit.

:func:`run_isolated` is what both the local pool (a thread per slot) and
Dask workers execute.  It starts :mod:`wildbench.app.runner.worker` in a new
session, watches its wall time and the summed RSS of its process tree
(psutil), and whatever happens leaves a complete run folder: the worker's
own, or one written here with status ``failed`` (crash, Python error outside
the method, a signal), ``timeout``, ``oom`` (over the limit, a MemoryError,
or a SIGKILL from outside with signs of the kernel's out-of-memory killer)
or ``killed`` (any other SIGKILL from outside) and the tail of the log.
Programs of the run that left its process tree are ended too.  Only
an interruption (Ctrl-C, cancel) leaves no run folder, so that the run is
redone on resume.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

from wildbench.app.runner.plan import RunTask, is_done
from wildbench.core.fsutil import atomic_write_json
from wildbench.core.logs import collapse_file, collapse_repeats, read_end

#: The module a run's worker process runs (``python -m``).
WORKER_MODULE = "wildbench.app.runner.worker"
LOG_TAIL_CHARS = 4000
POLL_S = 0.2
#: Share of the memory limit above which a worker killed from outside counts as out of memory.
NEAR_LIMIT = 0.9
#: Share of the executing machine's memory that one run may use when no memory limit is set.
DEFAULT_MEMORY_SHARE = 0.8


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def memory_limit_bytes(task: RunTask) -> int:
    import psutil

    if task.memory_limit_gb:
        return int(task.memory_limit_gb * 2**30)
    return int(DEFAULT_MEMORY_SHARE * psutil.virtual_memory().total)


def log_tail(path: Path, chars: int = LOG_TAIL_CHARS) -> str:
    """The last ``chars`` characters of a log, repeated lines collapsed into one with a count."""
    return collapse_repeats(read_end(path))[-chars:]


class ProcessTree:
    """A worker and every descendant seen while it ran, so that the ones that leave the tree are ended too.

    A program that daemonises (forks and lets its parent exit, ``setsid``)
    is reparented away from the worker; it is still ended when it was seen
    once (:meth:`measure` runs every poll) or is still in the worker's
    session.  A descendant born and detached between two polls, in a session
    of its own, is not found.
    """

    def __init__(self, pid: int):
        import psutil

        self.pid = pid
        self.seen: dict[int, Any] = {}  # pid -> psutil.Process (keeps the creation time: no pid reuse)
        try:
            self.seen[pid] = psutil.Process(pid)  # before it can be reaped: this is the worker itself
        except psutil.Error:
            pass

    def measure(self) -> int:
        """Summed RSS (bytes) of the worker and its descendants now; remembers the descendants."""
        import psutil

        try:
            root = psutil.Process(self.pid)
            procs = [root] + root.children(recursive=True)
        except psutil.Error:
            return 0
        total = 0
        for proc in procs:
            self.seen.setdefault(proc.pid, proc)
            try:
                total += proc.memory_info().rss
            except psutil.Error:
                pass
        return total

    def leftovers(self) -> list[Any]:
        """Processes of the run still alive: descendants seen before and processes of the worker's session."""
        import psutil

        alive = [proc for pid, proc in self.seen.items() if pid != self.pid and proc.is_running()]
        try:
            for proc in psutil.process_iter():
                if proc.pid not in self.seen and proc.pid != self.pid and _session(proc.pid) == self.pid:
                    alive.append(proc)
        except psutil.Error:
            pass
        return alive

    def kill(self) -> list[int]:
        """SIGKILL the worker, its descendants and every leftover; returns the pids of the leftovers killed."""
        import psutil

        root = self.seen.get(self.pid)
        if root is not None and root.is_running():  # still the worker (its pid was not reaped and reused)
            kill_tree(self.pid)
        killed = []
        for proc in self.leftovers():
            try:
                if proc.status() != psutil.STATUS_ZOMBIE:
                    proc.kill()
                    killed.append(proc.pid)
            except psutil.Error:
                pass
        return killed


def _session(pid: int) -> int | None:
    try:
        return os.getsid(pid)
    except OSError:
        return None


def kill_tree(pid: int) -> None:
    """SIGKILL ``pid`` and every descendant (also those in their own sessions).  The tree is stopped first
    (SIGSTOP), so that no process in it sees another die and acts on it (a worker writing a "failed" run
    folder for a child killed before it) between the kills."""
    import psutil

    for _ in range(2):  # a second pass catches children spawned while the first one ran
        try:
            root = psutil.Process(pid)
            procs = [root] + root.children(recursive=True)
        except psutil.Error:
            procs = []
        for action in ("suspend", "kill"):
            for proc in procs:
                try:
                    getattr(proc, action)()
                except psutil.Error:
                    pass
        if not procs:
            return


def cgroup_oom_kills() -> int | None:
    """The kernel's count of OOM kills in this process's memory cgroup (v2 ``memory.events``, v1
    ``memory.oom_control``), None when neither can be read."""
    try:
        lines = Path("/proc/self/cgroup").read_text().splitlines()
    except OSError:
        lines = []
    v2 = next((line.split(":", 2)[2] for line in lines if line.startswith("0::")), "")
    v1 = next((line.split(":", 2)[2] for line in lines if ":memory:" in line), "")
    root = Path("/sys/fs/cgroup")
    candidates = [root / v2.lstrip("/") / "memory.events", root / "memory.events",
                  root / "memory" / v1.lstrip("/") / "memory.oom_control", root / "memory" / "memory.oom_control"]
    for path in candidates:
        try:
            text = path.read_text()
        except OSError:
            continue
        for line in text.splitlines():
            name, _, value = line.partition(" ")
            if name == "oom_kill" and value.strip().isdigit():
                return int(value)
    return None


def kernel_log_oom(pid: int, text: str | None = None) -> str | None:
    """The kernel log line saying that the OOM killer ended ``pid`` (``dmesg``, when readable), or None."""
    if text is None:
        try:
            out = subprocess.run(["dmesg"], capture_output=True, text=True, timeout=5)
        except (OSError, subprocess.TimeoutExpired):
            return None
        if out.returncode != 0:
            return None
        text = out.stdout
    for line in reversed(text.splitlines()):
        lowered = line.lower()
        if ("out of memory" in lowered or "oom" in lowered) and (f"process {pid} " in line or f"pid={pid}," in line
                                                                  or f"pid={pid} " in line):
            return line.strip()
    return None


def sigkill_cause(pid: int, peak: int, limit: int, oom_kills_before: int | None) -> tuple[str, str]:
    """Status and explanation of a worker ended by a SIGKILL the runner did not send.

    ``oom`` when the RSS watchdog saw the tree near the limit (:data:`NEAR_LIMIT`),
    the cgroup's OOM-kill count rose during the run or the kernel log names the
    worker; ``killed`` (by someone or something else) otherwise.
    """
    if peak >= NEAR_LIMIT * limit:
        return "oom", (f"most likely out of memory: the process tree reached {peak / 2**30:.2f} GiB of the "
                       f"{limit / 2**30:.2f} GiB limit")
    after = cgroup_oom_kills()
    if oom_kills_before is not None and after is not None and after > oom_kills_before:
        return "oom", f"the kernel's out-of-memory killer: the memory cgroup counts {after - oom_kills_before} " \
                      "OOM kill(s) during the run"
    line = kernel_log_oom(pid)
    if line:
        return "oom", f"the kernel's out-of-memory killer (kernel log: {line})"
    return "killed", (f"not for memory as far as can be told (peak RSS {peak / 2**30:.2f} GiB of the "
                      f"{limit / 2**30:.2f} GiB limit, no OOM kill in the cgroup or the readable kernel log): "
                      "by a user, a scheduler or another program")


def _remove_partials(run_dir: Path) -> None:
    """Staging/work folders a killed worker may have left beside its run folder."""
    if not run_dir.parent.is_dir():
        return
    for pattern in (f".{run_dir.name}.staging-*", f".{run_dir.name}.work-*", f".{run_dir.name}.old-*"):
        for path in run_dir.parent.glob(pattern):
            shutil.rmtree(path, ignore_errors=True)


def _last_progress(state_dir: Path) -> dict[str, Any]:
    try:
        return json.loads((state_dir / "progress.json").read_text())
    except (OSError, ValueError):
        return {}


def _failure_result(task: RunTask, status: str, error: str, *, wall_s: float, peak_rss: int, started_at: str,
                    exit_code: int | None, log: str) -> None:
    """Publish the run folder of a run whose worker died or was killed."""
    from wildbench.app.runner.provenance import harness_details
    from wildbench.core.run import RunResult, machine_info, package_versions, write_run

    progress = _last_progress(task.state_dir)
    result = RunResult(status=status, method=task.method, config=task.config, seed=task.seed, label=task.label,
                       error=error, sequence={"name": task.sequence, "path": task.sequence_path,
                                              "hash": task.sequence_hash, "n_frames": task.n_frames},
                       versions=package_versions(), machine=machine_info(), wall_s=wall_s,
                       peak_rss_mb=peak_rss / 2**20, started_at=started_at, finished_at=_now(),
                       details={"compare": task.identity(), "harness": harness_details(task),
                                "written_by": "runner", "exit_code": exit_code,
                                "last_stage": progress.get("stage"), "last_done": progress.get("done")})
    write_run(task.run_dir, result, log=log or None)


def _describe_exit(code: int) -> str:
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f"signal {-code}"
        return f"killed by {name} (signal {-code})"
    return f"exited with code {code}"


def run_isolated(task: RunTask, should_stop: Callable[[], bool] = lambda: False,
                 poll_s: float = POLL_S) -> dict[str, Any]:
    """Run ``task`` in a child process; returns ``{"key", "status", "wall_s"}`` (status ``interrupted`` on stop).

    Never raises for anything the run does.
    """
    if should_stop():
        return {"key": task.key, "status": "interrupted", "wall_s": 0.0}
    state = task.state_dir
    state.mkdir(parents=True, exist_ok=True)
    (state / "progress.json").unlink(missing_ok=True)
    limit = memory_limit_bytes(task)
    atomic_write_json(state / "task.json", {"task": task.to_dict(), "memory_limit_bytes": limit})
    task.log_path.parent.mkdir(parents=True, exist_ok=True)
    _remove_partials(task.run_dir)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    before = _stamp(task)  # an older run folder (--overwrite) must not pass for this run's
    started_at, t0 = _now(), time.monotonic()
    peak = 0
    reason: str | None = None
    oom_kills_before = cgroup_oom_kills()
    with open(task.log_path, "wb") as log:
        command = [sys.executable, "-m", WORKER_MODULE, str(state / "task.json")]
        proc = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                                start_new_session=True, close_fds=True)
        tree = ProcessTree(proc.pid)
        try:
            while proc.poll() is None:
                if should_stop():
                    reason = "interrupted"
                elif time.monotonic() - t0 > task.timeout_s:
                    reason = "timeout"
                else:
                    rss = tree.measure()
                    peak = max(peak, rss)
                    if rss > limit:
                        reason = "oom"
                if reason:
                    kill_tree(proc.pid)
                    break
                time.sleep(poll_s)
        except BaseException:
            tree.kill()
            proc.wait()
            _remove_partials(task.run_dir)
            raise
        code = proc.wait()
        leftovers = tree.kill()  # programs that daemonised out of the worker's tree
        if leftovers:
            log.write(f"runner: ended {len(leftovers)} process(es) the run left behind (pids "
                      f"{', '.join(map(str, leftovers))})\n".encode())
    wall = time.monotonic() - t0
    collapse_file(task.log_path)
    if is_done(task) and _stamp(task) != before:  # the worker published its run folder (maybe killed after)
        shutil.rmtree(state, ignore_errors=True)
        return {"key": task.key, "status": _status_of(task), "wall_s": wall}
    if reason == "interrupted":
        _remove_partials(task.run_dir)
        return {"key": task.key, "status": "interrupted", "wall_s": wall}
    _remove_partials(task.run_dir)
    tail = log_tail(task.log_path)
    where = _last_progress(state)
    at = f" during stage {where['stage']!r}" if where.get("stage") else ""
    if reason == "timeout":
        status, error = "timeout", f"run exceeded the wall-time limit of {task.timeout_s:g} s{at}; killed"
    elif reason == "oom":
        status, error = "oom", (f"run exceeded the memory limit of {limit / 2**30:.2f} GiB "
                                f"(process tree RSS {peak / 2**30:.2f} GiB){at}; killed")
    elif code == -signal.SIGKILL:
        status, cause = sigkill_cause(proc.pid, peak, limit, oom_kills_before)
        error = f"worker {_describe_exit(code)}{at}, not by the runner: {cause}"
    elif "MemoryError" in tail:
        status, error = "oom", f"worker {_describe_exit(code)}{at} with a MemoryError"
    else:
        status, error = "failed", f"worker {_describe_exit(code)}{at} without writing a run folder"
    _failure_result(task, status, f"{error}; log tail:\n{tail}", wall_s=wall, peak_rss=peak, started_at=started_at,
                    exit_code=code, log=tail)
    shutil.rmtree(state, ignore_errors=True)
    return {"key": task.key, "status": status, "wall_s": wall}


def _stamp(task: RunTask) -> tuple[int, int] | None:
    """Identity of the run folder's ``result.json`` (inode, mtime), None without one."""
    try:
        st = (task.run_dir / "result.json").stat()
    except OSError:
        return None
    return st.st_ino, st.st_mtime_ns


def _status_of(task: RunTask) -> str:
    try:
        return json.loads((task.run_dir / "result.json").read_text())["status"]
    except (OSError, ValueError, KeyError):
        return "failed"


def run_on_dask_worker(task: RunTask, stop_event: str | None = None) -> dict[str, Any]:
    """The Dask task: :func:`run_isolated` on the worker, stopped when the named ``distributed.Event`` is set."""
    should_stop: Callable[[], bool] = lambda: False
    if stop_event:
        from distributed import Event

        event = Event(stop_event)
        last = [0.0, False]

        def should_stop() -> bool:
            now = time.monotonic()
            if now - last[0] >= 1.0:
                last[0] = now
                try:
                    last[1] = bool(event.is_set())
                except Exception:  # noqa: BLE001 - a scheduler hiccup must not kill the run
                    pass
            return last[1]

    return run_isolated(task, should_stop)
