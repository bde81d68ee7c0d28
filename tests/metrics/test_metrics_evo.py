"""ATE and RPE equal evo's (evo_ape / evo_rpe, with -a and -as) to 1e-6, for TUM, KITTI and EuRoC files.

evo is GPL: it is imported here, in the tests, and never from the package.
The trajectory files are written by :mod:`metrics.io` and read back by both
evo's readers and ours, so the readers and the association are compared too.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from evo import main_ape, main_rpe
from evo.core import metrics as evo_metrics
from evo.core import sync
from evo.tools import file_interface
from scipy.spatial.transform import Rotation

from metrics.accuracy import ate, rpe
from metrics.io import associate, matched_pair, read_trajectory, write_trajectory
from wildbench.core.geometry import invert
from wildbench.core.trajectory import Trajectory

TOL = 1e-6
STATS = ("rmse", "mean", "median", "std", "min", "max", "sse")
ALIGN = {"none": (False, False), "se3": (True, False), "sim3": (True, True)}


def random_pair(seed: int, n: int, *, scale: float = 1.0, noise: float = 0.05, fmt: str = "tum"):
    """(ref, est) trajectories: est is a similarity-transformed (``scale``), noisy, jittered, partial copy."""
    rng = np.random.default_rng(seed)
    C = np.cumsum(rng.normal(0, 0.3, size=(n, 3)), axis=0)
    R = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.05, size=(n, 3)), axis=0)).as_matrix()
    Q = Rotation.random(random_state=seed).as_matrix()
    Ce = scale * (C + rng.normal(0, noise, size=C.shape)) @ Q.T + rng.normal(0, 10, size=3)
    Re = Q @ R @ Rotation.from_rotvec(rng.normal(0, 0.02, size=(n, 3))).as_matrix()
    t_ref = 1000.0 + np.arange(n) / 20.0
    if fmt == "kitti":
        keep, t_est = np.arange(n), t_ref
    else:  # drop some estimates, jitter stamps within the tolerance, add stamps with no partner
        keep = np.sort(rng.choice(n, size=int(0.85 * n), replace=False))
        t_est = t_ref[keep] + rng.uniform(-0.008, 0.008, size=len(keep))
        t_est[:3] -= 50.0  # before the reference: never matched
    ref = Trajectory(timestamps=t_ref, R=invert(R, C)[0], t=invert(R, C)[1])
    Rw, tw = invert(Re[keep], Ce[keep])
    order = np.argsort(t_est)
    est = Trajectory(timestamps=t_est[order], R=Rw[order], t=tw[order])
    return ref, est


def evo_read(path: Path, fmt: str):
    if fmt == "tum":
        return file_interface.read_tum_trajectory_file(str(path))
    if fmt == "kitti":
        return file_interface.read_kitti_poses_file(str(path))
    return file_interface.read_euroc_csv_trajectory(str(path))


CASES = [(fmt, seed, n, scale) for fmt in ("tum", "kitti", "euroc")
         for seed, n, scale in ((0, 120, 1.0), (1, 400, 1.0), (2, 250, 0.02), (3, 300, 37.0))]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Each case's files and both sides' matched poses, read once per module."""
    root = tmp_path_factory.mktemp("evo")
    out = {}
    for fmt, seed, n, scale in CASES:
        ref, est = random_pair(seed, n, scale=scale, fmt=fmt)
        ext = "csv" if fmt == "euroc" else "txt"
        ref_path, est_path = root / f"ref-{fmt}-{seed}.{ext}", root / f"est-{fmt}-{seed}.{ext}"
        write_trajectory(ref_path, ref, fmt)
        write_trajectory(est_path, est, fmt)
        evo_ref, evo_est = evo_read(ref_path, fmt), evo_read(est_path, fmt)
        if fmt != "kitti":
            evo_ref, evo_est = sync.associate_trajectories(evo_ref, evo_est, max_diff=0.01)
        r, e = matched_pair(read_trajectory(ref_path, fmt), read_trajectory(est_path, fmt), ref_path=ref_path,
                            est_path=est_path, fmt=fmt)
        out[(fmt, seed)] = dict(ref_path=ref_path, est_path=est_path, evo=(evo_ref, evo_est),
                                ours=(invert(r.R, r.t), invert(e.R, e.t)))
    return out


