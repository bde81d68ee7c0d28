"""Trajectory readers/writers and bad input: every problem is one clear error naming the file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from metrics.io import associate, detect_format, matched_pair, read_trajectory, write_trajectory
from wildbench.core.errors import InputError
from wildbench.core.geometry import invert
from wildbench.core.trajectory import Trajectory


def traj(n: int = 30, seed: int = 0, t0: float = 0.0) -> Trajectory:
    rng = np.random.default_rng(seed)
    R_c2w = Rotation.random(n, random_state=seed).as_matrix()
    R, t = invert(R_c2w, rng.normal(size=(n, 3)))
    return Trajectory(timestamps=t0 + np.arange(n) * 0.05, R=R, t=t)


@pytest.mark.parametrize("fmt", ["tum", "kitti", "euroc"])
def test_round_trip(tmp_path, fmt):
    a = traj()
    path = tmp_path / f"a.{fmt}"
    write_trajectory(path, a, fmt)
    b = read_trajectory(path, fmt)
    np.testing.assert_allclose(b.R, a.R, atol=1e-12)
    np.testing.assert_allclose(b.t, a.t, atol=1e-12)
    if fmt != "kitti":
        np.testing.assert_allclose(b.timestamps, a.timestamps, atol=1e-9)
    assert detect_format(path) == fmt
    np.testing.assert_allclose(read_trajectory(path, "auto").t, a.t, atol=1e-12)


TUM_LINE = "0.0 1 2 3 0 0 0 1\n"
KITTI_LINE = "1 0 0 1 0 1 0 2 0 0 1 3\n"
EUROC_LINE = "1000000000,1,2,3,1,0,0,0\n"


def second(line: str, fmt: str) -> str:
    return {"tum": line.replace("0.0", "0.1", 1), "kitti": line,
            "euroc": line.replace("1000000000", "1100000000", 1)}[fmt]


@pytest.mark.parametrize("fmt,text,message", [
    ("tum", TUM_LINE + "0.1 nan 2 3 0 0 0 1\n", "NaN"),
    ("kitti", KITTI_LINE + "1 0 0 nan 0 1 0 2 0 0 1 3\n", "NaN"),
    ("euroc", EUROC_LINE + "1100000000,1,nan,3,1,0,0,0\n", "NaN"),
    ("tum", TUM_LINE + "0.1 1 2 3 0 0 0.5 1\n", "quaternion norm"),
    ("euroc", EUROC_LINE + "1100000000,1,2,3,2,0,0,0\n", "quaternion norm"),
    ("kitti", KITTI_LINE + "2 0 0 1 0 1 0 2 0 0 1 3\n", "not a rotation"),
    ("tum", "", "no poses"),
    ("kitti", "# only a comment\n", "empty"),
    ("euroc", "#timestamp,x\n", "empty"),
    ("tum", TUM_LINE, "only 1 pose"),
    ("kitti", KITTI_LINE, "only 1 pose"),
    ("euroc", EUROC_LINE, "only 1 pose"),
    ("tum", "0 1 2 3 4\n", "expected 8"),
    ("kitti", "1 2 3\n", "expected 12"),
    ("euroc", "1,2,3\n", "at least 8"),
    ("tum", TUM_LINE + "0.1 1 2 x 0 0 0 1\n", "not a number"),
])
def test_bad_input_names_the_file(tmp_path, fmt, text, message):
    path = tmp_path / f"bad-{fmt}.txt"
    path.write_text(text)
    with pytest.raises(InputError, match=message) as info:
        read_trajectory(path, fmt)
    assert info.value.path == path
    assert str(path) in str(info.value)


def test_unknown_format(tmp_path):
    path = tmp_path / "x.txt"
    path.write_text("1 2 3 4 5\n1 2 3 4 5\n")
    with pytest.raises(InputError, match="unknown trajectory format") as info:
        read_trajectory(path, "auto")
    assert info.value.path == path
    with pytest.raises(InputError, match="unknown trajectory format 'g2o'"):
        read_trajectory(path, "g2o")
    with pytest.raises(InputError, match="cannot read"):
        read_trajectory(tmp_path / "missing.txt", "tum")


def test_no_overlap_and_single_match(tmp_path):
    ref, est = traj(20), traj(20, seed=1, t0=100.0)
    with pytest.raises(InputError, match="no timestamp overlaps") as info:
        matched_pair(ref, est, ref_path="ref.txt", est_path=tmp_path / "est.txt")
    assert info.value.path == tmp_path / "est.txt"
    one = traj(20, seed=1, t0=0.95)  # only its first stamp (0.95) meets the reference's last one
    with pytest.raises(InputError, match="only 1 pose matches"):
        matched_pair(ref, one, ref_path="ref.txt", est_path="est.txt")
    with pytest.raises(InputError, match="same length"):
        matched_pair(traj(20), traj(19), ref_path="r", est_path="e", fmt="kitti")


def test_association_tolerance_and_default():
    t_ref = np.arange(10) * 0.1
    i_ref, i_est = associate(t_ref, t_ref + 0.009)
    assert i_ref.tolist() == list(range(10)) and i_est.tolist() == list(range(10))
    assert len(associate(t_ref, t_ref + 0.011)[0]) == 0
    assert len(associate(t_ref, t_ref + 0.011, max_diff=0.02)[0]) == 10


def test_cli_bad_input_is_one_error_line(tmp_path):
    from wildbench.app.cli import main

    good, bad = tmp_path / "good.txt", tmp_path / "bad.txt"
    write_trajectory(good, traj(), "tum")
    bad.write_text("")
    result = CliRunner().invoke(main, ["ate", str(good), str(bad)])
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and str(bad) in lines[0]
    shifted = tmp_path / "shifted.txt"
    write_trajectory(shifted, traj(t0=50.0), "tum")
    result = CliRunner().invoke(main, ["rpe", str(good), str(shifted), "--delta", "2"])
    assert result.exit_code == 2 and "no timestamp overlaps" in result.output
    result = CliRunner().invoke(main, ["ate", str(good), str(good), "--format", "xyz"])
    assert result.exit_code == 2


def test_cli_ate_table(tmp_path):
    from wildbench.app.cli import main

    a = tmp_path / "a.csv"
    write_trajectory(a, traj(), "euroc")
    result = CliRunner().invoke(main, ["ate", str(a), str(a), "--format", "euroc", "--align", "sim3"])
    assert result.exit_code == 0, result.output
    rows = dict(line.split(None, 1) for line in result.output.strip().splitlines())
    assert float(rows["rmse"]) < 1e-9 and int(rows["n_matched"]) == 30
