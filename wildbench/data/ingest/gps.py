"""GPS tracks (GPX or CSV) to per-frame positions in a local ENU frame, stored with a sequence.

A track is a list of fixes (time, lat, lon and optionally elevation, WGS84).  :func:`read_track` reads one:

* GPX (``.gpx``): the ``<trkpt>`` points of every track and segment in file order (``<rtept>`` route points
  when there is no track), each with a ``<time>``; ``<ele>`` is optional.
* CSV (``.csv``): a header row, then one fix per row; comma-, semicolon- or tab-separated; blank lines and
  lines starting with ``#`` are skipped.  Columns, named in any case (others are ignored):
  time: ``time``, ``timestamp``, ``datetime``, ``t``, as ISO 8601 (``2024-05-01T10:00:00.5Z``; without a
  zone, UTC) or as seconds (any origin, e.g. Unix time); latitude: ``lat``, ``latitude``; longitude:
  ``lon``, ``lng``, ``long``, ``longitude``; optional elevation in metres: ``ele``, ``elevation``, ``alt``,
  ``altitude``.

Fixes must be at least 2 and in strictly increasing time.  Missing elevations are interpolated in time
from the fixes that have one; a track with none is taken as flat (elevation 0), so a climb counts as error.

Positions go to the local ENU frame (east, north, up; metres) tangent to the WGS84 ellipsoid at the first
fix (``pymap3d.geodetic2enu``; a GPX ``<ele>`` is usually above sea level, not the ellipsoid, which over a
track's extent shifts ``up`` by a near-constant only).  Frames are matched by time: frame ``i`` is at
``offset + (timestamp_i - timestamp_0)`` seconds after the track's first fix (``offset``: the track time of
frame 0, default 0: the first fix is frame 0's time) and gets the track linearly interpolated there.  Frames
before the first fix, after the last, or between two fixes more than ``max_gap_s`` apart get no GPS.
"""

from __future__ import annotations

import csv
import json
import re
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from wildbench.core.errors import InputError
from wildbench.core.fsutil import atomic_write_json
from wildbench.core.gps import GPS_FILE, FrameGps, write_frame_gps

#: The copy of the track file kept in the sequence folder, plus its suffix (``gps_track.gpx``).
TRACK_COPY = "gps_track"
#: Frames between two fixes further apart than this (seconds) get no GPS (the receiver lost its signal).
DEFAULT_MAX_GAP_S = 10.0
TIME_COLUMNS = ("time", "timestamp", "datetime", "t")
LAT_COLUMNS = ("lat", "latitude")
LON_COLUMNS = ("lon", "lng", "long", "longitude")
ELE_COLUMNS = ("ele", "elevation", "alt", "altitude")
FORMATS = ("gpx", "csv")
_EPS_S = 1e-6


@dataclass(kw_only=True, frozen=True)
class GpsTrack:
    """The fixes of one track file, in time order."""

    path: Path
    format: str  # gpx or csv
    times: np.ndarray  # (N,) seconds since the first fix
    lat: np.ndarray  # (N,) degrees
    lon: np.ndarray  # (N,) degrees
    ele: np.ndarray  # (N,) metres (interpolated where missing, 0 without any)
    #: How many fixes gave an elevation (0: none, N: all).
    n_elevation: int
    #: The first fix's time as the file writes it.
    start: str

    def __len__(self) -> int:
        return len(self.times)

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def enu(self) -> np.ndarray:
        """(N, 3) fixes in the ENU frame at the first fix."""
        return to_enu(self.lat, self.lon, self.ele, (self.lat[0], self.lon[0], self.ele[0]))


