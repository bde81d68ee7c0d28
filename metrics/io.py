"""Readers and writers beside the metrics: TUM, KITTI, EuRoC trajectories, COLMAP models, association.

In memory every trajectory is a :class:`wildbench.core.trajectory.Trajectory`
(world-to-camera); the file formats are camera-to-world:

* ``tum``: ``t tx ty tz qx qy qz qw`` per line (:mod:`wildbench.core.trajectory`).
* ``kitti``: 12 numbers per line, the first three rows of the 4x4
  camera-to-world matrix; no timestamps (pose k gets time k, and two KITTI
  files are matched by index, so they must have the same length, as in evo).
* ``euroc``: comma-separated ``timestamp[ns], px, py, pz, qw, qx, qy, qz[, ...]``
  (EuRoC ground truth ``data.csv``; extra columns are ignored).

Association (:func:`associate`) follows evo's ``associate_trajectories``: the
trajectory with fewer poses drives, each of its stamps takes the nearest stamp
of the other within ``max_diff`` (default 0.01 s; a tie goes to the earlier
stamp).  Files whose timestamps repeat or go back are read in file order with
``strict=False`` and matched as evo matches them (repeated stamps: the last of
those below or the first of those above; stamps out of order: evo's linear
search, the first nearest).  Every problem raises :class:`wildbench.core.errors.InputError` naming the file.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from wildbench.core.errors import InputError
from wildbench.core.fsutil import atomic_write_text
from wildbench.core.geometry import check_rotations, invert, quat_wxyz_to_xyzw, quat_xyzw_to_wxyz, tum_to_w2c, w2c_to_tum
from wildbench.core.trajectory import Trajectory, check_increasing, parse_tum, read_text, read_tum, write_tum

FORMATS: tuple[str, ...] = ("tum", "kitti", "euroc")
DEFAULT_MAX_DIFF = 0.01
QUAT_TOLERANCE = 1e-3

__all__ = ["FORMATS", "associate", "detect_format", "read_trajectory", "write_trajectory", "read_tum",
           "write_tum", "read_kitti", "write_kitti", "read_euroc", "write_euroc", "read_models", "matched_pair"]


def _read_text(path: Path) -> str:
    return read_text(path)


def _rows(text: str, path: Path, sep: str | None, min_cols: int, exact: bool,
          what: str) -> tuple[np.ndarray, list[int]]:
    """The numbers of every data line and each one's line of the file (1-based, ``#`` comments counted)."""
    lines = [(n, line.strip()) for n, line in enumerate(text.splitlines(), start=1)]
    lines = [(n, line) for n, line in lines if line and not line.startswith("#")]
    if not lines:
        raise InputError(path, "empty trajectory file (no poses)")
    rows = []
    for number, line in lines:
        parts = [p for p in (line.split(sep) if sep else line.split())]
        if (exact and len(parts) != min_cols) or len(parts) < min_cols:
            raise InputError(path, f"line {number}: expected {what}, got {len(parts)} values")
        try:
            rows.append([float(p) for p in parts[:min_cols]])
        except ValueError:
            raise InputError(path, f"line {number}: not a number in {line!r}") from None
    data = np.asarray(rows, dtype=np.float64)
    if not np.all(np.isfinite(data)):
        bad = int(np.nonzero(~np.isfinite(data).all(axis=1))[0][0])
        raise InputError(path, f"line {lines[bad][0]}: NaN or infinite value")
    return data, [n for n, _ in lines]


def read_kitti(path: str | Path) -> Trajectory:
    """Read a KITTI pose file (3x4 camera-to-world matrices, one per line)."""
    path = Path(path)
    data, numbers = _rows(_read_text(path), path, None, 12, True, "12 numbers (a 3x4 matrix)")
    M = data.reshape(-1, 3, 4)
    ok = check_rotations(M[:, :, :3], atol=1e-4)
    if not ok.all():
        bad = int(np.argmin(ok))
        raise InputError(path, f"line {numbers[bad]}: the 3x3 part is not a rotation matrix")
    R, t = invert(M[:, :, :3], M[:, :, 3])
    return Trajectory(timestamps=np.arange(len(M), dtype=np.float64), R=R, t=t)


