"""Captured output: repeated lines (Ceres/COLMAP warnings) collapsed into one line with a count."""

import os
import subprocess
import sys

from wildbench.core.logs import RunCollapser, collapse_file, collapse_repeats

CERES = ("W20250101 12:00:{s:02d}.{us:06d} {tid} levenberg_marquardt_strategy.cc:123] Linear solver failure. "
         "Failed to compute a step: Eigen failure. Unable to perform dense Cholesky factorization.")


def _ceres(i: int) -> str:
    return CERES.format(s=i % 60, us=i * 7919 % 10**6, tid=1000 + i % 3)


def test_identical_glog_warnings_become_one_line_with_a_count():
    text = "\n".join(["I0101 start"] + [_ceres(i) for i in range(312)] + ["I0101 done"]) + "\n"
    out = collapse_repeats(text)
    lines = out.splitlines()
    assert len(lines) == 3 and out.endswith("\n")
    assert lines[1] == _ceres(0) + " (repeated 312 times)"
    assert lines[0] == "I0101 start" and lines[2] == "I0101 done"


def test_a_repeated_block_of_lines_is_written_once():
    text = "\n".join(["head"] + ["step failed", "retrying"] * 50 + ["tail"])
    assert collapse_repeats(text).splitlines() == ["head", "step failed", "retrying",
                                                   "(the 2 lines above repeated 50 times)", "tail"]


def test_lines_that_differ_are_kept_in_order():
    text = "a\nb\na\nc\nc\n"
    assert collapse_repeats(text) == "a\nb\na\nc (repeated 2 times)\n"
    assert collapse_repeats("") == "" and collapse_repeats("x") == "x"


def test_streaming_collapser_matches_runs_of_one_line():
    collapser = RunCollapser()
    shown = []
    for line in ["a", _ceres(1), _ceres(2), _ceres(3), "b"]:
        shown += collapser.feed(line)
    shown += collapser.flush()
    assert shown == ["a", _ceres(1) + " (repeated 3 times)", "b"]


def test_collapse_file_rewrites_a_log(tmp_path):
    log = tmp_path / "seed-0.log"
    log.write_text("x\n" * 100)
    assert collapse_file(log) and log.read_text() == "x (repeated 100 times)\n"
    assert not collapse_file(log)  # nothing left to collapse


def test_captured_stderr_of_a_library_is_shown_collapsed(tmp_path):
    # what a C++ library writes to file descriptor 2, seen by the terminal (here: a pipe) collapsed
    code = ("import os, sys\n"
            "from wildbench.core.logs import collapsed_stderr\n"
            f"with collapsed_stderr({str(tmp_path / 'calib.log')!r}):\n"
            f"    for i in range(200):\n"
            f"        os.write(2, b{_ceres(0)!r} + b'\\n')\n"
            "    print('progress 1/2', file=sys.stderr)\n"
            "print('after', file=sys.stderr)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          env=dict(os.environ))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.splitlines() == [_ceres(0) + " (repeated 200 times)", "progress 1/2", "after"]
    assert (tmp_path / "calib.log").read_text().count("Linear solver failure") == 200


def test_run_folder_log_is_collapsed(tmp_path):
    from wildbench.core.run import RunResult, write_run

    result = RunResult(status="failed", method="m", config={}, seed=0, error="e")
    write_run(tmp_path / "run", result, log="\n".join([_ceres(i) for i in range(40)] + ["the end"]))
    assert (tmp_path / "run" / "log.txt").read_text().splitlines() == [_ceres(0) + " (repeated 40 times)",
                                                                       "the end"]


def test_command_failure_reason_keeps_what_came_before_the_repeats(tiny_sequence_dir, tmp_path):
    from reconstructors.command import CommandConfig, CommandReconstructor
    from wildbench.app.execute import execute
    from wildbench.core.sequence import Sequence

    command = "echo 'the real reason'; for i in $(seq 2000); do echo 'W0101 warn: dense Cholesky'; done; exit 3"
    result = execute(CommandReconstructor(CommandConfig(command=command)), Sequence.load(tiny_sequence_dir),
                     tmp_path / "run")
    assert result.status == "failed"
    assert "the real reason" in result.error and "(repeated 2000 times)" in result.error


def test_brief_keeps_the_first_and_the_last_line():
    from wildbench.core.logs import brief

    assert brief("command exited with code 127; output tail:\nfoo\nbash: x: command not found\n") == \
        "command exited with code 127; output tail: … bash: x: command not found"
    assert brief("one line") == "one line" and brief(None) == "" and brief("  \n ") == ""
    long = brief("a" * 500 + "\n" + "b" * 500, limit=100)
    assert len(long) <= 100 and long.startswith("a") and long.endswith("b")
