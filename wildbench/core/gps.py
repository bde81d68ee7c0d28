"""A sequence's per-frame GPS positions: ``gps.csv`` beside ``sequence.json``, described by ``extra.gps``.

``gps.csv`` has the header ``frame,timestamp,east,north,up,lat,lon,ele`` and one row per frame that has a
GPS position, in frame order (frames outside the track's time span, or inside a gap of it, have no row):

* ``frame``: the frame's index in the sequence; ``timestamp``: its timestamp (seconds, as in sequence.json)
* ``east``, ``north``, ``up``: metres in the local ENU frame whose origin is the track's first fix
  (``extra.gps.origin``)
* ``lat``, ``lon`` (degrees, WGS84), ``ele`` (metres, as the track gives it): the track at the frame's time

``extra.gps`` in ``sequence.json`` records the track file, the ENU origin, the time offset, the track's
stated accuracy (``accuracy_m``, null when not stated) and how frames were matched; see
:mod:`wildbench.data.ingest.gps`, which writes both.  Sequences without GPS have neither.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wildbench.core.errors import InputError
from wildbench.core.fsutil import atomic_write_text

GPS_FILE = "gps.csv"
COLUMNS = ("frame", "timestamp", "east", "north", "up", "lat", "lon", "ele")
_FORMATS = ("%d", "%.6f", "%.4f", "%.4f", "%.4f", "%.9f", "%.9f", "%.4f")


@dataclass(kw_only=True)
class FrameGps:
    """GPS positions of the frames that have one (all arrays in frame order, one entry per frame)."""

    frame_indices: np.ndarray  # (N,) int
    timestamps: np.ndarray  # (N,) the frames' timestamps, seconds
    enu: np.ndarray  # (N, 3) east, north, up, metres
    lat: np.ndarray  # (N,) degrees
    lon: np.ndarray  # (N,) degrees
    ele: np.ndarray  # (N,) metres
    #: The track's stated accuracy in metres (``extra.gps.accuracy_m``), None when not stated.
    accuracy_m: float | None = None

    def __post_init__(self) -> None:
        self.frame_indices = np.asarray(self.frame_indices, dtype=np.int64).reshape(-1)
        self.timestamps = np.asarray(self.timestamps, dtype=np.float64).reshape(-1)
        self.enu = np.asarray(self.enu, dtype=np.float64).reshape(-1, 3)
        for key in ("lat", "lon", "ele"):
            setattr(self, key, np.asarray(getattr(self, key), dtype=np.float64).reshape(-1))
        n = len(self.frame_indices)
        if any(len(a) != n for a in (self.timestamps, self.enu, self.lat, self.lon, self.ele)):
            raise ValueError("FrameGps arrays must have one entry per frame")

    def __len__(self) -> int:
        return len(self.frame_indices)

    def path_length(self) -> float:
        """Length of the ENU path through the frames' positions, in frame order (metres)."""
        return float(np.linalg.norm(np.diff(self.enu, axis=0), axis=1).sum()) if len(self) > 1 else 0.0


def format_frame_gps(gps: FrameGps) -> str:
    """The text of ``gps.csv``."""
    import io

    table = np.column_stack([gps.frame_indices, gps.timestamps, gps.enu, gps.lat, gps.lon, gps.ele])
    buffer = io.StringIO()
    np.savetxt(buffer, table, fmt=list(_FORMATS), delimiter=",", header=",".join(COLUMNS), comments="")
    return buffer.getvalue()


def write_frame_gps(path: str | Path, gps: FrameGps) -> None:
    atomic_write_text(Path(path), format_frame_gps(gps))


def read_frame_gps(path: str | Path, accuracy_m: float | None = None) -> FrameGps:
    """Read ``gps.csv``; every problem raises InputError naming the file and the line."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise InputError(path, "missing GPS file (sequence.json declares extra.gps)") from None
    except OSError as exc:
        raise InputError(path, f"cannot read GPS file ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise InputError(path, f"not a text file (byte {exc.start} is not UTF-8)") from None
    header = [c.strip() for c in lines[0].split(",")] if lines else []
    if header != list(COLUMNS):
        raise InputError(path, f"line 1: expected the header {','.join(COLUMNS)}")
    numbers = [n for n, line in enumerate(lines[1:], start=2) if line.strip()]
    rows = []
    for number in numbers:
        parts = lines[number - 1].split(",")
        if len(parts) != len(COLUMNS):
            raise InputError(path, f"line {number}: expected {len(COLUMNS)} values, got {len(parts)}")
        try:
            rows.append([float(p) for p in parts])
        except ValueError:
            raise InputError(path, f"line {number}: not a number in {lines[number - 1].strip()!r}") from None
    table = np.array(rows, dtype=np.float64).reshape(-1, len(COLUMNS))
    if not np.all(np.isfinite(table)):
        bad = int(np.nonzero(~np.isfinite(table).all(axis=1))[0][0])
        raise InputError(path, f"line {numbers[bad]}: NaN or infinite value")
    frames = table[:, 0]
    if np.any(frames != np.round(frames)) or np.any(frames < 0):
        bad = int(np.nonzero((frames != np.round(frames)) | (frames < 0))[0][0])
        raise InputError(path, f"line {numbers[bad]}: frame {frames[bad]:g} is not a frame index")
    if np.any(np.diff(frames) <= 0):
        bad = int(np.argmax(np.diff(frames) <= 0)) + 1
        raise InputError(path, f"line {numbers[bad]}: frame indices are not strictly increasing")
    return FrameGps(frame_indices=frames.astype(np.int64), timestamps=table[:, 1], enu=table[:, 2:5],
                    lat=table[:, 5], lon=table[:, 6], ele=table[:, 7], accuracy_m=accuracy_m)
