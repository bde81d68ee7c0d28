"""``wildbench compare`` end to end: the done-when tests of the runner issue.

* 2 sequences x 3 methods (oracle, colmap when registered, and a command that
  crashes on one sequence and hangs on the other): 6 run folders, the right
  statuses, a complete table; a rerun redoes nothing.
* kill -9 of the whole compare, then rerun: nothing finished is lost or redone,
  and the table equals that of an uninterrupted compare.
* the same compare through ``--cluster local`` (Dask LocalCluster) gives the same table.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pandas as pd
import pytest

from tests.conftest import run_cli
from wildbench.app import registry
from wildbench.app.runner.results import stable_view

WILDBENCH = str(Path(sys.executable).with_name("wildbench"))
HAS_COLMAP = "colmap" in registry.available()


@pytest.fixture(scope="module")
def two_sequences(tmp_path_factory, tiny_sequence_dir) -> Path:
    """``seq-a`` (named tiny) and ``seq-b`` (named tiny-b): the tiny sequence twice."""
    root = tmp_path_factory.mktemp("compare-seqs")
    shutil.copytree(tiny_sequence_dir, root / "seq-a")
    shutil.copytree(tiny_sequence_dir, root / "seq-b")
    info = json.loads((root / "seq-b" / "sequence.json").read_text())
    info["name"] = "tiny-b"
    (root / "seq-b" / "sequence.json").write_text(json.dumps(info))
    return root


def _write(path: Path, text: str) -> Path:
    path.write_text(textwrap.dedent(text))
    return path


def _result(run_dir: Path) -> dict:
    return json.loads((run_dir / "result.json").read_text())


def test_matrix_with_a_crashing_and_hanging_method(two_sequences, tmp_path):
    second = ('[methods.colmap]\nmethod = "colmap"\n' if HAS_COLMAP else
              '[methods.colmap]\nmethod = "oracle"\npose_noise = 1.0\nsplit = 2\n')  # an oracle variant otherwise
    suite = _write(two_sequences / "matrix.toml", """
        sequences = ["seq-a", "seq-b"]
        timeout = 120  # the runner's limit (tested in test_runner_isolate); the hang meets the command's own

        [methods.oracle]
        method = "oracle"

        [methods.flaky]
        method = "command"
        command = "case {sequence} in *seq-b*) echo hanging; sleep 120;; *) echo boom >&2; exit 3;; esac"
        timeout = 4
    """ + "\n" + second)
    out = tmp_path / "cmp"
    proc = run_cli("compare", "--suite", str(suite), "--out", str(out), "--jobs", "2", "--no-report")
    assert proc.returncode == 0, proc.stderr
    folders = {p.relative_to(out / "runs").as_posix() for p in (out / "runs").glob("*/*/*")}
    assert folders == {f"{s}/{m}/seed-0" for s in ("tiny", "tiny-b") for m in ("colmap", "flaky", "oracle")}
    status = {(s, m): _result(out / "runs" / s / m / "seed-0")["status"] for s in ("tiny", "tiny-b")
              for m in ("oracle", "colmap", "flaky")}
    assert status == {("tiny", "oracle"): "ok", ("tiny-b", "oracle"): "ok", ("tiny", "colmap"): "ok",
                      ("tiny-b", "colmap"): "ok", ("tiny", "flaky"): "failed", ("tiny-b", "flaky"): "timeout"}
    crash = _result(out / "runs" / "tiny" / "flaky" / "seed-0")
    assert "exited with code 3" in crash["error"] and "boom" in crash["error"]
    hang = _result(out / "runs" / "tiny-b" / "flaky" / "seed-0")
    assert "time limit of 4 s" in hang["error"] and "hanging" in hang["error"]

    runs = pd.read_parquet(out / "results.parquet")
    assert len(runs) == 6 and runs.equals(runs.drop_duplicates())
    assert pd.read_csv(out / "results.csv")[["sequence", "method", "status"]].equals(
        runs[["sequence", "method", "status"]])
    for column in ("sequence", "method", "method_name", "seed", "status", "error", "n_registered", "n_models",
                   "wall_s", "cpu_s", "peak_rss_mb", "config_hash", "code_version", "run_key",
                   "machine_hostname", "machine_cores", "version_wildbench", "version_python"):
        assert column in runs.columns and runs[column].notna().any(), column
    by = runs.set_index(["sequence", "method"])
    assert by.loc[("tiny", "oracle"), "n_registered"] == 24 and by.loc[("tiny", "flaky"), "n_registered"] == 0
    assert by.loc[("tiny-b", "flaky"), "status"] == "timeout"
    if "n_breaks" in runs.columns:  # the metrics package's columns
        assert by.loc[("tiny", "oracle"), "n_breaks"] == 0
        assert by.loc[("tiny", "oracle"), "ate_rmse"] < 1e-9
    agg = pd.read_parquet(out / "aggregate.parquet")
    assert len(agg) == 6 and {"n_registered_mean", "n_registered_std", "n_registered_min",
                              "n_registered_max", "n_runs", "n_ok"} <= set(agg.columns)

    before = {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/*/seed-0/result.json")}
    again = run_cli("compare", "--suite", str(suite), "--out", str(out), "--jobs", "2", "--no-report")
    assert again.returncode == 0 and "6 finished before, 0 to run" in again.stderr
    assert {p: p.stat().st_mtime_ns for p in before} == before
    assert stable_view(pd.read_parquet(out / "results.parquet")).equals(stable_view(runs))


SLOW_SUITE = """
    sequences = ["seq-a", "seq-b"]
    seeds = 2

    [methods.oracle]
    method = "oracle"

    [methods.slow]
    method = "command"
    command = "echo working; sleep 0.5; grep -v '^#' {sequence}/groundtruth.txt > {out}/trajectory.txt"