def read_euroc(path: str | Path, *, strict: bool = True) -> Trajectory:
    """Read EuRoC csv ground truth (timestamps in nanoseconds, quaternion ``w x y z``); ``strict=False`` keeps
    repeated or decreasing timestamps in file order, as evo does."""
    path = Path(path)
    data, numbers = _rows(_read_text(path), path, ",", 8, False, "at least 8 comma-separated numbers")
    q_wxyz = data[:, 4:8]
    norms = np.linalg.norm(q_wxyz, axis=1)
    if np.any(np.abs(norms - 1.0) > QUAT_TOLERANCE):
        bad = int(np.argmax(np.abs(norms - 1.0) > QUAT_TOLERANCE))
        raise InputError(path, f"line {numbers[bad]}: quaternion norm {norms[bad]:.6f} is not 1")
    stamps = data[:, 0] / 1e9
    if strict:
        check_increasing(stamps, numbers, path)
    q_xyzw = quat_wxyz_to_xyzw(q_wxyz / norms[:, None])
    R, t = tum_to_w2c(data[:, 1:4], q_xyzw)
    return Trajectory(timestamps=stamps, R=R, t=t)


def detect_format(path: str | Path) -> str:
    """Guess the format of a trajectory file from its first data line."""
    path = Path(path)
    for line in _read_text(path).splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if "," in line and len(line.split(",")) >= 8:
            return "euroc"
        n = len(line.split())
        if n == 8:
            return "tum"
        if n == 12:
            return "kitti"
        raise InputError(path, f"unknown trajectory format ({n} values per line); known: {', '.join(FORMATS)}")
    raise InputError(path, "empty trajectory file (no poses)")


def read_trajectory(path: str | Path, fmt: str = "tum", *, min_poses: int = 2, strict: bool = True) -> Trajectory:
    """Read a trajectory file in ``fmt`` (``tum``, ``kitti``, ``euroc`` or ``auto``).

    ``strict=False`` accepts timestamps that repeat or go back (kept in file order, as evo reads them);
    :func:`associate` then matches them as evo does.
    """
    path = Path(path)
    if fmt == "auto":
        fmt = detect_format(path)
    if fmt == "tum":
        traj = parse_tum(_read_text(path), path, strict=strict)
    elif fmt == "kitti":
        traj = read_kitti(path)
    elif fmt == "euroc":
        traj = read_euroc(path, strict=strict)
    else:
        raise InputError(path, f"unknown trajectory format {fmt!r}; known: {', '.join(FORMATS)}, auto")
    if len(traj) < min_poses:
        raise InputError(path, f"only {len(traj)} pose(s); at least {min_poses} are needed")
    return traj