def assert_stats(ours, theirs: dict) -> None:
    for key in STATS:
        assert abs(getattr(ours, key) - theirs[key]) <= TOL, (key, getattr(ours, key), theirs[key])


@pytest.mark.parametrize("alignment", ["none", "se3", "sim3"])
@pytest.mark.parametrize("fmt,seed", [(c[0], c[1]) for c in CASES])
def test_ate_equals_evo_ape(files, fmt, seed, alignment):
    case = files[(fmt, seed)]
    evo_ref, evo_est = case["evo"]
    (rR, rC), (eR, eC) = case["ours"]
    assert len(rC) == evo_ref.num_poses
    align, scale = ALIGN[alignment]
    res = main_ape.ape(copy.deepcopy(evo_ref), copy.deepcopy(evo_est), evo_metrics.PoseRelation.translation_part,
                       align=align, correct_scale=scale)
    ours = ate(rR, rC, eR, eC, alignment)
    assert_stats(ours.stats, res.stats)
    np.testing.assert_allclose(ours.errors, res.np_arrays["error_array"], rtol=0, atol=TOL)
    if alignment == "sim3":
        np.testing.assert_allclose(ours.alignment.matrix(), res.np_arrays["alignment_transformation_sim3"],
                                   rtol=1e-9, atol=1e-9)
    rot = main_ape.ape(copy.deepcopy(evo_ref), copy.deepcopy(evo_est), evo_metrics.PoseRelation.rotation_angle_deg,
                       align=align, correct_scale=scale)
    np.testing.assert_allclose(ours.rot_errors_deg, rot.np_arrays["error_array"], rtol=0, atol=TOL)


RPE_SETTINGS = [(1, "frames", False), (5, "frames", False), (3, "frames", True), (2.0, "m", False),
                (1.5, "m", True)]


@pytest.mark.parametrize("delta,unit,all_pairs", RPE_SETTINGS)
@pytest.mark.parametrize("alignment", ["none", "se3", "sim3"])
@pytest.mark.parametrize("fmt,seed", [(c[0], c[1]) for c in CASES if c[1] in (0, 2)])
def test_rpe_equals_evo_rpe(files, fmt, seed, alignment, delta, unit, all_pairs):
    case = files[(fmt, seed)]
    evo_ref, evo_est = case["evo"]
    (rR, rC), (eR, eC) = case["ours"]
    align, scale = ALIGN[alignment]
    ours = rpe(rR, rC, eR, eC, delta=delta, delta_unit=unit, alignment=alignment, all_pairs=all_pairs)
    evo_unit = evo_metrics.Unit.frames if unit == "frames" else evo_metrics.Unit.meters
    for relation, stats in ((evo_metrics.PoseRelation.translation_part, ours.trans_stats),
                            (evo_metrics.PoseRelation.rotation_angle_deg, ours.rot_stats)):
        res = main_rpe.rpe(copy.deepcopy(evo_ref), copy.deepcopy(evo_est), relation, delta=delta,
                           delta_unit=evo_unit, all_pairs=all_pairs, align=align, correct_scale=scale)
        assert stats.n == len(res.np_arrays["error_array"])
        assert_stats(stats, res.stats)


def test_rpe_pairs_from_reference_equals_evo(files):
    evo_ref, evo_est = files[("tum", 2)]["evo"]
    (rR, rC), (eR, eC) = files[("tum", 2)]["ours"]
    ours = rpe(rR, rC, eR, eC, delta=1.0, delta_unit="m", alignment="sim3", pairs_from_reference=True)
    res = main_rpe.rpe(copy.deepcopy(evo_ref), copy.deepcopy(evo_est), evo_metrics.PoseRelation.translation_part,
                       delta=1.0, delta_unit=evo_metrics.Unit.meters, pairs_from_reference=True, align=True,
                       correct_scale=True)
    assert_stats(ours.trans_stats, res.stats)


