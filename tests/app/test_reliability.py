"""Reliability and input handling: relative paths, file modes, no silent overwrite, bad values caught up front."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import run_cli

WILDBENCH = str(Path(sys.executable).with_name("wildbench"))


def _cli(*args: str, cwd: Path | None = None) -> "subprocess.CompletedProcess[str]":
    return subprocess.run([WILDBENCH, *args], capture_output=True, text=True, timeout=600, cwd=cwd)


def _one_error_line(proc: "subprocess.CompletedProcess[str]") -> str:
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), proc.stderr
    assert "Traceback" not in proc.stderr
    return lines[0]


# --- the command plugin with a relative --out ---------------------------------------------------------------


def test_command_run_with_relative_out(tiny_sequence_dir, tmp_path):
    command = ("test -s {intrinsics} && test -s {timestamps} && "
               "grep -v '^#' {sequence}/groundtruth.txt > {out}/trajectory.txt")
    proc = _cli("run", "command", str(tiny_sequence_dir), "--out", "runs/x", "--set", f"command={command}",
                cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "runs" / "x" / "trajectory.txt").is_file()


def test_command_placeholders_are_absolute(tiny_sequence_dir, tmp_path, monkeypatch):
    from reconstructors.command import CommandConfig, CommandReconstructor
    from wildbench.app.execute import execute
    from wildbench.core.sequence import Sequence

    monkeypatch.chdir(tmp_path)
    command = "echo {out} {intrinsics} {timestamps} {intrinsics_json}; false"
    result = execute(CommandReconstructor(CommandConfig(command=command)), Sequence.load(tiny_sequence_dir),
                     Path("runs") / "y")
    filled = result.details["command"].split(";")[0].split()[1:]
    assert len(filled) == 4 and all(Path(p).is_absolute() for p in filled), filled


# --- command templates are checked before any run starts ------------------------------------------------------


@pytest.mark.parametrize("template", ["prog {out", "prog }", "prog {nosuch} {out}", "awk '{print $1}' {out}",
                                      "prog {}", "prog {fx:.2f}"])
def test_command_template_refused_before_running(tiny_sequence_dir, tmp_path, template):
    out = tmp_path / "run"
    line = _one_error_line(run_cli("run", "command", str(tiny_sequence_dir), "--out", str(out),
                                   "--set", f"command={template}"))
    assert "command" in line
    assert not out.exists() and not any(p.name.startswith(".run") for p in tmp_path.iterdir())


def test_command_template_refused_in_compare_preflight(tiny_sequence_dir, tmp_path):
    suite = tmp_path / "suite.toml"
    suite.write_text(f'sequences = ["{tiny_sequence_dir}"]\n\n[methods.ext]\nmethod = "command"\n'
                     f'command = "prog {{out"\n')
    out = tmp_path / "cmp"
    line = _one_error_line(run_cli("compare", "--suite", str(suite), "--out", str(out), "--no-report"))
    assert str(suite) in line and "command" in line
    assert not (out / "runs").exists()


def test_command_template_with_escaped_braces_is_accepted():
    from reconstructors.command import CommandConfig

    CommandConfig(command="awk '{{print $1}}' {timestamps} > {out}/list.txt")


# --- outputs follow the umask ------------------------------------------------------------------------------


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_atomic_writes_follow_the_umask(tmp_path, umask):
    from wildbench.core.fsutil import atomic_write_json, atomic_write_text, current_umask

    previous = os.umask(umask)
    try:
        assert current_umask() == umask
        atomic_write_text(tmp_path / "a.txt", "hello\n")
        atomic_write_json(tmp_path / "b.json", {"x": 1})
        assert current_umask() == umask
    finally:
        os.umask(previous)
    for name in ("a.txt", "b.json"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o666 & ~umask, name


def test_run_folder_files_are_readable_by_others(tiny_sequence_dir, tmp_path):
    previous = os.umask(0o022)
    try:
        proc = run_cli("run", "oracle", str(tiny_sequence_dir), "--out", str(tmp_path / "run"))
    finally:
        os.umask(previous)
    assert proc.returncode == 0, proc.stderr
    for name in ("result.json", "trajectory.txt"):
        assert (tmp_path / "run" / name).stat().st_mode & 0o777 == 0o644, name


# --- run --out onto another method's run folder -------------------------------------------------------------


def test_run_refuses_to_replace_another_methods_run(tiny_sequence_dir, tmp_path):
    out = tmp_path / "run"
    assert run_cli("run", "oracle", str(tiny_sequence_dir), "--out", str(out)).returncode == 0
    before = (out / "result.json").read_bytes()
    line = _one_error_line(run_cli("run", "command", str(tiny_sequence_dir), "--out", str(out),
                                   "--set", "command=true"))
    assert str(out / "result.json") in line and "oracle" in line and "--overwrite" in line
    assert (out / "result.json").read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_run_replaces_another_methods_run_with_overwrite(tiny_sequence_dir, tmp_path):
    out = tmp_path / "run"
    assert run_cli("run", "oracle", str(tiny_sequence_dir), "--out", str(out)).returncode == 0
    proc = run_cli("run", "command", str(tiny_sequence_dir), "--out", str(out), "--set", "command=true",
                   "--overwrite")
    assert proc.returncode == 1, proc.stderr  # the command wrote nothing: a failed run, published
    assert '"method": "command"' in (out / "result.json").read_text()


def test_run_replaces_its_own_methods_run(tiny_sequence_dir, tmp_path):
    out = tmp_path / "run"
    for _ in range(2):
        proc = run_cli("run", "oracle", str(tiny_sequence_dir), "--out", str(out))
        assert proc.returncode == 0, proc.stderr


# --- bad values caught up front --------------------------------------------------------------------------


def test_negative_seed_exits_2_before_any_folder(tiny_sequence_dir, tmp_path):
    out = tmp_path / "run"
    line = _one_error_line(run_cli("run", "oracle", str(tiny_sequence_dir), "--out", str(out), "--seed", "-1"))
    assert "--seed" in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", ["run", "compare", "export", "ingest", "import"])
def test_out_under_a_regular_file(tiny_sequence_dir, tmp_path, command):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    out = blocker / "sub" / "out"
    if command == "export":
        assert run_cli("run", "oracle", str(tiny_sequence_dir), "--out", str(tmp_path / "r")).returncode == 0
    args = {"run": ["run", "oracle", str(tiny_sequence_dir)],
            "compare": ["compare", "--sequences", str(tiny_sequence_dir), "--methods", "oracle", "--no-report"],
            "export": ["export", "nerfstudio", str(tmp_path / "r")],
            "ingest": ["datasets", "ingest", str(tiny_sequence_dir / "images"), "--fps", "10"],
            "import": ["datasets", "import", "tum", str(tmp_path / "nosuch")]}[command]
    line = _one_error_line(run_cli(*args, "--out", str(out)))
    assert str(out) in line and "--out" in line and str(blocker) in line


def test_out_in_an_immutable_folder(tiny_sequence_dir, tmp_path):
    folder = tmp_path / "locked"
    folder.mkdir()
    if subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode != 0:
        if os.geteuid() == 0:
            pytest.skip("chattr +i is not available here")
        folder.chmod(0o500)
    try:
        for out in (folder / "run", folder):
            line = _one_error_line(run_cli("run", "oracle", str(tiny_sequence_dir), "--out", str(out)))
            assert str(folder) in line
        line = _one_error_line(run_cli("compare", "--sequences", str(tiny_sequence_dir), "--methods", "oracle",
                                       "--no-report", "--out", str(folder / "cmp")))
        assert str(folder) in line
    finally:
        subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
        folder.chmod(0o755)
    assert list(folder.iterdir()) == [] and sorted(p.name for p in tmp_path.iterdir()) == ["locked"]


@pytest.mark.parametrize("frames", ["0", "-5"])
def test_export_segment_frames_must_be_positive(tiny_sequence_dir, tmp_path, frames):
    run = tmp_path / "r"
    assert run_cli("run", "oracle", str(tiny_sequence_dir), "--out", str(run)).returncode == 0
    line = _one_error_line(run_cli("export", "nerfstudio", str(run), "--out", str(tmp_path / "ns"),
                                   "--segment-frames", frames))
    assert "--segment-frames" in line
    assert not (tmp_path / "ns").exists()


# --- compare of a subset keeps the rows of the runs still on disk ------------------------------------------


def test_compare_of_a_subset_keeps_earlier_rows(tiny_sequence_dir, tmp_path):
    import pandas as pd

    suite = tmp_path / "suite.toml"
    suite.write_text(f'sequences = ["{tiny_sequence_dir}"]\n\n[methods.a]\nmethod = "oracle"\n\n'
                     '[methods.b]\nmethod = "oracle"\nsplit = 2\n')
    out = tmp_path / "cmp"
    base = ["compare", "--suite", str(suite), "--out", str(out), "--no-report"]
    assert run_cli(*base).returncode == 0
    full = pd.read_csv(out / "results.csv")
    assert sorted(full["method"]) == ["a", "b"]

    proc = run_cli(*base, "--methods", "a")
    assert proc.returncode == 0, proc.stderr
    assert "1 finished before, 0 to run" in proc.stderr
    for stem in ("results", "aggregate"):
        table = pd.read_csv(out / f"{stem}.csv")
        assert sorted(table["method"]) == ["a", "b"], stem
    kept = pd.read_parquet(out / "results.parquet").set_index("method")
    assert kept.loc["b", "config"] == full.set_index("method").loc["b", "config"] == '{"split": 2}'
    assert kept.loc["b", "n_models"] == 2

    proc = run_cli(*base, "--methods", "a", "--seeds", "2")  # seed 1 of a: a new run beside the old rows
    assert proc.returncode == 0, proc.stderr
    table = pd.read_csv(out / "results.csv")
    assert sorted(zip(table["method"], table["seed"])) == [("a", 0), ("a", 1), ("b", 0)]

    import shutil

    shutil.rmtree(out / "runs" / "tiny" / "b")  # a run deleted by hand: its row goes
    assert run_cli(*base, "--methods", "a").returncode == 0
    assert sorted(pd.read_csv(out / "results.csv")["method"]) == ["a", "a"]


# --- metrics refuses a sequence that is not the run's, and a deleted one -----------------------------------


@pytest.fixture
def scored_run(tiny_copy, tmp_path):
    run = tmp_path / "run"
    assert run_cli("run", "oracle", str(tiny_copy), "--out", str(run)).returncode == 0
    assert run_cli("metrics", str(run)).returncode == 0
    return run, tiny_copy


def _other_sequence(seq: Path, tmp_path: Path, change: str) -> Path:
    import json
    import shutil

    other = tmp_path / f"other-{change}"
    shutil.copytree(seq, other)
    info = json.loads((other / "sequence.json").read_text())
    if change == "name":
        info["name"] = "another"
    elif change == "frames":
        info["frames"] = info["frames"][:10]
    else:
        info.setdefault("extra", {})["note"] = "edited"
    (other / "sequence.json").write_text(json.dumps(info))
    return other


@pytest.mark.parametrize("change", ["name", "frames", "content"])
def test_metrics_refuses_another_sequence(scored_run, tmp_path, change):
    run, seq = scored_run
    before = (run / "metrics.json").read_bytes()
    other = _other_sequence(seq, tmp_path, change)
    line = _one_error_line(run_cli("metrics", str(run), "--sequence", str(other)))
    assert str(run / "result.json") in line and "sequence." in line and str(other) in line
    assert (run / "metrics.json").read_bytes() == before
    proc = run_cli("metrics", str(run), "--sequence", str(other), "--other-sequence")
    assert proc.returncode == 0, proc.stderr


def test_metrics_accepts_the_same_sequence_moved(scored_run, tmp_path):
    run, seq = scored_run
    moved = tmp_path / "moved"
    seq.rename(moved)
    proc = run_cli("metrics", str(run), "--sequence", str(moved), "--json")
    assert proc.returncode == 0, proc.stderr
    assert '"ate_rmse": null' not in proc.stdout


def test_metrics_refuses_when_the_sequence_is_gone(scored_run):
    import shutil

    run, seq = scored_run
    before = (run / "metrics.json").read_bytes()
    shutil.rmtree(seq)
    line = _one_error_line(run_cli("metrics", str(run)))
    assert str(run / "result.json") in line and "sequence.path" in line and str(seq.resolve()) in line
    assert (run / "metrics.json").read_bytes() == before


# --- sequence.json values ------------------------------------------------------------------------------------


def _set(key: str, value):
    def change(info: dict) -> None:
        target = info
        *parents, last = key.split(".")
        for part in parents:
            target = target[part]
        target[last] = value
    return change


def _set_param(i: int, value):
    def change(info: dict) -> None:
        info["intrinsics"]["params"][i] = value
    return change


SEQUENCE_MUTATIONS = {
    "zero focal": (_set_param(0, 0.0), "fx"),
    "negative focal": (_set_param(1, -144.0), "fy"),
    "text focal": (_set_param(0, "long"), "intrinsics.params[0]"),
    "zero fps": (_set("fps", 0), "fps"),
    "negative fps": (_set("fps", -10.0), "fps"),
    "text fps": (_set("fps", "fast"), "fps"),
    "text width": (_set("width", "wide"), "width"),
    "fractional height": (_set("height", 120.5), "height"),
    "text intrinsics width": (_set("intrinsics.width", "wide"), "intrinsics.width"),
    "unknown camera model": (_set("intrinsics.model", "FISHEYE"), "intrinsics.model"),
    "short params": (_set("intrinsics.params", [144.0]), "intrinsics.params"),
    "text timestamp": (lambda info: info["frames"][3].update(timestamp="soon"), "frames[3].timestamp"),
    "frame without image": (lambda info: info["frames"][2].pop("image"), "frames[2]"),
    "ground_truth list": (_set("ground_truth", ["poses"]), "ground_truth"),
}


@pytest.mark.parametrize("case", list(SEQUENCE_MUTATIONS))
def test_bad_sequence_json_values_name_the_key(tiny_copy, tmp_path, case):
    import json

    change, key = SEQUENCE_MUTATIONS[case]
    meta = tiny_copy / "sequence.json"
    info = json.loads(meta.read_text())
    change(info)
    meta.write_text(json.dumps(info))
    out = tmp_path / "run"
    line = _one_error_line(run_cli("run", "oracle", str(tiny_copy), "--out", str(out)))
    assert str(meta) in line and key in line, line
    assert not out.exists()


def test_writer_records_a_rate_when_the_source_has_none(tmp_path):
    import numpy as np

    from wildbench.core.sequence import Sequence, SequenceWriter

    with SequenceWriter(tmp_path / "s", name="s", source="test", fps=0.0, width=8, height=6) as writer:
        for k in range(5):
            writer.add_frame(timestamp=0.5 * k, image=np.zeros((6, 8, 3), np.uint8))
    assert Sequence.load(tmp_path / "s").info.fps == pytest.approx(2.0)


# --- regress baseline files ----------------------------------------------------------------------------------


@pytest.mark.parametrize("content, key", [("[]", "not a wildbench-baseline/1 file"), ("3", "not a"),
                                          ('{"format": "other", "entries": {}}', "format"),
                                          ('{"format": "wildbench-baseline/1", "entries": []}', "entries"),
                                          ('{"format": "wildbench-baseline/1", "entries": {"s|m": 5}}',
                                           "entries.s|m"),
                                          ('{"format": "wildbench-baseline/1", "entries": {"s|m": '
                                           '{"seeds": [0], "status": ["ok"], "n_breaks": ["x"]}}}',
                                           "entries.s|m.n_breaks"),
                                          ('{"format": "wildbench-baseline/1", "entries": {"s|m": '
                                           '{"seeds": [0, 1], "status": ["ok"]}}}', "entries.s|m.status")])
def test_regress_bad_baseline_file(tmp_path, content, key):
    import pandas as pd

    cmp = tmp_path / "cmp"
    cmp.mkdir()
    pd.DataFrame([{"sequence": "s", "method": "m", "method_name": "oracle", "seed": 0, "status": "ok",
                   "n_registered": 10, "n_models": 1, "n_breaks": 0, "ate_rmse": 0.1, "wall_s": 1.0}]).to_csv(
        cmp / "results.csv", index=False)
    baseline = tmp_path / "baseline.json"
    baseline.write_text(content)
    line = _one_error_line(run_cli("regress", str(cmp), "--baseline", str(baseline)))
    assert str(baseline) in line and key in line, line


# --- ate alignment of too few distinct poses -----------------------------------------------------------------


def _tum(path: Path, centres) -> Path:
    path.write_text("".join(f"{0.1 * i:.3f} {x} {y} {z} 0 0 0 1\n" for i, (x, y, z) in enumerate(centres)))
    return path


@pytest.mark.parametrize("align", ["sim3", "se3"])
def test_ate_alignment_of_two_distinct_poses_says_why(tmp_path, align):
    ref = _tum(tmp_path / "ref.txt", [(0, 0, 0), (1, 0, 0)])
    est = _tum(tmp_path / "est.txt", [(0, 0, 0), (2, 0.5, 0)])
    line = _one_error_line(run_cli("ate", str(ref), str(est), "--align", align))
    assert str(est) in line and "one point" not in line
    assert "only 2 distinct" in line and "at least 3" in line and "not on one line" in line
    assert ("fix only the scale" in line) == (align == "sim3")


def test_ate_alignment_of_collinear_and_coincident_poses(tmp_path):
    ref = _tum(tmp_path / "ref.txt", [(0, 0, 0), (1, 0, 0), (2, 0, 0), (3, 0, 0)])
    est = _tum(tmp_path / "est.txt", [(0, 0, 0), (0, 1, 0), (0, 2, 0), (0, 3, 0)])
    line = _one_error_line(run_cli("ate", str(ref), str(est), "--align", "sim3"))
    assert "lie on one line" in line and "at least 3" in line
    still = _tum(tmp_path / "still.txt", [(1, 1, 1)] * 4)
    line = _one_error_line(run_cli("ate", str(ref), str(still), "--align", "se3"))
    assert "all 4 estimated poses are at one point" in line
    assert run_cli("ate", str(ref), str(est), "--align", "none").returncode == 0


# --- failures are retried on request; killed, out-of-memory and daemonised programs ---------------------------


def _retry_suite(tmp_path: Path, seq: Path, marker: Path) -> Path:
    suite = tmp_path / "suite.toml"
    command = f"test -f {marker} || exit 1; grep -v '^#' {{sequence}}/groundtruth.txt > {{out}}/trajectory.txt"
    suite.write_text(f"sequences = ['{seq}']\n\n[methods.ext]\nmethod = 'command'\ncommand = \"{command}\"\n")
    return suite


def test_compare_retries_the_runs_with_the_named_statuses(tiny_sequence_dir, tmp_path):
    import pandas as pd

    marker = tmp_path / "ready"
    out = tmp_path / "cmp"
    base = ["compare", "--suite", str(_retry_suite(tmp_path, tiny_sequence_dir, marker)), "--out", str(out),
            "--no-report"]
    assert run_cli(*base).returncode == 0
    assert pd.read_csv(out / "results.csv")["status"].tolist() == ["failed"]
    marker.touch()
    proc = run_cli(*base)  # a failure is kept ...
    assert "1 finished before, 0 to run" in proc.stderr
    proc = run_cli(*base, "--retry", "timeout,oom")  # ... unless its status is named
    assert "1 finished before, 0 to run (0 retried)" in proc.stderr
    proc = run_cli(*base, "--retry", "timeout", "--retry", "failed")
    assert proc.returncode == 0, proc.stderr
    assert "0 finished before, 1 to run (1 retried: 1 failed)" in proc.stderr
    assert pd.read_csv(out / "results.csv")["status"].tolist() == ["ok"]
    proc = run_cli(*base, "--retry", "all")  # an ok run is never retried
    assert "1 finished before, 0 to run (0 retried)" in proc.stderr


def test_compare_retry_refuses_an_unknown_status(tiny_sequence_dir, tmp_path):
    out = tmp_path / "cmp"
    line = _one_error_line(run_cli("compare", "--sequences", str(tiny_sequence_dir), "--methods", "oracle",
                                   "--out", str(out), "--no-report", "--retry", "failed,crashed"))
    assert "--retry" in line and "'crashed'" in line and "killed" in line
    assert not out.exists()


def test_parse_retry():
    from wildbench.app.runner.compare import RETRYABLE, parse_retry
    from wildbench.core.errors import ConfigError

    assert parse_retry([]) == frozenset()
    assert parse_retry(["all"]) == frozenset(RETRYABLE)
    assert parse_retry(["oom, timeout", "KILLED"]) == {"oom", "timeout", "killed"}
    with pytest.raises(ConfigError, match="ok"):
        parse_retry(["ok"])


def _isolated_task(seq: Path, tmp_path: Path, command: str, memory_limit: float | None = None, timeout=60.0):
    from wildbench.app.runner.plan import make_plan
    from wildbench.app.runner.suite import MethodEntry, Suite

    suite = Suite(sequences=[str(seq)], methods=[MethodEntry(label="m", method="command",
                                                             config={"command": command})])
    return make_plan(suite, tmp_path / "out", timeout=timeout, memory_limit=memory_limit).tasks[0]


def test_an_outside_sigkill_with_little_memory_is_killed_not_oom(tiny_sequence_dir, tmp_path):
    from wildbench.app.runner.isolate import run_isolated
    from wildbench.core.run import RunFolder

    task = _isolated_task(tiny_sequence_dir, tmp_path, "echo about to be killed; kill -KILL $PPID; sleep 5")
    assert run_isolated(task)["status"] == "killed"
    result = RunFolder(task.run_dir).result
    assert result.status == "killed" and "killed by SIGKILL" in result.error and "not for memory" in result.error
    assert "about to be killed" in result.error


def test_sigkill_cause_reads_the_watchdog_and_the_kernel(monkeypatch):
    from wildbench.app.runner import isolate

    gib = 2**30
    monkeypatch.setattr(isolate, "cgroup_oom_kills", lambda: 3)
    monkeypatch.setattr(isolate, "kernel_log_oom", lambda pid, text=None: None)
    assert isolate.sigkill_cause(42, int(0.95 * gib), gib, 3)[0] == "oom"  # the watchdog saw the limit
    assert isolate.sigkill_cause(42, gib // 10, gib, 3)[0] == "killed"
    assert isolate.sigkill_cause(42, gib // 10, gib, 2)[0] == "oom"  # the cgroup counted an OOM kill
    monkeypatch.setattr(isolate, "kernel_log_oom", lambda pid, text=None: "Out of memory: Killed process 42")
    status, why = isolate.sigkill_cause(42, gib // 10, gib, None)
    assert status == "oom" and "kernel log" in why


def test_kernel_log_oom_finds_the_worker():
    from wildbench.app.runner.isolate import kernel_log_oom

    log = ("[  10.0] eth0: link up\n"
           "[ 99.1] oom-kill:constraint=CONSTRAINT_NONE,nodemask=(null),task=python,pid=4242,uid=1000\n"
           "[ 99.2] Out of memory: Killed process 4242 (python) total-vm:9000000kB, anon-rss:8000000kB\n")
    assert "Killed process 4242" in kernel_log_oom(4242, log)
    assert kernel_log_oom(424, log) is None and kernel_log_oom(4242, "[ 1.0] nothing\n") is None


def test_a_memory_error_under_the_address_space_cap_is_oom(tiny_sequence_dir, tmp_path):
    from wildbench.app.runner.isolate import run_isolated
    from wildbench.core.run import RunFolder

    task = _isolated_task(tiny_sequence_dir, tmp_path, f"{sys.executable} -c \"x = bytearray(2 << 30)\"",
                          memory_limit=0.25)
    assert run_isolated(task)["status"] == "oom"
    error = RunFolder(task.run_dir).result.error
    assert "out of memory (MemoryError)" in error and "Traceback" in error


def test_a_daemonised_program_does_not_outlive_its_run(tiny_sequence_dir, tmp_path):
    import time

    import psutil

    from wildbench.app.runner.isolate import run_isolated

    pidfile = tmp_path / "daemon.pid"
    # setsid: a session of its own; the subshell exits at once, so the daemon's parent is gone
    command = (f"( setsid sleep 313 </dev/null >/dev/null 2>&1 & echo $! > {pidfile} ); sleep 0.5; "
               "grep -v '^#' {sequence}/groundtruth.txt > {out}/trajectory.txt")
    task = _isolated_task(tiny_sequence_dir, tmp_path, command)
    assert run_isolated(task)["status"] == "ok"
    pid = int(pidfile.read_text())
    deadline = time.monotonic() + 5
    while psutil.pid_exists(pid) and time.monotonic() < deadline:
        try:
            if psutil.Process(pid).status() == psutil.STATUS_ZOMBIE:
                break
        except psutil.Error:
            break
        time.sleep(0.1)
    alive = psutil.pid_exists(pid) and psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    if alive:
        os.kill(pid, 9)
    assert not alive


def test_a_daemonised_program_does_not_outlive_wildbench_run(tiny_sequence_dir, tmp_path):
    import psutil

    pidfile = tmp_path / "daemon.pid"
    command = (f"( setsid sleep 314 </dev/null >/dev/null 2>&1 & echo $! > {pidfile} ); "
               "grep -v '^#' {sequence}/groundtruth.txt > {out}/trajectory.txt")
    proc = run_cli("run", "command", str(tiny_sequence_dir), "--out", str(tmp_path / "run"), "--set",
                   f"command={command}")
    assert proc.returncode == 0, proc.stderr
    pid = int(pidfile.read_text())
    try:
        alive = psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        alive = False
    if alive:
        os.kill(pid, 9)
    assert not alive and "ended 1 process(es) the run left behind" in proc.stderr


def test_killed_runs_are_final_in_the_view_and_tables():
    from wildbench.app.runner.view import FINAL
    from wildbench.core.run import STATUSES

    assert "killed" in STATUSES and "killed" in FINAL


# --- ground-truth errors name the line of the file (1-based, comments counted) ---------------------------------

TUM_OK = "0.0 0 0 0 0 0 0 1\n"


@pytest.mark.parametrize("fmt, text, message", [
    ("tum", "# t tx ty tz qx qy qz qw\n\n" + TUM_OK + "0.1 0 0 0 0 0 0.5 1\n", "line 4: quaternion norm"),
    ("tum", "# header\n" + TUM_OK + "0.1 0 0 nan 0 0 0 1\n", "line 3: NaN"),
    ("tum", "# header\n" + TUM_OK + "0.1 0 0 0 0 0 0 1\n# note\n0.1 0 0 0 0 0 0 1\n",
     "line 5: timestamps are not strictly increasing .*on line 3"),
    ("euroc", "#timestamp [ns],x,y,z,qw,qx,qy,qz\n1000000000,0,0,0,1,0,0,0\n900000000,0,0,0,1,0,0,0\n",
     "line 3: timestamps are not strictly increasing"),
    ("euroc", "#timestamp\n1000000000,0,0,0,1,0,0,0\n1100000000,0,0,0,2,0,0,0\n", "line 3: quaternion norm"),
    ("kitti", "# poses\n1 0 0 0 0 1 0 0 0 0 1 0\n2 0 0 1 0 1 0 2 0 0 1 3\n", "line 3: the 3x3 part"),
])
def test_trajectory_errors_name_the_line_of_the_file(tmp_path, fmt, text, message):
    from metrics.io import read_trajectory
    from wildbench.core.errors import InputError

    path = tmp_path / f"gt.{fmt}"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        read_trajectory(path, fmt, min_poses=1)


def test_ate_cli_and_sequence_groundtruth_number_lines_alike(tiny_copy, tmp_path):
    gt = tiny_copy / "groundtruth.txt"
    lines = gt.read_text().splitlines()
    data = [i for i, line in enumerate(lines) if line.strip() and not line.startswith("#")]
    bad = data[3]  # the 4th pose, on line bad + 1 of the file
    parts = lines[bad].split()
    parts[-1] = "5"
    lines[bad] = " ".join(parts)
    gt.write_text("\n".join(lines) + "\n")
    line = _one_error_line(run_cli("ate", str(gt), str(gt)))
    assert f"groundtruth.txt: line {bad + 1}: quaternion norm" in line
    from wildbench.core.errors import InputError
    from wildbench.core.sequence import Sequence

    with pytest.raises(InputError, match=f"line {bad + 1}: quaternion norm"):
        Sequence.load(tiny_copy)


# --- trajectory.txt says which model it holds; every model has its trajectory --------------------------------


def test_trajectory_files_of_every_model(tiny_sequence_dir, tmp_path):
    from wildbench.core.run import RunFolder
    from wildbench.core.trajectory import read_tum

    run = tmp_path / "run"
    proc = run_cli("run", "oracle", str(tiny_sequence_dir), "--out", str(run), "--set", "split=2")
    assert proc.returncode == 0, proc.stderr
    folder = RunFolder(run)
    sizes = [m.n_images for m in folder.result.models]
    assert len(sizes) == 2 and sum(sizes) == 24
    header = [line for line in (run / "trajectory.txt").read_text().splitlines() if line.startswith("#")]
    assert header[1] == f"# model 0 (the largest of 2 models; each one is in trajectories/<k>.txt): {sizes[0]} of " \
                        "24 frames"
    for k, size in enumerate(sizes):
        text = (run / "trajectories" / f"{k}.txt").read_text()
        assert len(read_tum(run / "trajectories" / f"{k}.txt")) == size
        if k:
            assert f"# model {k} of 2 (models/{k}; largest first): {size} of 24 frames" in text
    assert (run / "trajectories" / "0.txt").read_text() == (run / "trajectory.txt").read_text()
    assert len(folder.trajectory()) == sizes[0]
    gt = tiny_sequence_dir / "groundtruth.txt"
    for command in ("ate", "rpe"):  # the TUM reader of the CLI skips the comment lines
        proc = run_cli(command, str(gt), str(run / "trajectory.txt"))
        assert proc.returncode == 0, proc.stderr


def test_trajectory_of_the_only_model_says_so(tiny_sequence_dir, tmp_path):
    run = tmp_path / "run"
    assert run_cli("run", "oracle", str(tiny_sequence_dir), "--out", str(run)).returncode == 0
    assert "# model 0 (the largest, the only model): 24 of 24 frames" in (run / "trajectory.txt").read_text()
    assert sorted(p.name for p in (run / "trajectories").iterdir()) == ["0.txt"]


# --- the report shows each failure's whole reason and run folder ----------------------------------------------


def test_report_shows_the_whole_failure_reason_and_the_run_folder(tiny_sequence_dir, tmp_path):
    suite = tmp_path / "suite.toml"
    suite.write_text(f"sequences = ['{tiny_sequence_dir}']\n\n[methods.ext]\nmethod = 'command'\n"
                     "command = \"echo '<b>a|b</b>'; no_such_program_here\"\n")
    out = tmp_path / "cmp"
    assert run_cli("compare", "--suite", str(suite), "--out", str(out), "--no-report").returncode == 0
    proc = run_cli("report", str(out), "--no-plots")
    assert proc.returncode == 0, proc.stderr
    md = (out / "report" / "report.md").read_text()
    page = (out / "report" / "report.html").read_text()
    for text in (md, page):
        assert "no_such_program_here: command not found" in text  # beyond the reason's first line
        assert "runs/tiny/ext/seed-0" in text
    assert "<b>a|b</b>" not in page and "&lt;b&gt;a|b&lt;/b&gt;" in page  # escaped
    table, full = md.split("## Failed runs")[1].split("### Failure reasons in full")
    assert "| 127 |" not in table and "runs/tiny/ext/seed-0" in table
    assert "```text\ncommand exited with code 127; output tail:\n<b>a|b</b>\n" in full  # verbatim in a code block
    assert ("<details><summary>command exited with code 127; output tail: … bash: line 1: no_such_program_here: "
            "command not found</summary>") in page
    assert "| command exited with code 127; output tail: … bash: line 1: no_such_program_here: command not found |" \
        in table
    import json

    failures = json.loads((out / "report" / "report.json").read_text())["failures"]
    assert failures[0][4:] == ["failed", "runs/tiny/ext/seed-0"] and "command not found" in failures[0][3]


# --- render refuses absurd sizes up front and says what a render will take ----------------------------------


@pytest.mark.parametrize("args", [("--frames", "100000000"), ("--frames", "100001")])
def test_render_refuses_absurd_frame_counts_at_once(tmp_path, args):
    import time

    t0 = time.monotonic()
    line = _one_error_line(run_cli("datasets", "render", "forward", *args, "--out", str(tmp_path / "seq")))
    assert time.monotonic() - t0 < 15
    assert "frames must be at most 100000" in line and args[1] in line and "on disk" in line
    assert not (tmp_path / "seq").exists()


def test_synth_dataset_name_refuses_absurd_frame_counts():
    from wildbench.core.errors import InputError
    from wildbench.data.synth.generate import RenderConfig

    with pytest.raises(InputError, match="at most 100000"):
        RenderConfig(preset="forward", frames=10**8).validate()
    assert RenderConfig(preset="forward", frames=300).disk_bytes() == pytest.approx(243e6, rel=0.05)


def test_render_prints_an_estimate_before_it_starts(tmp_path, monkeypatch):
    from click.testing import CliRunner

    from wildbench.app.cli.render_cmd import render_command
    from wildbench.data.synth import generate

    calls = []

    def fake_render(config, progress=None, **kwargs):
        calls.append(config)
        raise SystemExit(0)

    monkeypatch.setattr(generate, "render_cached", fake_render)
    result = CliRunner().invoke(render_command, ["forward", "--frames", "5000", "--size", "64x36"])
    assert calls and "rendering 5000 frames of 64x36 at 4 spp: about 63.4 MB on disk" in result.stderr
