"""One run in its own process: memory limit, dying workers, Python errors outside the method, stale state."""

from __future__ import annotations

import json
import shutil
import sys

import pytest

from wildbench.app.runner.isolate import run_isolated
from wildbench.app.runner.plan import make_plan
from wildbench.app.runner.suite import MethodEntry, Suite
from wildbench.core.run import RunFolder

PY = sys.executable


def _task(seq, tmp_path, method="command", memory_limit=None, timeout=30.0, **config):
    suite = Suite(sequences=[str(seq)], methods=[MethodEntry(label="m", method=method, config=config)])
    return make_plan(suite, tmp_path / "out", timeout=timeout, memory_limit=memory_limit).tasks[0]


def test_memory_watchdog_kills_a_process_tree_over_the_limit(tiny_sequence_dir, tmp_path):
    # two children of 150 MiB each: each stays under the address-space cap, together over the 0.25 GiB limit
    hog = f"{PY} -c \"import time; x = b'x' * (150 << 20); time.sleep(30)\""
    task = _task(tiny_sequence_dir, tmp_path, memory_limit=0.25, command=f"{hog} & {hog} & wait")
    outcome = run_isolated(task)
    assert outcome["status"] == "oom" and outcome["wall_s"] < 25
    result = RunFolder(task.run_dir).result
    assert result.status == "oom" and "exceeded the memory limit of 0.25 GiB" in result.error
    assert result.details["compare"]["key"] == task.key and result.details["written_by"] == "runner"


def test_allocation_over_the_address_space_cap_is_oom_inside_the_run(tiny_sequence_dir, tmp_path):
    task = _task(tiny_sequence_dir, tmp_path, memory_limit=0.25,
                 command=f"{PY} -c \"x = bytearray(2 << 30)\"")
    assert run_isolated(task)["status"] == "oom"  # the program itself got a MemoryError
    assert "MemoryError" in RunFolder(task.run_dir).result.error


def test_worker_killed_by_a_signal_leaves_a_failed_run_with_its_log(tiny_sequence_dir, tmp_path):
    task = _task(tiny_sequence_dir, tmp_path, command="echo about to crash; kill -SEGV $PPID; sleep 5")
    assert run_isolated(task)["status"] == "failed"
    folder = RunFolder(task.run_dir)
    assert "killed by SIGSEGV" in folder.result.error and "worker: tiny x m seed 0" in folder.result.error
    assert (task.run_dir / "log.txt").is_file() and not task.state_dir.exists()


def test_python_error_outside_the_method_becomes_a_failed_run(tiny_sequence_dir, tmp_path):
    seq = tmp_path / "seq"
    shutil.copytree(tiny_sequence_dir, seq)
    task = _task(seq, tmp_path, method="oracle")
    (seq / "sequence.json").unlink()  # the sequence vanishes between planning and running
    assert run_isolated(task)["status"] == "failed"
    error = RunFolder(task.run_dir).result.error
    assert "exited with code 1" in error and "missing sequence.json" in error and "Traceback" in error


def test_progress_file_reports_stage_and_rate(tmp_path):
    from wildbench.app.runner.worker import ProgressFile

    progress = ProgressFile(tmp_path / "progress.json", interval=0.0)
    assert json.loads((tmp_path / "progress.json").read_text())["stage"] == "starting"
    progress("track", 0, 100)
    progress("track", 50, 100)
    data = json.loads((tmp_path / "progress.json").read_text())
    assert (data["stage"], data["done"], data["total"]) == ("track", 50, 100) and data["rate"] > 0


@pytest.mark.parametrize("stop_at_start", [True, False])
def test_stop_kills_the_run_and_leaves_no_run_folder(tiny_sequence_dir, tmp_path, stop_at_start):
    import time

    task = _task(tiny_sequence_dir, tmp_path, command="sleep 30")
    t0 = time.monotonic()
    outcome = run_isolated(task, should_stop=lambda: stop_at_start or time.monotonic() - t0 > 1.5)
    assert outcome["status"] == "interrupted" and time.monotonic() - t0 < 15
    assert not task.run_dir.exists()


def test_wall_time_limit_kills_a_hanging_run_and_its_programs(tiny_sequence_dir, tmp_path):
    import psutil

    # an odd duration, so that no other program's `sleep` on the machine is taken for one of these
    task = _task(tiny_sequence_dir, tmp_path, timeout=3.0, command="echo started; sleep 121.37 & sleep 121.37")
    outcome = run_isolated(task)
    assert outcome["status"] == "timeout" and outcome["wall_s"] < 20
    result = RunFolder(task.run_dir).result
    assert "exceeded the wall-time limit of 3 s" in result.error and "started" in result.error
    assert not [p for p in psutil.process_iter(["cmdline"]) if p.info["cmdline"] == ["sleep", "121.37"]]


def test_a_crash_under_overwrite_replaces_the_older_run_folder(tiny_sequence_dir, tmp_path):
    good = _task(tiny_sequence_dir, tmp_path, method="oracle")
    assert run_isolated(good)["status"] == "ok"
    crash = _task(tiny_sequence_dir, tmp_path, method="oracle")  # same key, as with --overwrite
    assert crash.key == good.key
    crash.timeout_s = 0.05  # killed while starting: the older, complete folder must not count as this run's
    assert run_isolated(crash)["status"] == "timeout"
    assert RunFolder(crash.run_dir).result.status == "timeout"
