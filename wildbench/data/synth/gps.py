"""Synthetic GPS tracks of a ground-truth camera path, with seeded receiver noise.

The path's world frame is taken as local ENU metres (x east, y north, z up, as in the synthetic world and
the tiny room) placed at ``origin`` (WGS84 lat, lon, elevation).  Fixes are taken every ``1 / rate_hz``
seconds from the first frame's time to the last, the path interpolated linearly there, and noise with an
RMS 3D error of ``noise_m`` added (``noise_m / sqrt(3)`` per axis): independent per fix, or with
``correlation_s > 0`` a first-order Gauss-Markov process with that time constant, as a receiver's error
wanders.  The track's first fix is at frame 0's time, so it matches with the default ``--gps-offset 0``.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from pathlib import Path

import numpy as np

#: Where synthetic tracks are placed unless told otherwise (lat, lon degrees; elevation metres).
DEFAULT_ORIGIN = (46.2044, 6.1432, 375.0)
DEFAULT_START = datetime(2024, 5, 1, 10, 0, 0, tzinfo=timezone.utc)


@dataclass(kw_only=True, frozen=True)
class SyntheticTrack:
    """What was written: fix times (seconds after frame 0), true and noisy ENU positions, and lat/lon/ele."""

    path: Path
    times: np.ndarray  # (M,)
    true_enu: np.ndarray  # (M, 3) in the path's world frame
    enu: np.ndarray  # (M, 3) true_enu + noise
    lat: np.ndarray
    lon: np.ndarray
    ele: np.ndarray


def gps_noise(n: int, dt: float, noise_m: float, correlation_s: float, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) errors of fixes ``dt`` seconds apart, RMS norm ``noise_m``: white, or stationary Gauss-Markov with
    time constant ``correlation_s`` (each error the previous one decayed by ``exp(-dt / correlation_s)``)."""
    from scipy.signal import lfilter

    white = rng.normal(0.0, noise_m / np.sqrt(3.0), size=(n, 3))
    if correlation_s <= 0 or n < 2:
        return white
    phi = float(np.exp(-dt / correlation_s))
    gain = np.sqrt(1.0 - phi ** 2)  # keeps the variance stationary
    return lfilter([gain], [1.0, -phi], white, axis=0, zi=(1.0 - gain) * white[:1])[0]


def synthetic_gps_track(centres: np.ndarray, timestamps: np.ndarray, out: str | Path, *, noise_m: float = 3.0,
                        rate_hz: float = 1.0, seed: int = 0,
                        origin_latlon: tuple[float, float, float] = DEFAULT_ORIGIN,
                        correlation_s: float = 0.0, start: datetime = DEFAULT_START) -> SyntheticTrack:
    """Write a noisy GPS track of camera ``centres`` (N, 3) at frame ``timestamps`` (N,) to ``out``.

    ``out`` ends in ``.gpx`` (GPX 1.1, via gpxpy) or ``.csv`` (``time,lat,lon,ele``, ISO 8601 UTC times).
    """
    import pymap3d

    out = Path(out)
    kind = out.suffix.lower()
    if kind not in (".gpx", ".csv"):
        raise ValueError(f"{out}: a synthetic GPS track is written as .gpx or .csv")
    if not (rate_hz > 0 and noise_m >= 0):
        raise ValueError(f"rate_hz={rate_hz} must be positive and noise_m={noise_m} not negative")
    centres = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    stamps = np.asarray(timestamps, dtype=np.float64).reshape(-1)
    span = float(stamps[-1] - stamps[0])
    times = np.arange(int(np.floor(span * rate_hz + 1e-9)) + 1) / rate_hz
    true_enu = np.column_stack([np.interp(times + stamps[0], stamps, centres[:, k]) for k in range(3)])
    rng = np.random.default_rng([seed, 47])
    enu = true_enu + gps_noise(len(times), 1.0 / rate_hz, noise_m, correlation_s, rng)
    lat, lon, ele = (np.asarray(a, dtype=np.float64).reshape(-1)
                     for a in pymap3d.enu2geodetic(enu[:, 0], enu[:, 1], enu[:, 2], *origin_latlon))
    moments = [start + timedelta(seconds=float(t)) for t in times]
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(_gpx(moments, lat, lon, ele) if kind == ".gpx" else _csv(moments, lat, lon, ele))
    return SyntheticTrack(path=out, times=times, true_enu=true_enu, enu=enu, lat=lat, lon=lon, ele=ele)


def _gpx(moments: list[datetime], lat: np.ndarray, lon: np.ndarray, ele: np.ndarray) -> str:
    import gpxpy.gpx

    gpx = gpxpy.gpx.GPX()
    gpx.creator = "wildbench.synth.gps"
    track = gpxpy.gpx.GPXTrack(name="synthetic")
    segment = gpxpy.gpx.GPXTrackSegment()
    segment.points = [gpxpy.gpx.GPXTrackPoint(float(a), float(o), elevation=round(float(e), 4), time=m)
                      for m, a, o, e in zip(moments, lat.round(9), lon.round(9), ele)]
    track.segments.append(segment)
    gpx.tracks.append(track)
    return gpx.to_xml(version="1.1")


def _csv(moments: list[datetime], lat: np.ndarray, lon: np.ndarray, ele: np.ndarray) -> str:
    rows = [f"{m.isoformat().replace('+00:00', 'Z')},{a:.9f},{o:.9f},{e:.4f}"
            for m, a, o, e in zip(moments, lat, lon, ele)]
    return "\n".join(["time,lat,lon,ele", *rows]) + "\n"