def to_enu(lat: np.ndarray, lon: np.ndarray, ele: np.ndarray, origin: tuple[float, float, float]) -> np.ndarray:
    """WGS84 ``lat``, ``lon`` (degrees), ``ele`` (metres) to (N, 3) east, north, up metres at ``origin``."""
    import pymap3d

    e, n, u = pymap3d.geodetic2enu(np.asarray(lat, dtype=np.float64), np.asarray(lon, dtype=np.float64),
                                   np.asarray(ele, dtype=np.float64), *(float(v) for v in origin))
    return np.column_stack([e, n, u]).reshape(-1, 3)


# -- reading ----------------------------------------------------------------------------
def read_track(path: str | Path) -> GpsTrack:
    """Read a ``.gpx`` or ``.csv`` track; every problem raises InputError naming the file (and line)."""
    path = Path(path)
    kind = path.suffix.lower().lstrip(".")
    if kind not in FORMATS:
        raise InputError(path, f"unknown GPS track format {path.suffix or '(no extension)'!r} "
                               "(expected .gpx or .csv)")
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise InputError(path, "no such GPS track file") from None
    except IsADirectoryError:
        raise InputError(path, "is a folder, not a GPS track file") from None
    except OSError as exc:
        raise InputError(path, f"cannot read GPS track ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise InputError(path, f"not a text file (byte {exc.start} is not UTF-8)") from None
    return _read_gpx(path, text) if kind == "gpx" else _read_csv(path, text)


def _read_gpx(path: Path, text: str) -> GpsTrack:
    import xml.etree.ElementTree as ET

    import gpxpy
    import gpxpy.gpx

    try:  # well-formedness first: ElementTree names the line of the raw text
        ET.fromstring(text)
    except ET.ParseError as exc:
        line, column = exc.position
        reason = re.sub(r":\s*line \d+, column \d+$", "", str(exc))
        raise InputError(path, f"line {line}: not valid XML ({reason}, column {column + 1})") from None
    try:
        gpx = gpxpy.parse(text)
    except gpxpy.gpx.GPXException as exc:
        raise InputError(path, _gpx_value_error(text, str(exc))) from None
    points = [p for track in gpx.tracks for segment in track.segments for p in segment.points]
    tag = "trkpt"
    if not points:
        points, tag = [p for route in gpx.routes for p in route.points], "rtept"
    lines = _tag_lines(text, tag)
    if len(lines) != len(points):
        lines = [None] * len(points)
    if not points:
        raise InputError(path, "no track points (<trkpt>) or route points (<rtept>) in the GPX file")
    for point, line in zip(points, lines):
        if point.time is None:
            raise InputError(path, f"{_at(line)}<{tag}> without a valid <time> (ISO 8601, e.g. 2024-05-01T10:00:00Z)")
    times = np.array([_seconds(p.time) for p in points])
    return _track(path, "gpx", times, [p.time.isoformat() for p in points],
                  np.array([p.latitude for p in points], dtype=np.float64),
                  np.array([p.longitude for p in points], dtype=np.float64),
                  np.array([np.nan if p.elevation is None else p.elevation for p in points], dtype=np.float64),
                  lines)


def _read_csv(path: Path, text: str) -> GpsTrack:
    rows = [(n, line) for n, line in enumerate(text.splitlines(), start=1)
            if line.strip() and not line.lstrip().startswith("#")]
    if not rows:
        raise InputError(path, "empty GPS track (expected a header row with time, lat, lon)")
    header_line, header_text = rows[0]
    delimiter = max(",;\t", key=header_text.count)
    parsed = list(csv.reader([line for _, line in rows], delimiter=delimiter))
    header = [name.strip().lower() for name in parsed[0]]

    def column(names: tuple[str, ...], what: str, required: bool = True) -> int | None:
        found = [i for i, name in enumerate(header) if name in names]
        if not found and required:
            raise InputError(path, f"line {header_line}: no {what} column in the header {header_text.strip()!r} "
                                   f"(accepted names: {', '.join(names)})")
        return found[0] if found else None

    i_time, i_lat, i_lon = column(TIME_COLUMNS, "time"), column(LAT_COLUMNS, "latitude"), \
        column(LON_COLUMNS, "longitude")
    i_ele = column(ELE_COLUMNS, "elevation", required=False)
    body, lines = parsed[1:], [n for n, _ in rows[1:]]
    if not body:
        raise InputError(path, "no fixes after the header (a track needs at least 2)")
    numeric = _is_number(body[0][i_time]) if len(body[0]) > i_time else True
    times, stamps, lat, lon, ele = [], [], [], [], []
    for line, values in zip(lines, body):
        if len(values) != len(header):
            raise InputError(path, f"line {line}: expected {len(header)} values as in the header, got {len(values)}")
        stamp = values[i_time].strip()
        times.append(_csv_time(path, line, stamp, numeric))
        stamps.append(stamp)
        lat.append(_csv_number(path, line, "lat", values[i_lat]))
        lon.append(_csv_number(path, line, "lon", values[i_lon]))
        cell = values[i_ele].strip() if i_ele is not None else ""
        ele.append(np.nan if cell == "" else _csv_number(path, line, header[i_ele], cell))
    return _track(path, "csv", np.array(times), stamps, np.array(lat), np.array(lon), np.array(ele), lines)


def _track(path: Path, kind: str, times: np.ndarray, stamps: list[str], lat: np.ndarray, lon: np.ndarray,
           ele: np.ndarray, lines: list[int | None]) -> GpsTrack:
    """Check the fixes (count, ranges, time order) and fill missing elevations."""
    if len(times) < 2:
        raise InputError(path, f"{len(times)} fix{'' if len(times) == 1 else 'es'}; a GPS track needs at least 2")
    for name, values, limit in (("latitude", lat, 90.0), ("longitude", lon, 180.0)):
        bad = ~np.isfinite(values) | (np.abs(values) > limit)
        if bad.any():
            k = int(np.argmax(bad))
            raise InputError(path, f"{_at(lines[k])}{name} {float(values[k])!r} is not within -{limit:g}..{limit:g} degrees")
    if np.any(np.isinf(ele)):
        k = int(np.argmax(np.isinf(ele)))
        raise InputError(path, f"{_at(lines[k])}elevation {float(ele[k])!r} is not finite")
    steps = np.diff(times)
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0)) + 1
        before = "" if lines[k - 1] is None else f" on line {lines[k - 1]}"
        raise InputError(path, f"{_at(lines[k])}time {stamps[k]} is not after {stamps[k - 1]}{before}: "
                               "fixes must be in strictly increasing time")
    have = np.isfinite(ele)
    n_ele = int(have.sum())
    if n_ele == 0:
        ele = np.zeros_like(ele)
    elif n_ele < len(ele):
        ele = np.interp(times, times[have], ele[have])
    return GpsTrack(path=path, format=kind, times=times - times[0], lat=lat, lon=lon, ele=ele, n_elevation=n_ele,
                    start=stamps[0])