"""


@pytest.fixture(scope="module")
def slow_suite(two_sequences) -> Path:
    return _write(two_sequences / "slow.toml", SLOW_SUITE)


@pytest.fixture(scope="module")
def reference_table(slow_suite, tmp_path_factory) -> pd.DataFrame:
    """The table of an uninterrupted compare of the slow suite (local pool)."""
    out = tmp_path_factory.mktemp("reference") / "cmp"
    proc = subprocess.run([WILDBENCH, "compare", "--suite", str(slow_suite), "--out", str(out), "--jobs", "2",
                           "--no-report"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    runs = pd.read_parquet(out / "results.parquet")
    assert len(runs) == 8 and set(runs["status"]) == {"ok"}
    return runs


def _workers_of(out: Path) -> list[int]:
    import psutil

    found = []
    for proc in psutil.process_iter(["pid", "cmdline"]):
        cmdline = proc.info["cmdline"] or []
        if "wildbench.app.runner.worker" in cmdline and any(str(out) in part for part in cmdline):
            found.append(proc.info["pid"])
    return found


def test_kill9_then_rerun_loses_and_redoes_nothing(slow_suite, reference_table, tmp_path):
    out = tmp_path / "cmp"
    compare = subprocess.Popen([WILDBENCH, "compare", "--suite", str(slow_suite), "--out", str(out), "--jobs", "2",
                                "--no-report"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                               start_new_session=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(out.glob("runs/*/*/*/result.json"))) < 3:
        time.sleep(0.05)
    os.killpg(compare.pid, signal.SIGKILL)  # the whole compare, at once
    compare.wait()
    at_kill = set(p.parent for p in out.glob("runs/*/*/*/result.json"))
    deadline = time.monotonic() + 10
    while _workers_of(out) and time.monotonic() < deadline:  # orphaned workers notice and stop
        time.sleep(0.1)
    assert not _workers_of(out)
    # a worker may still have published its run folder in the instant before it noticed
    finished = {p.parent: (p.stat().st_mtime_ns, _result(p.parent)["started_at"])
                for p in out.glob("runs/*/*/*/result.json")}
    assert at_kill <= set(finished) and 3 <= len(finished) < 8, "the compare finished before it could be killed"

    proc = subprocess.run([WILDBENCH, "compare", "--suite", str(slow_suite), "--out", str(out), "--jobs", "2",
                           "--no-report"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    done_before = len([p for p in finished if (p / "result.json").is_file()])
    assert f"{done_before} finished before, {8 - done_before} to run" in proc.stderr
    for run_dir, (mtime, started) in finished.items():  # not redone
        assert (run_dir / "result.json").stat().st_mtime_ns == mtime and _result(run_dir)["started_at"] == started
    runs = pd.read_parquet(out / "results.parquet")
    assert len(runs) == 8
    pd.testing.assert_frame_equal(stable_view(runs), stable_view(reference_table))
    assert not any(p.name.startswith(".") for p in out.glob("runs/*/*/*"))


def test_cluster_local_gives_the_same_table(slow_suite, reference_table, tmp_path):
    out = tmp_path / "cmp"
    proc = subprocess.run([WILDBENCH, "compare", "--suite", str(slow_suite), "--out", str(out), "--cluster", "local",
                           "--jobs", "2", "--no-report"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    runs = pd.read_parquet(out / "results.parquet")
    pd.testing.assert_frame_equal(stable_view(runs), stable_view(reference_table))
    assert (out / "aggregate.parquet").is_file()


def test_ctrl_c_stops_cleanly_and_says_what_finished(slow_suite, tmp_path):
    out = tmp_path / "cmp"
    # Ctrl-C as at a terminal: a test run started in the background of a non-interactive shell (nohup ... &)
    # inherits SIGINT ignored, and so would the compare; restore the default for it
    compare = subprocess.Popen([WILDBENCH, "compare", "--suite", str(slow_suite), "--out", str(out), "--jobs", "2",
                                "--no-report"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list(out.glob("runs/*/*/*/result.json"))) < 2:
        time.sleep(0.05)
    compare.send_signal(signal.SIGINT)
    stdout, stderr = compare.communicate(timeout=60)
    assert compare.returncode == 130, stderr
    finished = len(list(out.glob("runs/*/*/*/result.json")))
    assert f"interrupted: {finished} run(s) finished in this compare" in stderr
    assert len(pd.read_parquet(out / "results.parquet")) == finished
    assert not _workers_of(out) and not any(p.name.startswith(".") for p in out.glob("runs/*/*/*"))


def test_overwrite_redoes_finished_runs(two_sequences, tmp_path):
    out = tmp_path / "cmp"
    base = ["compare", "--sequences", str(two_sequences / "seq-a"), "--methods", "oracle", "--out", str(out),
            "--no-report"]
    assert run_cli(*base).returncode == 0
    result = out / "runs" / "tiny" / "oracle" / "seed-0" / "result.json"
    first = result.stat().st_mtime_ns
    again = run_cli(*base, "--overwrite")
    assert again.returncode == 0 and "0 finished before, 1 to run" in again.stderr
    assert result.stat().st_mtime_ns != first
    assert len(pd.read_parquet(out / "results.parquet")) == 1
