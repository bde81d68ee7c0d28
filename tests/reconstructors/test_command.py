"""The ``command`` reconstructor: external programs that work, crash, hang or write garbage."""

import sys
import textwrap
import time

import numpy as np
import pytest

from reconstructors.command import CommandConfig, CommandReconstructor
from wildbench.app.execute import execute
from wildbench.core.run import RunFolder
from wildbench.core.sequence import Sequence

PY = sys.executable


def _script(tmp_path, body: str):
    path = tmp_path / "prog.py"
    path.write_text(textwrap.dedent(body))
    return path


def _execute(seq_dir, tmp_path, command, **cfg):
    seq = Sequence.load(seq_dir)
    result = execute(CommandReconstructor(CommandConfig(command=command, **cfg)), seq, tmp_path / "run")
    return seq, result


def test_tum_output_is_read_back(tiny_sequence_dir, tmp_path):
    prog = _script(tmp_path, """
        import shutil, sys
        seq, calib, out = sys.argv[1:4]
        fx, fy, cx, cy = map(float, open(calib).read().split())
        assert fx > 0 and cx > 0
        lines = [l for l in open(seq + '/groundtruth.txt').read().splitlines() if not l.startswith('#')]
        open(out + '/trajectory.txt', 'w').write('\\n'.join(l for l in lines[::2]) + '\\n')
        print('done')
    """)
    seq, result = _execute(tiny_sequence_dir, tmp_path, f"{PY} {prog} {{sequence}} {{intrinsics}} {{out}}")
    assert result.status == "ok", result.error
    traj = RunFolder(tmp_path / "run").trajectory()
    gt = seq.groundtruth()
    assert len(traj) == 12
    np.testing.assert_allclose(traj.t, gt.t[::2], atol=1e-9)
    assert result.details["exit_code"] == 0


def test_colmap_output_is_read_back(tiny_sequence_dir, tmp_path):
    from reconstructors.oracle import OracleConfig, OracleReconstructor

    execute(OracleReconstructor(OracleConfig(split=2)), Sequence.load(tiny_sequence_dir), tmp_path / "oracle")
    command = f"cp -r {tmp_path}/oracle/models {{out}}/sparse"
    _, result = _execute(tiny_sequence_dir, tmp_path, command)
    assert result.status == "ok", result.error
    assert [m.n_images for m in result.models] == [12, 12]


def test_crash_becomes_failed_run(tiny_sequence_dir, tmp_path):
    prog = _script(tmp_path, "import sys\nprint('loading network weights')\nraise SystemExit('CUDA error: out of memory')\n")
    _, result = _execute(tiny_sequence_dir, tmp_path, f"{PY} {prog}")
    assert result.status == "failed"
    assert "exited with code 1" in result.error and "CUDA error" in result.error
    assert RunFolder(tmp_path / "run").result.status == "failed"


def test_segfault_becomes_failed_run(tiny_sequence_dir, tmp_path):
    _, result = _execute(tiny_sequence_dir, tmp_path, "kill -SEGV $$")
    assert result.status == "failed" and "signal 11" in result.error


def test_hang_becomes_timeout(tiny_sequence_dir, tmp_path):
    start = time.monotonic()
    _, result = _execute(tiny_sequence_dir, tmp_path, "echo started; sleep 60 & sleep 60", timeout=1.0)
    assert time.monotonic() - start < 20
    assert result.status == "timeout" and "time limit" in result.error and "started" in result.error


@pytest.mark.parametrize("content", ["garbage garbage\n", "0 1 2 3 0 0 0 1\n"])
def test_garbage_output_becomes_failed(tiny_sequence_dir, tmp_path, content):
    prog = _script(tmp_path, f"import sys\nopen(sys.argv[1] + '/trajectory.txt', 'w').write({content!r})\n")
    _, result = _execute(tiny_sequence_dir, tmp_path, f"{PY} {prog} {{out}}", time_tolerance=1e-6)
    if content.startswith("garbage"):
        assert result.status == "failed" and "unreadable" in result.error
    else:  # one pose at t=0 matches frame 0: a valid, if tiny, result
        assert result.status == "ok" and result.models[0].n_images == 1


def test_no_output_becomes_failed(tiny_sequence_dir, tmp_path):
    _, result = _execute(tiny_sequence_dir, tmp_path, "true")
    assert result.status == "failed" and "neither trajectory.txt nor a COLMAP model" in result.error


def test_bad_placeholder(tiny_sequence_dir, tmp_path):
    with pytest.raises(ValueError, match="placeholder"):
        _execute(tiny_sequence_dir, tmp_path, "prog {nosuch}")