def _seconds(moment: datetime) -> float:
    """A datetime as seconds since the Unix epoch (naive: UTC)."""
    return (moment if moment.tzinfo is not None else moment.replace(tzinfo=timezone.utc)).timestamp()


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _csv_time(path: Path, line: int, text: str, numeric: bool) -> float:
    if numeric:
        try:
            value = float(text)
        except ValueError:
            raise InputError(path, f"line {line}: time {text!r} is not a number of seconds "
                                   "(the first fix gives its time in seconds)") from None
        if not np.isfinite(value):
            raise InputError(path, f"line {line}: time {text!r} is not finite")
        return value
    try:
        return _seconds(datetime.fromisoformat(text))
    except ValueError:
        raise InputError(path, f"line {line}: time {text!r} is not an ISO 8601 time "
                               "(e.g. 2024-05-01T10:00:00Z) nor seconds") from None


def _csv_number(path: Path, line: int, name: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(path, f"line {line}: {name} {text.strip()!r} is not a number") from None
    if not np.isfinite(value):
        raise InputError(path, f"line {line}: {name} {text.strip()!r} is not a finite number")
    return value


def _at(line: int | None) -> str:
    return "" if line is None else f"line {line}: "


def _tag_lines(text: str, tag: str) -> list[int]:
    """The line of each ``<tag`` element start (any namespace prefix), in document order."""
    starts = [m.start() for m in re.finditer(rf"<(?:[\w.-]+:)?{tag}[\s/>]", text)]
    newlines = np.array([m.start() for m in re.finditer("\n", text)], dtype=np.int64)
    return (np.searchsorted(newlines, np.array(starts, dtype=np.int64)) + 1).tolist()


def _gpx_value_error(text: str, message: str) -> str:
    """gpxpy's complaint about a value, as ``line N: <ele> 'high' is not a number`` where the value is found
    (or ``line N: <trkpt> without its lat attribute``)."""
    missing = re.search(r"(latitude|longitude) is mandatory", message)
    if missing:
        attribute = "lat" if missing.group(1) == "latitude" else "lon"
        for tag in re.finditer(r"<(?:[\w.-]+:)?(trkpt|rtept|wpt)\b[^>]*>", text):
            if not re.search(rf"\s{attribute}\s*=", tag.group(0)):
                line = text.count(chr(10), 0, tag.start()) + 1
                return f"line {line}: <{tag.group(1)}> without its {attribute} attribute"
    m = re.search(r"Invalid value for <([^>]*)>\.\.\. (.*) \(", message)
    if not m:
        return f"not a valid GPX file ({message})"
    tag, value = m.group(1), m.group(2)
    hit = re.search(rf"""(=\s*["']\s*{re.escape(value)}\s*["'])|(>\s*{re.escape(value)}\s*<)""", text)
    where = "" if hit is None else f"line {text.count(chr(10), 0, hit.start()) + 1}: "
    what = "lat/lon" if tag == "None" else f"<{tag}>"
    return f"{where}{what} {value!r} is not a number"


# -- matching frames ---------------------------------------------------------------------
def frame_gps(track: GpsTrack, frame_timestamps: np.ndarray, *, offset_s: float = 0.0,
              max_gap_s: float = DEFAULT_MAX_GAP_S, accuracy_m: float | None = None) -> FrameGps:
    """The track at the frames' times (see the module docstring); frames without GPS are left out."""
    stamps = np.asarray(frame_timestamps, dtype=np.float64)
    tau = stamps - stamps[0] + offset_s  # seconds after the track's first fix
    t = track.times
    j = np.clip(np.searchsorted(t, tau, side="right") - 1, 0, len(t) - 2)
    w = (tau - t[j]) / (t[j + 1] - t[j])
    inside = (tau >= t[0] - _EPS_S) & (tau <= t[-1] + _EPS_S)
    at_fix = (np.abs(tau - t[j]) <= _EPS_S) | (np.abs(tau - t[j + 1]) <= _EPS_S)
    keep = inside & ((t[j + 1] - t[j] <= max_gap_s) | at_fix)
    j, w = j[keep], np.clip(w[keep], 0.0, 1.0)[:, None]
    enu = track.enu()
    values = np.column_stack([track.lat, track.lon, track.ele])
    lat, lon, ele = ((1.0 - w) * values[j] + w * values[j + 1]).T
    return FrameGps(frame_indices=np.nonzero(keep)[0], timestamps=stamps[keep],
                    enu=(1.0 - w) * enu[j] + w * enu[j + 1], lat=lat, lon=lon, ele=ele, accuracy_m=accuracy_m)


def gps_metadata(track: GpsTrack, gps: FrameGps, *, offset_s: float, max_gap_s: float,
                 accuracy_m: float | None, source: str | None = None) -> dict[str, Any]:
    """``extra.gps`` of ``sequence.json`` (see :mod:`wildbench.core.gps`); ``source``: the track as given."""
    n = len(track)
    return {
        "file": GPS_FILE, "source": source or str(track.path), "track": f"{TRACK_COPY}.{track.format}",
        "format": track.format, "fixes": n,
        "track_start": track.start, "track_duration_s": round(track.duration, 6),
        "origin": {"lat": float(track.lat[0]), "lon": float(track.lon[0]), "ele": float(track.ele[0])},
        "frame": "ENU (east, north, up; metres) tangent to WGS84 at origin",
        "offset_s": float(offset_s),
        "offset": "track time of frame 0, in seconds after the track's first fix",
        "max_gap_s": float(max_gap_s), "accuracy_m": accuracy_m,
        "elevation": "all fixes" if track.n_elevation == n else
                     "none (taken as 0)" if track.n_elevation == 0 else
                     f"{n - track.n_elevation} of {n} fixes interpolated",
        "frames": len(gps),
    }


def check_gps_options(offset_s: float, accuracy_m: float | None, max_gap_s: float) -> None:
    """InputError for a non-finite offset, or a non-positive accuracy or gap."""
    if not np.isfinite(offset_s):
        raise InputError(None, f"--gps-offset must be a finite number of seconds, got {offset_s}")
    if accuracy_m is not None and not (np.isfinite(accuracy_m) and accuracy_m > 0):
        raise InputError(None, f"--gps-accuracy must be a positive number of metres, got {accuracy_m}")
    if not (max_gap_s > 0):
        raise InputError(None, f"--gps-max-gap must be a positive number of seconds, got {max_gap_s}")


def attach_gps(sequence_root: str | Path, track: GpsTrack | str | Path, *, offset_s: float = 0.0,
               accuracy_m: float | None = None, max_gap_s: float = DEFAULT_MAX_GAP_S,
               source: str | None = None) -> FrameGps:
    """Write ``gps.csv`` and a copy of the track file (``gps_track.gpx|csv``) into the sequence folder and
    record the track in its ``sequence.json`` (``extra.gps``; ``source``: where the track came from, when
    not the file read, e.g. the URL it was downloaded from).

    InputError (and nothing written) when no frame falls within the track's time span.
    """
    import shutil

    from wildbench.core.sequence import Sequence

    check_gps_options(offset_s, accuracy_m, max_gap_s)
    root = Path(sequence_root)
    track = track if isinstance(track, GpsTrack) else read_track(track)
    seq = Sequence.load(root, check="none")
    gps = frame_gps(track, seq.timestamps, offset_s=offset_s, max_gap_s=max_gap_s, accuracy_m=accuracy_m)
    if not len(gps):
        span = seq.timestamps[-1] - seq.timestamps[0]
        raise InputError(track.path, f"no frame of {root} falls within the track: its frames are at "
                                     f"{offset_s:g}..{offset_s + span:g} s after the track's first fix "
                                     f"(--gps-offset {offset_s:g}), its fixes at 0..{track.duration:g} s")
    copy = root / f"{TRACK_COPY}.{track.format}"
    if not (copy.exists() and copy.samefile(track.path)):
        stage = copy.with_name(f".{copy.name}.tmp")
        shutil.copyfile(track.path, stage)
        stage.replace(copy)
    for other in FORMATS:
        if other != track.format:
            (root / f"{TRACK_COPY}.{other}").unlink(missing_ok=True)
    write_frame_gps(root / GPS_FILE, gps)
    info_path = root / "sequence.json"
    data = json.loads(info_path.read_text())
    old = data.get("extra", {}).get("gps")
    if source is None:
        source = old.get("source") if isinstance(old, dict) and copy.samefile(track.path) else None
    data.setdefault("extra", {})["gps"] = gps_metadata(track, gps, offset_s=offset_s, max_gap_s=max_gap_s,
                                                       accuracy_m=accuracy_m, source=source)
    atomic_write_json(info_path, data)
    return gps
