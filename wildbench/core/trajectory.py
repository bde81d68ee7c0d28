"""Timestamped world-to-camera trajectories and the TUM text format.

A TUM line is ``t tx ty tz qx qy qz qw`` with the camera-to-world pose, as
TUM RGB-D and evo use; in memory poses stay world-to-camera (see
:mod:`wildbench.core.geometry`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from wildbench.core.errors import InputError
from wildbench.core.geometry import as_batch, camera_centers, tum_to_w2c, w2c_to_tum


@dataclass(kw_only=True)
class Trajectory:
    """Poses ``x_cam = R x_world + t`` at ``timestamps`` (seconds)."""

    timestamps: np.ndarray
    R: np.ndarray
    t: np.ndarray
    #: Frame index in the sequence of each pose, when known (-1 otherwise).
    frame_indices: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        self.timestamps = np.asarray(self.timestamps, dtype=np.float64).reshape(-1)
        self.R, self.t = as_batch(self.R, self.t)
        if len(self.R) != len(self.timestamps):
            raise ValueError(f"{len(self.timestamps)} timestamps but {len(self.R)} poses")
        if self.frame_indices is None:
            self.frame_indices = np.full(len(self.timestamps), -1, dtype=np.int64)
        self.frame_indices = np.asarray(self.frame_indices, dtype=np.int64).reshape(-1)

    def __len__(self) -> int:
        return len(self.timestamps)

    @property
    def centers(self) -> np.ndarray:
        """Camera centres in world coordinates (N, 3)."""
        return camera_centers(self.R, self.t)

    def subset(self, mask_or_index: np.ndarray) -> "Trajectory":
        """The poses selected by a boolean mask or an index array."""
        return Trajectory(timestamps=self.timestamps[mask_or_index], R=self.R[mask_or_index],
                          t=self.t[mask_or_index], frame_indices=self.frame_indices[mask_or_index])

    def path_length(self) -> float:
        """Sum of distances between consecutive camera centres."""
        c = self.centers
        return float(np.linalg.norm(np.diff(c, axis=0), axis=1).sum()) if len(c) > 1 else 0.0


def parse_tum(text: str, source: str | Path = "<string>", *, strict: bool = True) -> Trajectory:
    """Parse TUM trajectory text (``#`` lines are comments); errors name ``source`` and the line of the file
    (1-based, comments and blank lines counted).  ``strict=False`` keeps repeated or decreasing timestamps
    in file order, as evo reads them (see :func:`count_not_increasing`)."""
    lines = text.splitlines()
    numbers = [n for n, line in enumerate(lines, start=1) if line.strip() and not line.lstrip().startswith("#")]
    if not numbers:
        raise InputError(source, "no poses in trajectory file")
    body = [lines[n - 1].replace(",", " ") for n in numbers]
    try:  # one C-level parse of every pose line; any irregularity is diagnosed line by line below
        data = np.loadtxt(body, dtype=np.float64, ndmin=2, comments=None)
        if data.shape != (len(body), 8):
            raise ValueError
    except ValueError:
        for number, line in zip(numbers, body):
            parts = line.split()
            if len(parts) != 8:
                raise InputError(source, f"line {number}: expected 8 numbers 't tx ty tz qx qy qz qw', "
                                         f"got {len(parts)}") from None
            try:
                [float(p) for p in parts]
            except ValueError:
                raise InputError(source, f"line {number}: not a number in {lines[number - 1].strip()!r}") from None
        data = np.array([[float(p) for p in line.split()] for line in body])  # numbers only Python reads
    if not np.all(np.isfinite(data)):
        bad = int(np.nonzero(~np.isfinite(data).all(axis=1))[0][0])
        raise InputError(source, f"line {numbers[bad]}: NaN or infinite value")
    norms = np.linalg.norm(data[:, 4:8], axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-3):
        bad = int(np.argmax(np.abs(norms - 1.0) > 1e-3))
        raise InputError(source, f"line {numbers[bad]}: quaternion norm {norms[bad]:.6f} is not 1 (t={data[bad, 0]})")
    if strict:
        check_increasing(data[:, 0], numbers, source)
    R, t = tum_to_w2c(data[:, 1:4], data[:, 4:8] / norms[:, None])
    return Trajectory(timestamps=data[:, 0], R=R, t=t)


def check_increasing(stamps: np.ndarray, numbers: list[int], source: str | Path) -> None:
    """InputError naming the first line (``numbers``: each row's line of the file) whose timestamp does not
    increase."""
    steps = np.diff(stamps)
    if np.any(steps <= 0):
        bad = int(np.argmax(steps <= 0)) + 1
        raise InputError(source, f"line {numbers[bad]}: timestamps are not strictly increasing "
                         f"(t={float(stamps[bad])!r} after t={float(stamps[bad - 1])!r} on line {numbers[bad - 1]})")


def count_not_increasing(stamps: np.ndarray) -> int:
    """How many poses have a timestamp not greater than the one before (repeated or out of order)."""
    return int(np.count_nonzero(np.diff(np.asarray(stamps, dtype=np.float64)) <= 0))


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM trajectory file."""
    path = Path(path)
    return parse_tum(read_text(path), path)


def read_text(path: Path) -> str:
    """A trajectory file's text; InputError naming it when it cannot be read or is not UTF-8 text."""
    try:
        return path.read_text()
    except OSError as exc:
        raise InputError(path, f"cannot read trajectory file ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise InputError(path, f"not a text file (byte {exc.start} is not UTF-8)") from None


def format_tum(trajectory: Trajectory) -> str:
    """TUM text of a trajectory (camera-to-world, full float precision)."""
    position, quat = w2c_to_tum(trajectory.R, trajectory.t)
    data = np.column_stack([trajectory.timestamps, position, quat])
    return "".join(" ".join(repr(float(v)) for v in row) + "\n" for row in data)


def write_tum(path: str | Path, trajectory: Trajectory, comments: list[str] | tuple[str, ...] = ()) -> None:
    """Write a TUM trajectory file (atomically); ``comments`` become ``#`` lines after the column header."""
    from wildbench.core.fsutil import atomic_write_text

    header = "".join(f"# {line}\n" for text in comments for line in str(text).splitlines())
    atomic_write_text(Path(path), "# t tx ty tz qx qy qz qw (camera-to-world)\n" + header + format_tum(trajectory))


def associate(t_ref: np.ndarray, t_est: np.ndarray, max_diff: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Match timestamps one-to-one by nearest neighbour within ``max_diff`` seconds.

    Returns index arrays ``(i_ref, i_est)`` sorted by reference time.  Each
    estimate's nearest reference is taken, and a reference claimed by several
    estimates keeps the closest one (evo's association rule).
    """
    t_ref = np.asarray(t_ref, dtype=np.float64)
    t_est = np.asarray(t_est, dtype=np.float64)
    if len(t_ref) == 0 or len(t_est) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    order = np.argsort(t_ref)
    sorted_ref = t_ref[order]
    pos = np.clip(np.searchsorted(sorted_ref, t_est), 1, len(sorted_ref) - 1) if len(sorted_ref) > 1 \
        else np.zeros(len(t_est), dtype=np.int64)
    if len(sorted_ref) > 1:
        left = pos - 1
        pos = np.where(np.abs(sorted_ref[left] - t_est) <= np.abs(sorted_ref[pos] - t_est), left, pos)
    diff = np.abs(sorted_ref[pos] - t_est)
    ok = diff <= max_diff
    i_est = np.nonzero(ok)[0]
    i_ref = order[pos[ok]]
    diff = diff[ok]
    # keep the closest estimate per reference
    by_ref = np.lexsort((diff, i_ref))
    i_ref, i_est = i_ref[by_ref], i_est[by_ref]
    first = np.ones(len(i_ref), dtype=bool)
    first[1:] = i_ref[1:] != i_ref[:-1]
    i_ref, i_est = i_ref[first], i_est[first]
    by_time = np.argsort(t_ref[i_ref], kind="stable")
    return i_ref[by_time], i_est[by_time]
