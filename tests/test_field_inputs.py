"""Inputs as the field writes them: trajectory files with repeated timestamps, known intrinsics, portrait
videos, image folders without a frame rate, nerfstudio ``transforms.json``."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from wildbench.cli import main

# --- ate / rpe on files with repeated timestamps, as evo reads and associates them -------------------------------


def _tum_lines(stamps: np.ndarray, C: np.ndarray, q: np.ndarray) -> str:
    return "".join(" ".join(repr(float(v)) for v in (t, *c, *x)) + "\n" for t, c, x in zip(stamps, C, q))


def _repeated_pair(tmp_path: Path, fmt: str, out_of_order: bool = False) -> tuple[Path, Path, int, int]:
    """A reference and an estimate whose timestamps repeat (both files), and go back (``out_of_order``)."""
    rng = np.random.default_rng(3)
    n = 80
    t = 100.0 + np.arange(n) / 10.0
    C = np.cumsum(rng.normal(0, 0.2, size=(n, 3)), axis=0)
    q = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.05, size=(n, 3)), axis=0)).as_quat()
    ref_t = t.copy()
    ref_t[[10, 11, 40]] = ref_t[[9, 10, 39]]  # 11 repeats 10 repeats 9; 40 repeats 39: 3 poses
    ref_t[11] = ref_t[9]
    est_keep = np.sort(rng.choice(n, size=60, replace=False))
    est_t = t[est_keep] + rng.uniform(-0.004, 0.004, size=60)
    est_t[[20, 21]] = est_t[19]  # 2 repeated
    n_est_bad = 2
    if out_of_order:
        est_t[[30, 31]] = est_t[[31, 30]]  # one pose goes back in time
        n_est_bad += 1
    Q = Rotation.random(random_state=1)
    est_C = 2.5 * Q.apply(C[est_keep] + rng.normal(0, 0.03, size=(60, 3))) + 4.0
    est_q = (Q * Rotation.from_quat(q[est_keep])).as_quat()
    if fmt == "tum":
        ref, est = tmp_path / "ref.txt", tmp_path / "est.txt"
        ref.write_text("# t tx ty tz qx qy qz qw\n" + _tum_lines(ref_t, C, q))
        est.write_text(_tum_lines(est_t, est_C, est_q))
    else:
        ref, est = tmp_path / "ref.csv", tmp_path / "est.csv"
        for path, ts, cs, qs in ((ref, ref_t, C, q), (est, est_t, est_C, est_q)):
            ns = np.round(ts * 1e9).astype(np.int64)
            path.write_text("#timestamp [ns],x,y,z,qw,qx,qy,qz\n" + "".join(
                f"{int(a)}," + ",".join(repr(float(v)) for v in (*c, x[3], x[0], x[1], x[2])) + "\n"
                for a, c, x in zip(ns, cs, qs)))
    return ref, est, 3, n_est_bad


def _evo_pair(ref: Path, est: Path, fmt: str):
    from evo.core import sync
    from evo.tools import file_interface

    read = file_interface.read_tum_trajectory_file if fmt == "tum" else file_interface.read_euroc_csv_trajectory
    return sync.associate_trajectories(read(str(ref)), read(str(est)), max_diff=0.01)


@pytest.mark.parametrize("fmt, out_of_order", [("tum", False), ("tum", True), ("euroc", False)])
def test_ate_rpe_with_repeated_timestamps_equal_evo(tmp_path, fmt, out_of_order):
    from evo import main_ape, main_rpe
    from evo.core import metrics as evo_metrics

    ref, est, n_ref_bad, n_est_bad = _repeated_pair(tmp_path, fmt, out_of_order)
    evo_ref, evo_est = _evo_pair(ref, est, fmt)
    runner = CliRunner()
    for align, flags in (("none", []), ("sim3", ["--align", "sim3"])):
        out = runner.invoke(main, ["ate", str(ref), str(est), "--format", fmt, *flags, "--json"])
        assert out.exit_code == 0, out.output
        ours = json.loads(out.stdout)
        res = main_ape.ape(copy.deepcopy(evo_ref), copy.deepcopy(evo_est),
                           evo_metrics.PoseRelation.translation_part, align=align != "none",
                           correct_scale=align == "sim3")
        assert ours["n_matched"] == evo_ref.num_poses
        for key in ("rmse", "mean", "median", "max", "min", "sse"):
            assert abs(ours[key] - res.stats[key]) <= 1e-6, key
        warnings = [line for line in out.stderr.splitlines() if line.startswith("warning:")]
        assert len(warnings) == 2, out.stderr
        assert f"{ref}: {n_ref_bad} of " in warnings[0] and f"{est}: {n_est_bad} of " in warnings[1]
        out = runner.invoke(main, ["rpe", str(ref), str(est), "--format", fmt, *flags, "--delta", "3", "--json"])
        assert out.exit_code == 0, out.output
        ours = json.loads(out.stdout)
        for relation, prefix in ((evo_metrics.PoseRelation.translation_part, "trans_"),
                                 (evo_metrics.PoseRelation.rotation_angle_deg, "rot_deg_")):
            res = main_rpe.rpe(copy.deepcopy(evo_ref), copy.deepcopy(evo_est), relation, delta=3,
                               delta_unit=evo_metrics.Unit.frames, align=align != "none",
                               correct_scale=align == "sim3")
            assert abs(ours[prefix + "rmse"] - res.stats["rmse"]) <= 1e-6, prefix


def test_association_of_repeated_and_unsorted_stamps_equals_evo():
    from evo.core import sync

    from metrics.io import associate

    rng = np.random.default_rng(7)
    for trial in range(30):
        a = np.round(np.sort(rng.uniform(0, 5, size=int(rng.integers(3, 40)))), 2)
        b = np.round(np.sort(rng.uniform(0, 5, size=int(rng.integers(3, 60)))), 2)  # repeats after rounding
        if trial % 2:
            swap = rng.integers(0, len(b) - 1)
            b[[swap, swap + 1]] = b[[swap + 1, swap]]
        for ref, est in ((a, b), (b, a)):
            short_is_ref = len(est) > len(ref)
            s, long = (ref, est) if short_is_ref else (est, ref)
            i_s, i_l = sync.matching_time_indices(s, long, max_diff=0.03)
            i_ref, i_est = associate(ref, est, 0.03)
            exp_ref, exp_est = (i_s, i_l) if short_is_ref else (i_l, i_s)
            assert i_ref.tolist() == list(exp_ref) and i_est.tolist() == list(exp_est)


def test_sequence_groundtruth_still_refuses_repeated_timestamps(tmp_path):
    from metrics.io import read_trajectory
    from wildbench.errors import InputError

    path = tmp_path / "gt.txt"
    path.write_text("0 0 0 0 0 0 0 1\n0 1 0 0 0 0 0 1\n")
    with pytest.raises(InputError, match="line 2: timestamps are not strictly increasing"):
        read_trajectory(path, "tum")
    assert len(read_trajectory(path, "tum", strict=False)) == 2
