"""Fuzzed inputs: mutations of sequence.json, groundtruth.txt and a suite TOML.

Every case either runs or exits 2 with one ``error:`` line: never a traceback, never a partly written
output folder.  ``run`` and ``metrics`` run in full (the oracle on the tiny sequence); ``compare`` runs up
to its plan (everything before the first run: suite, methods, config values, sequences), with the runs
themselves replaced by a stub, as a suite's values could ask for millions of runs.  Deterministic
(``derandomize``) and small, so the file takes seconds.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import traceback
from pathlib import Path
from types import SimpleNamespace
from unittest import mock

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from wildbench.app.cli import main

#: Deterministic by default; ``WILDBENCH_FUZZ_EXAMPLES=700 WILDBENCH_FUZZ_RANDOM=1`` explores further.
FUZZ = settings(max_examples=int(os.environ.get("WILDBENCH_FUZZ_EXAMPLES", 60)),
                derandomize=not os.environ.get("WILDBENCH_FUZZ_RANDOM"), deadline=None, database=None,
                print_blob=True, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

#: Values a careless or broken writer puts where a number, string, list or object belongs.
NASTY_JSON = [None, True, False, -1, 0, 1, 0.5, -0.0, 1e308, 2 ** 70, -(2 ** 70), math.nan, math.inf, -math.inf,
              "wide", "", "12", "1e3", " 160 ", [], {}, [1, 2], {"a": 1}, "images/missing.png", "../../../etc/passwd",
              "/", "images", "images/", "\u0661\u0662", "PINHOLE", "OPENCV"]
#: Tokens for a TUM line.
NASTY_TOKENS = ["nan", "NaN", "inf", "-inf", "1e400", "-1e400", "abc", "0", "-1", "1e-300", "0x10", "1,5", "\u0661",
                "+5", "--1", "1.0.0", "", "2", "0.7071067811865476"]
#: TOML literals for a ``key = value`` line.
NASTY_TOML = ['-1', '0', '1', 'nan', 'inf', '-inf', '+inf', '"x"', '""', '[]', '{}', 'true', 'false', '1e999',
              '[0, -1]', '[1, 1]', '["a"]', '3.5', '99999999999999999999', '9999999999', '"../nowhere"',
              '["/nonexistent"]', '[""]', '"oracle"', '"nosuch"', '0.0', '1979-05-27', '[[1]]', '"a\\u0000b"']


def _listing(root: Path) -> dict[str, int]:
    """Every file and folder under ``root`` (links not followed), with file sizes."""
    out = {}
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            path = Path(folder) / name
            out[str(path.relative_to(root))] = path.lstat().st_size if name in files else -1
    return out


def _invoke(args: list[str]):
    return CliRunner().invoke(main, args, catch_exceptions=True)


def _check(result, what: str, root: Path, before: dict[str, int], run_dir: Path | None = None) -> None:
    """Exit 0, or exit 2 with one ``error:`` line and nothing new under ``root``; never a traceback.

    With ``run_dir``, exit 1 is a run that ran and failed: a whole run folder whose reason is the method's
    own (a crash inside the method would be a traceback in ``result.json``).
    """
    exc = result.exception
    if exc is not None and not isinstance(exc, SystemExit):
        raise AssertionError(f"{what}: traceback\n{''.join(traceback.format_exception(exc))}\n{result.output}")
    assert "Traceback" not in result.output, (what, result.output)
    if run_dir is not None and result.exit_code == 1:
        saved = json.loads((run_dir / "result.json").read_text())
        assert saved["status"] == "failed" and "Traceback" not in (saved.get("error") or ""), (what, saved)
        return
    assert result.exit_code in (0, 2), (what, result.exit_code, result.output)
    if result.exit_code == 2:
        errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
        assert len(errors) == 1 and len(errors[0]) > len("error: "), (what, result.stderr)
        assert not result.stdout.strip(), (what, result.stdout)
        assert _listing(root) == before, (what, "left files behind", set(_listing(root)) ^ set(before))


def _sequence_case(tiny: Path, sequence_json: bytes, groundtruth: bytes | None) -> None:
    """``run oracle``, then ``metrics`` and ``ate`` on a copy of the tiny sequence with these two files."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        seq = root / "seq"
        seq.mkdir()
        for folder in ("images", "depth"):
            os.symlink(tiny / folder, seq / folder)
        (seq / "sequence.json").write_bytes(sequence_json)
        if groundtruth is not None:
            (seq / "groundtruth.txt").write_bytes(groundtruth)
        before = _listing(root)
        run = _invoke(["run", "oracle", str(seq), "--out", str(root / "run")])
        _check(run, "run", root, before, root / "run")
        if run.exit_code in (0, 1):
            assert (root / "run" / "result.json").is_file()
            before = _listing(root)
            _check(_invoke(["metrics", str(root / "run")]), "metrics", root, before)
        if groundtruth is not None:
            before = _listing(root)
            gt = str(seq / "groundtruth.txt")
            _check(_invoke(["ate", gt, gt, "--align", "sim3"]), "ate", root, before)
            _check(_invoke(["rpe", gt, gt, "--delta", "2"]), "rpe", root, before)