def test_association_equals_evo_matching():
    rng = np.random.default_rng(5)
    for trial in range(20):
        a = np.sort(rng.uniform(0, 10, size=int(rng.integers(5, 60))))
        b = np.sort(rng.choice(np.round(rng.uniform(0, 10, size=80), 2), size=int(rng.integers(5, 80))))
        b = np.unique(b)
        if trial % 3 == 0:
            a = np.unique(np.round(a, 2))  # exact ties between stamps
        for ref, est in ((a, b), (b, a)):
            short_is_ref = len(est) > len(ref)
            s, l = (ref, est) if short_is_ref else (est, ref)
            i_s, i_l = sync.matching_time_indices(s, l, max_diff=0.05)
            i_ref, i_est = associate(ref, est, 0.05)
            exp_ref, exp_est = (i_s, i_l) if short_is_ref else (i_l, i_s)
            assert i_ref.tolist() == list(exp_ref) and i_est.tolist() == list(exp_est)


@pytest.mark.parametrize("alignment,flags", [("se3", ["--align", "se3"]), ("sim3", ["--align", "sim3"])])
def test_cli_ate_and_rpe_json_equal_evo(files, alignment, flags):
    from wildbench.app.cli import main

    case = files[("tum", 3)]
    evo_ref, evo_est = case["evo"]
    align, scale = ALIGN[alignment]
    runner = CliRunner()
    out = runner.invoke(main, ["ate", str(case["ref_path"]), str(case["est_path"]), "--format", "tum", *flags,
                               "--json"])
    assert out.exit_code == 0, out.output
    res = main_ape.ape(copy.deepcopy(evo_ref), copy.deepcopy(evo_est), evo_metrics.PoseRelation.translation_part,
                       align=align, correct_scale=scale)
    assert abs(json.loads(out.output)["rmse"] - res.stats["rmse"]) <= TOL
    out = runner.invoke(main, ["rpe", str(case["ref_path"]), str(case["est_path"]), *flags, "--delta", "4",
                               "--json"])
    assert out.exit_code == 0, out.output
    res = main_rpe.rpe(copy.deepcopy(evo_ref), copy.deepcopy(evo_est), evo_metrics.PoseRelation.rotation_angle_deg,
                       delta=4, delta_unit=evo_metrics.Unit.frames, align=align, correct_scale=scale)
    assert abs(json.loads(out.output)["rot_deg_rmse"] - res.stats["rmse"]) <= TOL


def test_cli_euroc_reference_tum_estimate_equals_evo(tmp_path):
    """evo_ape euroc GT.csv EST.tum -as: EuRoC ground truth against a TUM estimate."""
    from wildbench.app.cli import main

    ref, est = random_pair(11, 200, scale=0.05)
    write_trajectory(tmp_path / "gt.csv", ref, "euroc")
    write_trajectory(tmp_path / "est.txt", est, "tum")
    evo_ref, evo_est = sync.associate_trajectories(file_interface.read_euroc_csv_trajectory(str(tmp_path / "gt.csv")),
                                                   file_interface.read_tum_trajectory_file(str(tmp_path / "est.txt")),
                                                   max_diff=0.01)
    res = main_ape.ape(evo_ref, evo_est, evo_metrics.PoseRelation.translation_part, align=True, correct_scale=True)
    out = CliRunner().invoke(main, ["ate", str(tmp_path / "gt.csv"), str(tmp_path / "est.txt"), "--format", "euroc",
                                    "--est-format", "tum", "--align", "sim3", "--json"])
    assert out.exit_code == 0, out.output
    ours = json.loads(out.output)
    assert ours["n_matched"] == evo_ref.num_poses
    for key in STATS:
        assert abs(ours[key] - res.stats[key]) <= TOL
    out = CliRunner().invoke(main, ["ate", str(tmp_path / "gt.csv"), str(tmp_path / "est.txt"), "--format", "kitti",
                                    "--est-format", "tum"])
    assert out.exit_code == 2 and "both files must be KITTI" in out.output