def _c2w_rows(trajectory: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    return invert(trajectory.R, trajectory.t)


def write_kitti(path: str | Path, trajectory: Trajectory) -> None:
    """Write a KITTI pose file (timestamps are dropped)."""
    R, C = _c2w_rows(trajectory)
    M = np.concatenate([R, C[:, :, None]], axis=2).reshape(-1, 12)
    atomic_write_text(Path(path), "".join(" ".join(repr(float(v)) for v in row) + "\n" for row in M))


def write_euroc(path: str | Path, trajectory: Trajectory) -> None:
    """Write EuRoC csv (timestamps rounded to integer nanoseconds)."""
    position, q_xyzw = w2c_to_tum(trajectory.R, trajectory.t)
    ns = np.round(trajectory.timestamps * 1e9).astype(np.int64)
    q = quat_xyzw_to_wxyz(q_xyzw)
    lines = [f"{int(t)}," + ",".join(repr(float(v)) for v in (*p, *qq)) + "\n" for t, p, qq in zip(ns, position, q)]
    header = "#timestamp [ns],p_RS_R_x [m],p_RS_R_y [m],p_RS_R_z [m],q_RS_w [],q_RS_x [],q_RS_y [],q_RS_z []\n"
    atomic_write_text(Path(path), header + "".join(lines))


def write_trajectory(path: str | Path, trajectory: Trajectory, fmt: str = "tum") -> None:
    """Write ``trajectory`` in ``fmt`` (``tum``, ``kitti`` or ``euroc``)."""
    writers = {"tum": write_tum, "kitti": write_kitti, "euroc": write_euroc}
    if fmt not in writers:
        raise InputError(path, f"unknown trajectory format {fmt!r}; known: {', '.join(FORMATS)}")
    writers[fmt](path, trajectory)


def _nearest_linear(short: np.ndarray, long: np.ndarray, max_diff: float) -> tuple[np.ndarray, np.ndarray]:
    """evo's linear matching for unsorted ``long`` stamps: the first nearest stamp, within ``max_diff``."""
    chunk = max(1, 4_000_000 // len(long))
    picked, keep = [], []
    for start in range(0, len(short), chunk):
        diffs = np.abs(long[None, :] - short[start:start + chunk, None])
        best = np.argmin(diffs, axis=1)
        picked.append(best)
        keep.append(diffs[np.arange(len(best)), best] <= max_diff)
    best, ok = np.concatenate(picked), np.concatenate(keep)
    return np.nonzero(ok)[0].astype(np.int64), best[ok].astype(np.int64)


def _nearest(short: np.ndarray, long: np.ndarray, max_diff: float) -> tuple[np.ndarray, np.ndarray]:
    """evo's ``matching_time_indices``: binary search for non-decreasing ``long`` stamps (vectorised; among
    repeated stamps the last one below or the first one above), else its linear search."""
    short = np.asarray(short, dtype=np.float64)
    long = np.asarray(long, dtype=np.float64)
    if len(short) == 0 or len(long) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    if np.any(np.diff(long) < 0):
        return _nearest_linear(short, long, max_diff)
    inside = (short >= long[0] - max_diff) & (short <= long[-1] + max_diff)
    idx = np.minimum(np.searchsorted(long, short, side="right"), len(long) - 1)
    diff_ub = long[idx] - short
    diff_lb = np.where(idx > 0, short - long[np.maximum(idx - 1, 0)], np.inf)
    pick_ub = (diff_ub <= max_diff) & (diff_ub < diff_lb)
    pick_lb = ~pick_ub & (diff_lb <= max_diff) & (diff_lb <= diff_ub)
    ok = inside & (pick_ub | pick_lb)
    best = np.where(pick_ub, idx, idx - 1)
    return np.nonzero(ok)[0].astype(np.int64), best[ok].astype(np.int64)


def associate(t_ref: np.ndarray, t_est: np.ndarray, max_diff: float = DEFAULT_MAX_DIFF
              ) -> tuple[np.ndarray, np.ndarray]:
    """Index arrays ``(i_ref, i_est)`` of matched stamps, by evo's rule (see module docstring)."""
    t_ref = np.asarray(t_ref, dtype=np.float64)
    t_est = np.asarray(t_est, dtype=np.float64)
    if len(t_est) > len(t_ref):
        return _nearest(t_ref, t_est, max_diff)
    i_est, i_ref = _nearest(t_est, t_ref, max_diff)
    return i_ref, i_est


def matched_pair(ref: Trajectory, est: Trajectory, *, ref_path: str | Path | None = None,
                 est_path: str | Path | None = None, fmt: str = "tum",
                 max_diff: float = DEFAULT_MAX_DIFF) -> tuple[Trajectory, Trajectory]:
    """The matched poses of two trajectories (by timestamp, or by index for KITTI)."""
    if fmt == "kitti":
        if len(ref) != len(est):
            raise InputError(est_path, f"{len(est)} poses but the reference {ref_path} has {len(ref)} "
                             "(KITTI files have no timestamps, so they must have the same length)")
        i_ref = i_est = np.arange(len(ref))
    else:
        i_ref, i_est = associate(ref.timestamps, est.timestamps, max_diff)
    if len(i_ref) == 0:
        raise InputError(est_path, f"no timestamp overlaps the reference {ref_path} within {max_diff} s")
    if len(i_ref) < 2:
        raise InputError(est_path, f"only {len(i_ref)} pose matches the reference {ref_path}; at least 2 are needed")
    return ref.subset(i_ref), est.subset(i_est)


def read_models(run_dir: str | Path, sequence=None) -> list:
    """The COLMAP models of a run folder as :class:`wildbench.core.colmap_model.ModelPoses`, in folder order.

    With a sequence, frames are matched by image name (images that are not
    frames are dropped); without one, the frame index of an image is its rank
    among all image names of the run, sorted.
    """
    from wildbench.core.colmap_model import ModelPoses, camera_to_intrinsics, model_poses, point_positions
    from wildbench.core.run import RunFolder

    folder = RunFolder(run_dir)
    recs = folder.reconstructions()
    if sequence is not None:
        return [dataclasses.replace(model_poses(rec, sequence), points=point_positions(rec)) for rec in recs]
    names = sorted({img.name for rec in recs for img in rec.images.values() if img.has_pose})
    rank = {name: k for k, name in enumerate(names)}
    out = []
    for rec in recs:
        rows = sorted(((rank[img.name], img) for img in rec.images.values() if img.has_pose), key=lambda r: r[0])
        poses = [img.cam_from_world() for _, img in rows]
        out.append(ModelPoses(
            frame_indices=np.array([r[0] for r in rows], dtype=np.int64),
            R=np.stack([p.rotation.matrix() for p in poses]) if poses else np.zeros((0, 3, 3)),
            t=np.stack([np.asarray(p.translation) for p in poses]) if poses else np.zeros((0, 3)),
            intrinsics=[camera_to_intrinsics(c) for c in rec.cameras.values()], n_points=int(rec.num_points3D()),
            points=point_positions(rec)))
    return out