def _paths(doc, prefix=()) -> list[tuple]:
    """Paths to every value of a JSON document (frames: the first two and the last only)."""
    out = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for key, value in items:
        if prefix == ("frames",) and key not in (0, 1, len(doc) - 1):
            continue
        out.append(prefix + (key,))
        out.extend(_paths(value, prefix + (key,)))
    return out


def _parent(doc, path: tuple):
    for key in path[:-1]:
        doc = doc[key]
    return doc


@st.composite
def sequence_json_mutations(draw, base: dict) -> bytes:
    doc = json.loads(json.dumps(base))
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["set", "set", "set", "delete", "add", "swap_frames", "duplicate_frame"]))
        paths = _paths(doc) if isinstance(doc, (dict, list)) else []
        if op in ("set", "delete") and paths:
            path = draw(st.sampled_from(paths))
            parent = _parent(doc, path)
            if op == "set":
                parent[path[-1]] = draw(st.sampled_from(NASTY_JSON))
            else:
                del parent[path[-1]]
        elif op == "add" and isinstance(doc, dict):
            doc[draw(st.sampled_from(["bogus", "Frames", "fps ", "format"]))] = draw(st.sampled_from(NASTY_JSON))
        elif op in ("swap_frames", "duplicate_frame") and isinstance(doc, dict) \
                and isinstance(doc.get("frames"), list) and len(doc["frames"]) > 1:
            i = draw(st.integers(0, len(doc["frames"]) - 2))
            frames = doc["frames"]
            if op == "swap_frames":
                frames[i], frames[i + 1] = frames[i + 1], frames[i]
            else:
                frames.insert(i, json.loads(json.dumps(frames[i])))
        elif draw(st.booleans()):
            doc = draw(st.sampled_from(NASTY_JSON))
    text = json.dumps(doc, indent=1).encode()
    ending = draw(st.sampled_from(["whole", "whole", "whole", "truncated", "bytes"]))
    if ending == "truncated":
        text = text[:draw(st.integers(0, max(0, len(text) - 1)))]
    elif ending == "bytes":
        text = b"\xff\xfe" + text[:40]
    return text


@st.composite
def groundtruth_mutations(draw, base: str) -> bytes | None:
    lines = base.splitlines()
    for _ in range(draw(st.integers(1, 3))):
        data = [i for i, line in enumerate(lines) if line.strip() and not line.startswith("#")]
        op = draw(st.sampled_from(["token", "token", "token", "delete", "duplicate", "swap", "drop_token",
                                   "add_token", "scale_quaternion", "zero_quaternion", "crlf", "tabs"]))
        if not data:
            break
        i = draw(st.sampled_from(data))
        parts = lines[i].split()
        if op == "token" and parts:
            parts[draw(st.integers(0, len(parts) - 1))] = draw(st.sampled_from(NASTY_TOKENS))
            lines[i] = " ".join(parts)
        elif op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "swap" and i + 1 < len(lines):
            lines[i], lines[i + 1] = lines[i + 1], lines[i]
        elif op == "drop_token" and parts:
            lines[i] = " ".join(parts[:-1])
        elif op == "add_token":
            lines[i] = lines[i] + " 0"
        elif op in ("scale_quaternion", "zero_quaternion") and len(parts) == 8:
            try:
                q = [float(p) * (2.0 if op == "scale_quaternion" else 0.0) for p in parts[4:]]
            except ValueError:
                continue
            lines[i] = " ".join(parts[:4] + [repr(v) for v in q])
        elif op == "crlf":
            lines[i] = lines[i] + "\r"
        elif op == "tabs":
            lines[i] = "\t".join(parts)
    ending = draw(st.sampled_from(["whole"] * 6 + ["truncated", "empty", "comments", "bytes", "missing"]))
    text = "\n".join(lines) + "\n"
    if ending == "missing":
        return None
    if ending == "truncated":
        return text.encode()[:draw(st.integers(0, len(text)))]
    if ending == "empty":
        return b""
    if ending == "comments":
        return b"# t tx ty tz qx qy qz qw\n# nothing else\n"
    if ending == "bytes":
        return b"\x00\xff" * 20
    return text.encode()


@given(data=st.data())
@FUZZ
def test_mutated_sequence_json_runs_or_exits_2(tiny_sequence_dir, data):
    base = json.loads((tiny_sequence_dir / "sequence.json").read_text())
    text = data.draw(sequence_json_mutations(base), label="sequence.json")
    _sequence_case(tiny_sequence_dir, text, (tiny_sequence_dir / "groundtruth.txt").read_bytes())


@given(data=st.data())
@FUZZ
def test_mutated_groundtruth_runs_or_exits_2(tiny_sequence_dir, data):
    base = (tiny_sequence_dir / "groundtruth.txt").read_text()
    text = data.draw(groundtruth_mutations(base), label="groundtruth.txt")
    _sequence_case(tiny_sequence_dir, (tiny_sequence_dir / "sequence.json").read_bytes(), text)


SUITE = """\
sequences = ["seq"]
seeds = 2
timeout = 60
memory_limit = 2
psnr = false

[methods.clean]
method = "oracle"

[methods.noisy]
method = "oracle"
pose_noise = 0.01
drop = 0.1
"""


@st.composite
def suite_mutations(draw) -> str:
    lines = SUITE.splitlines()
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["value", "value", "value", "delete", "duplicate", "rename", "garbage",
                                   "table"]))
        if op == "value" and " = " in lines[i]:
            lines[i] = lines[i].split(" = ")[0] + " = " + draw(st.sampled_from(NASTY_TOML))
        elif op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "rename" and " = " in lines[i]:
            key, value = lines[i].split(" = ", 1)
            new_key = draw(st.sampled_from(["seed", "Sequences", "pose-noise", "nosuch_key", "méthode"]))
            lines[i] = f"{new_key} = {value}"
        elif op == "garbage":
            lines.insert(i, draw(st.sampled_from(["= 1", "[", "[methods]", "methods = 3", "x = ", "\x00", '"a" = 1'])))
        elif op == "table":
            lines.insert(i, draw(st.sampled_from(['[methods."a/b"]', "[methods.-x]", "[methods.ok]", "[methods.clean]",
                                                  "[methods..]", "[other]"])))
    text = "\n".join(lines) + "\n"
    if draw(st.integers(0, 9)) == 0:
        text = text[:draw(st.integers(0, len(text)))]
    return text


def _no_runs(plan, **kwargs):
    """``run_compare`` stand-in: the plan was made, so the compare would run."""
    assert plan.tasks and all(t.timeout_s > 0 and math.isfinite(t.timeout_s) for t in plan.tasks)
    return SimpleNamespace(runs=None, written=[], interrupted=False, errors={}, ran=[], skipped=[], unfinished=[])


@given(data=st.data())
@FUZZ
def test_mutated_suite_toml_plans_or_exits_2(tiny_sequence_dir, data):
    _suite_case(tiny_sequence_dir, data.draw(suite_mutations(), label="suite.toml"))


@pytest.mark.parametrize("line, message", [
    ("timeout = inf", "timeout = inf: expected a positive number"),
    ("memory_limit = nan", "memory_limit = nan: expected a positive number"),
    ("seeds = 99999999999999999999", "at most 10000 seeds"),
])
def test_suite_values_found_by_fuzzing_exit_2(tiny_sequence_dir, line, message):
    key = line.split(" = ")[0]
    text = "\n".join(line if row.startswith(key + " ") else row for row in SUITE.splitlines()) + "\n"
    _suite_case(tiny_sequence_dir, text, message)


def test_a_memory_limit_beyond_any_machine_is_no_address_space_cap():
    """memory_limit = 1e10 (GB) made the worker's setrlimit overflow; a cap beyond the machine is the largest one."""
    code = "from wildbench.app.runner.worker import _limit_address_space; print(_limit_address_space(10 ** 20))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and int(out.stdout) == 2**63 - 1, out.stderr


def _suite_case(tiny: Path, text: str, message: str | None = None) -> None:
    """``compare --suite`` up to its plan (the runs stubbed); ``message``: the exit-2 line must say it."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        os.symlink(tiny, root / "seq")
        (root / "suite.toml").write_text(text)
        before = _listing(root)
        with mock.patch("wildbench.app.runner.compare.run_compare", _no_runs):
            result = _invoke(["compare", "--suite", str(root / "suite.toml"), "--out", str(root / "out"),
                              "--no-report"])
        _check(result, "compare", root, before)
        if message is not None:
            assert result.exit_code == 2 and message in result.stderr, result.output
