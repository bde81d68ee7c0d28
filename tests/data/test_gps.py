"""GPS tracks: GPX/CSV parsing, WGS84 -> ENU, frame matching, bad tracks, and the gps_ate_m metric."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from tests.conftest import run_cli
from wildbench.core.errors import InputError
from wildbench.core.geometry import camera_centers, look_at_w2c
from wildbench.core.sequence import Sequence
from wildbench.data.ingest.gps import frame_gps, read_track, to_enu

WGS84_A, WGS84_F = 6378137.0, 1 / 298.257223563


def _gpx(points: list[str]) -> str:
    """A GPX 1.1 file around ``points`` (``<trkpt>`` lines); the first point is on line 5."""
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            '<gpx version="1.1" creator="test" xmlns="http://www.topografix.com/GPX/1/1">\n'
            "<trk><name>walk</name>\n<trkseg>\n" + "\n".join(points) + "\n</trkseg>\n</trk>\n</gpx>\n")


def _pt(lat: float | str, lon: float | str, time: str | None, ele: float | str | None = None) -> str:
    inner = ("" if ele is None else f"<ele>{ele}</ele>") + ("" if time is None else f"<time>{time}</time>")
    return f'<trkpt lat="{lat}" lon="{lon}">{inner}</trkpt>'


GOOD_POINTS = [_pt(46.0, 7.0, "2024-05-01T10:00:00Z", 400.0), _pt(46.00001, 7.0, "2024-05-01T10:00:01.5Z", 401.0),
               _pt(46.00002, 7.0, "2024-05-01T10:00:03Z", 402.0)]


# -- parsing --------------------------------------------------------------------------------
def test_gpx_track_is_read_in_order_with_times_from_the_first_fix(tmp_path):
    path = tmp_path / "walk.gpx"
    text = _gpx(GOOD_POINTS[:2]).replace("</trkseg>\n", "</trkseg>\n<trkseg>\n" + GOOD_POINTS[2] + "\n</trkseg>\n")
    path.write_text(text)
    track = read_track(path)
    assert track.format == "gpx" and len(track) == 3 and track.n_elevation == 3
    np.testing.assert_allclose(track.times, [0.0, 1.5, 3.0])
    np.testing.assert_allclose(track.lat, [46.0, 46.00001, 46.00002])
    np.testing.assert_allclose(track.ele, [400.0, 401.0, 402.0])
    assert track.start.startswith("2024-05-01T10:00:00")


def test_csv_track_accepts_column_aliases_delimiters_and_seconds(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("# exported by a phone\nTimestamp; Latitude; Longitude; Alt; speed\n"
                    "1714557600.0;46.0;7.0;400;1\n1714557601.0;46.00001;7.00001;;1\n\n"
                    "1714557602.0;46.00002;7.00002;402;1\n")
    track = read_track(path)
    assert track.format == "csv" and track.n_elevation == 2
    np.testing.assert_allclose(track.times, [0.0, 1.0, 2.0])
    np.testing.assert_allclose(track.ele, [400.0, 401.0, 402.0])  # the missing one interpolated in time
    np.testing.assert_allclose(track.lon, [7.0, 7.00001, 7.00002])


def test_csv_track_with_iso_times_and_no_elevation_is_flat(tmp_path):
    path = tmp_path / "log.csv"
    path.write_text("time,lat,lon\n2024-05-01 10:00:00,46.0,7.0\n2024-05-01T10:00:00.250+00:00,46.0,7.00001\n"
                    "2024-05-01T12:00:01+02:00,46.0,7.00002\n")
    track = read_track(path)
    np.testing.assert_allclose(track.times, [0.0, 0.25, 1.0])  # naive = UTC; +02:00 converted
    assert track.n_elevation == 0 and np.all(track.ele == 0.0)


def test_enu_matches_the_ellipsoid_radii_of_curvature():
    lat0, lon0, h0, d = 46.0, 7.0, 100.0, 1e-3
    e2 = WGS84_F * (2 - WGS84_F)
    phi = np.deg2rad(lat0 + d / 2)  # the meridian arc over the step, at its middle latitude
    meridian = WGS84_A * (1 - e2) / (1 - e2 * np.sin(phi) ** 2) ** 1.5 + h0  # radii at the height h0
    normal = WGS84_A / np.sqrt(1 - e2 * np.sin(np.deg2rad(lat0)) ** 2) + h0
    enu = to_enu(np.array([lat0, lat0 + d, lat0, lat0]), np.array([lon0, lon0, lon0 + d, lon0]),
                 np.array([h0, h0, h0, h0 + 10.0]), (lat0, lon0, h0))
    np.testing.assert_allclose(enu[0], 0.0, atol=1e-9)
    assert enu[1, 1] == pytest.approx(meridian * np.deg2rad(d), abs=1e-4)  # 111.15 m north
    assert enu[1, 0] == pytest.approx(0.0, abs=1e-6)
    assert enu[2, 0] == pytest.approx(normal * np.cos(np.deg2rad(lat0)) * np.deg2rad(d), abs=1e-4)  # 77.46 m east
    assert enu[2, 2] == pytest.approx(-enu[2, 0] ** 2 / (2 * normal), abs=1e-4)  # the tangent plane leaves the ground
    np.testing.assert_allclose(enu[3], [0.0, 0.0, 10.0], atol=1e-6)


def _line_track(tmp_path, times: list[float], speed: float = 2.0):
    """A CSV track going north at ``speed`` m/s with fixes at ``times`` (seconds)."""
    lat = 46.0 + speed * np.asarray(times) / 111_150.0
    path = tmp_path / "line.csv"
    path.write_text("t,lat,lon,ele\n" + "".join(f"{t},{a:.9f},7.0,400\n" for t, a in zip(times, lat)))
    return read_track(path)


def test_frames_are_matched_by_time_with_an_offset(tmp_path):
    track = _line_track(tmp_path, [0, 1, 2, 3, 4, 5, 8, 9, 10])  # no fix between 5 and 8 s
    north = track.enu()[:, 1]
    stamps = 100.0 + 0.5 * np.arange(30)  # video time of the frames; frame 0 is at track time 3 s
    gps = frame_gps(track, stamps, offset_s=3.0, max_gap_s=2.0)
    tau = 3.0 + 0.5 * np.arange(30)
    expected = np.nonzero((tau <= 10.0) & ~((tau > 5.0) & (tau < 8.0)))[0]
    assert gps.frame_indices.tolist() == expected.tolist()  # frames 0-4, 10-14: before 5 s and from 8 s on
    np.testing.assert_allclose(gps.timestamps, stamps[expected])
    np.testing.assert_allclose(gps.enu[:, 1], np.interp(tau[expected], track.times, north), atol=1e-9)
    wide = frame_gps(track, stamps, offset_s=3.0, max_gap_s=10.0)  # the gap is bridged
    assert len(wide) == int(np.sum(tau <= 10.0))
    late = frame_gps(track, stamps, offset_s=-2.0)  # the video started 2 s before the track
    assert late.frame_indices[0] == 4 and late.enu[0] == pytest.approx(track.enu()[0])


# -- the command line -------------------------------------------------------------------------
def _image_folder(folder, n: int = 8):
    import cv2

    folder.mkdir()
    rng = np.random.default_rng(0)
    for i in range(n):
        cv2.imwrite(str(folder / f"{i:03d}.png"), rng.integers(0, 255, (24, 32, 3), dtype=np.uint8))
    return folder


def test_ingest_with_gps_writes_gps_csv_and_metadata(tmp_path):
    track = tmp_path / "walk.gpx"
    track.write_text(_gpx([_pt(46.0 + k * 1e-5, 7.0, f"2024-05-01T10:00:0{k}Z", 400 + k) for k in range(6)]))
    out = tmp_path / "seq"
    proc = run_cli("datasets", "ingest", str(_image_folder(tmp_path / "imgs")), "--fps", "2", "--out", str(out),
                   "--gps", str(track), "--gps-offset", "2", "--gps-accuracy", "4.5")
    assert proc.returncode == 0, proc.stderr
    assert "GPS for 7 frames" in proc.stdout
    seq = Sequence.load(out)
    gps = seq.gps()
    assert gps.frame_indices.tolist() == list(range(7))  # frame 7 is at track time 5.5 s, after the last fix
    assert gps.accuracy_m == 4.5
    np.testing.assert_allclose(gps.lat, 46.0 + (2.0 + 0.5 * np.arange(7)) * 1e-5, atol=1e-12)
    np.testing.assert_allclose(gps.ele, 402.0 + 0.5 * np.arange(7), atol=1e-9)
    np.testing.assert_allclose(gps.enu, to_enu(gps.lat, gps.lon, gps.ele, (46.0, 7.0, 400.0)), atol=1e-3)
    meta = json.loads((out / "sequence.json").read_text())["extra"]["gps"]
    assert meta["origin"] == {"lat": 46.0, "lon": 7.0, "ele": 400.0} and meta["offset_s"] == 2.0
    assert meta["accuracy_m"] == 4.5 and meta["format"] == "gpx" and meta["frames"] == 7 and meta["fixes"] == 6
    assert (out / "gps_track.gpx").read_text() == track.read_text()
    header = (out / "gps.csv").read_text().splitlines()[0]
    assert header == "frame,timestamp,east,north,up,lat,lon,ele"
    again = run_cli("datasets", "ingest", str(tmp_path / "imgs"), "--fps", "2", "--out", str(out),
                    "--gps", str(track), "--gps-offset", "2", "--gps-accuracy", "4.5")
    assert again.returncode == 0 and (out / "gps.csv").read_text().count("\n") == 8  # the same, not doubled


def test_sequences_without_gps_load_and_score_as_before(tiny_sequence_dir):
    from metrics.evaluate import evaluate_models
    from wildbench.core.colmap_model import ModelPoses

    seq = Sequence.load(tiny_sequence_dir)
    assert not seq.has_gps and seq.gps() is None
    assert not (tiny_sequence_dir / "gps.csv").exists()
    gt = seq.groundtruth()
    model = ModelPoses(frame_indices=gt.frame_indices, R=gt.R, t=gt.t, intrinsics=[], n_points=0)
    flat = evaluate_models([model], n_frames=len(seq), gt=gt).to_flat()
    assert {k: flat[k] for k in ("gps_ate_m", "gps_ate_pct", "gps_frames", "gps_accuracy_m")} == \
        dict.fromkeys(("gps_ate_m", "gps_ate_pct", "gps_frames", "gps_accuracy_m"))


def _csv_rows(*rows: str) -> str:
    return "time,lat,lon,ele\n" + "".join(f"{r}\n" for r in rows)


# (file name, content, text the one error line must hold besides the file name)
BAD_TRACKS = [
    ("xml.gpx", _gpx(GOOD_POINTS).replace("</trkpt>\n<trkpt", "</trkpt>\n<trkpt<", 1), "line 6: not valid XML"),
    ("truncated.gpx", _gpx(GOOD_POINTS)[:200], "not valid XML"),
    ("binary.gpx", b"\x89PNG\r\n\x1a\n\xff\xfe", "not a text file"),
    ("lat.gpx", _gpx([GOOD_POINTS[0], _pt("north", 7.0, "2024-05-01T10:00:01Z"), GOOD_POINTS[2]]),
     "line 6: lat/lon 'north' is not a number"),
    ("ele.gpx", _gpx([GOOD_POINTS[0], GOOD_POINTS[1], _pt(46.0, 7.0, "2024-05-01T10:00:05Z", "high")]),
     "line 7: <ele> 'high' is not a number"),
    ("nolon.gpx", _gpx([GOOD_POINTS[0], GOOD_POINTS[1].replace(' lon="7.0"', ""), GOOD_POINTS[2]]),
     "line 6: <trkpt> without its lon attribute"),
    ("range.gpx", _gpx([GOOD_POINTS[0], _pt(96.0, 7.0, "2024-05-01T10:00:01Z"), GOOD_POINTS[2]]),
     "line 6: latitude 96.0 is not within -90..90"),
    ("notime.gpx", _gpx([GOOD_POINTS[0], _pt(46.0, 7.0, None), GOOD_POINTS[2]]), "line 6: <trkpt> without a valid"),
    ("badtime.gpx", _gpx([GOOD_POINTS[0], GOOD_POINTS[1], _pt(46.0, 7.0, "yesterday")]),
     "line 7: <trkpt> without a valid"),
    ("order.gpx", _gpx([GOOD_POINTS[0], GOOD_POINTS[2], GOOD_POINTS[1]]),
     "line 7: time 2024-05-01T10:00:01.500000+00:00 is not after 2024-05-01T10:00:03+00:00 on line 6"),
    ("one.gpx", _gpx(GOOD_POINTS[:1]), "1 fix; a GPS track needs at least 2"),
    ("empty.gpx", _gpx([]), "no track points"),
    ("nolat.csv", "time,latitude_deg,lon\n0,46,7\n1,46,7\n", "line 1: no latitude column"),
    ("notime.csv", "when,lat,lon\n0,46,7\n1,46,7\n", "line 1: no time column"),
    ("number.csv", _csv_rows("0,46.0,7.0,400", "1,46.0,east,400"), "line 3: lon 'east' is not a number"),
    ("nan.csv", _csv_rows("0,46.0,7.0,400", "1,nan,7.0,400"), "line 3: lat 'nan' is not a finite number"),
    ("ele.csv", _csv_rows("0,46.0,7.0,400", "1,46.0,7.0,4OO"), "line 3: ele '4OO' is not a number"),
    ("columns.csv", _csv_rows("0,46.0,7.0,400", "1,46.0,7.0"), "line 3: expected 4 values as in the header, got 3"),
    ("iso.csv", _csv_rows("2024-05-01T10:00:00Z,46,7,1", "2024-05-01T25:00:00Z,46,7,1"),
     "line 3: time '2024-05-01T25:00:00Z' is not an ISO 8601 time"),
    ("mixed.csv", _csv_rows("0,46,7,1", "2024-05-01T10:00:01Z,46,7,1"),
     "line 3: time '2024-05-01T10:00:01Z' is not a number of seconds"),
    ("repeat.csv", _csv_rows("0,46,7,1", "1,46,7,1", "1,46,7,1"), "line 4: time 1 is not after 1 on line 3"),
    ("single.csv", _csv_rows("0,46,7,1"), "1 fix; a GPS track needs at least 2"),
    ("header.csv", "time,lat,lon\n", "no fixes after the header"),
    ("blank.csv", "\n\n", "empty GPS track"),
    ("track.kml", "<kml/>", "unknown GPS track format '.kml'"),
]


@pytest.mark.parametrize("name,content,expected", BAD_TRACKS, ids=[case[0] for case in BAD_TRACKS])
def test_a_malformed_track_exits_2_with_one_line_naming_the_file(tiny_copy, tmp_path, name, content, expected):
    path = tmp_path / name
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(InputError) as caught:
        read_track(path)
    assert str(caught.value).startswith(f"{path}: ") and expected in str(caught.value), str(caught.value)
    before = (tiny_copy / "sequence.json").read_bytes()
    proc = run_cli("datasets", "add-gps", str(tiny_copy), "--gps", str(path))
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1, proc.stderr
    assert lines[0] == f"error: {caught.value}"
    assert (tiny_copy / "sequence.json").read_bytes() == before and not (tiny_copy / "gps.csv").exists()


def test_ingest_checks_the_track_and_options_before_writing_anything(tmp_path):
    images = _image_folder(tmp_path / "imgs", n=3)
    bad = tmp_path / "bad.csv"
    bad.write_text(_csv_rows("0,46,7,1", "1,46,seven,1"))
    good = tmp_path / "good.csv"
    good.write_text(_csv_rows("0,46,7,1", "1,46.00001,7,1"))
    cases = [(["--gps", str(bad)], f"error: {bad}: line 3: lon 'seven' is not a number"),
             (["--gps", str(tmp_path / "none.gpx")], f"error: {tmp_path / 'none.gpx'}: no such GPS track file"),
             (["--gps-offset", "3"], "error: --gps-offset needs --gps TRACK"),
             (["--gps", str(good), "--gps-accuracy", "-1"], "error: --gps-accuracy must be a positive number of "
                                                            "metres, got -1.0")]
    for args, message in cases:
        proc = run_cli("datasets", "ingest", str(images), "--fps", "2", "--out", str(tmp_path / "seq"), *args)
        assert proc.returncode == 2 and proc.stderr.strip() == message, proc.stderr
        assert not (tmp_path / "seq").exists()


def test_a_track_that_misses_every_frame_is_refused(tiny_copy, tmp_path):
    track = tmp_path / "early.csv"
    track.write_text(_csv_rows("0,46,7,1", "1,46.00001,7,1"))
    proc = run_cli("datasets", "add-gps", str(tiny_copy), "--gps", str(track), "--gps-offset", "30")
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
    assert proc.stderr.startswith(f"error: {track}: no frame of {tiny_copy} falls within the track: its frames "
                                  "are at 30..32.3 s after the track's first fix")
    assert not (tiny_copy / "gps.csv").exists()


def test_a_broken_gps_csv_names_its_line(tiny_copy, tmp_path):
    track = tmp_path / "t.csv"
    track.write_text(_csv_rows("0,46,7,1", "5,46.0001,7,1"))
    assert run_cli("datasets", "add-gps", str(tiny_copy), "--gps", str(track)).returncode == 0
    lines = (tiny_copy / "gps.csv").read_text().splitlines()
    lines[3] = lines[3].replace(",", ",x", 1)
    (tiny_copy / "gps.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"gps.csv: line 4: not a number"):
        Sequence.load(tiny_copy).gps()
    (tiny_copy / "gps.csv").unlink()
    with pytest.raises(InputError, match="declares GPS"):
        Sequence.load(tiny_copy)


# -- synthetic tracks -------------------------------------------------------------------------
@pytest.mark.parametrize("suffix", ["gpx", "csv"])
def test_synthetic_track_round_trips_through_the_reader(tmp_path, suffix):
    from wildbench.data.synth.gps import synthetic_gps_track

    stamps = np.arange(301) / 10.0
    centres = np.column_stack([1.4 * stamps, 20 * np.sin(stamps / 10), 0.05 * stamps])
    written = synthetic_gps_track(centres, stamps, tmp_path / f"t.{suffix}", noise_m=3.0, seed=4)
    assert len(written.times) == 31 and written.times[-1] == 30.0  # 1 Hz over the 30 s of frames
    noise = written.enu - written.true_enu
    assert 2.0 < np.sqrt(np.mean(np.sum(noise ** 2, axis=1))) < 4.0
    again = synthetic_gps_track(centres, stamps, tmp_path / f"again.{suffix}", noise_m=3.0, seed=4)
    np.testing.assert_array_equal(again.enu, written.enu)
    track = read_track(written.path)
    np.testing.assert_allclose(track.times, written.times, atol=1e-6)
    np.testing.assert_allclose(track.enu(), written.enu - written.enu[0], atol=5e-3)


def test_render_config_gps_keeps_old_cache_keys_and_round_trips_its_spec():
    from wildbench.data.synth.generate import RenderConfig
    from wildbench.data.synth.sources import parse_spec

    plain = RenderConfig(preset="tour")
    assert plain.key() == "2f4b53be3a85"  # the key before the GPS fields existed
    assert "gps" not in plain.spec() and "gps" not in plain.fields()
    with_gps = parse_spec("synth:tour?frames=40&gps=csv&gps_noise=2.5")
    assert (with_gps.gps, with_gps.gps_noise_m) == ("csv", 2.5) and with_gps.key() != plain.key()
    assert parse_spec(with_gps.spec()) == with_gps
    with pytest.raises(InputError, match="gps must be one of"):
        RenderConfig(preset="tour", gps="kml").validate()
    with pytest.raises(InputError, match="at least 1 s of video"):
        RenderConfig(preset="tour", frames=5, gps="gpx").validate()


def test_synthetic_gps_is_stored_as_ingest_stores_a_track(tiny_copy):
    from wildbench.data.synth.generate import write_synthetic_gps

    seq = Sequence.load(tiny_copy)
    meta = write_synthetic_gps(tiny_copy, seq.groundtruth().centers, seq.timestamps, fmt="gpx", noise_m=1.0, seed=2)
    info = json.loads((tiny_copy / "sequence.json").read_text())
    info["extra"]["gps"] = meta
    (tiny_copy / "sequence.json").write_text(json.dumps(info))
    gps = Sequence.load(tiny_copy).gps()
    assert meta["track"] == "gps_track.gpx" and (tiny_copy / "gps_track.gpx").is_file()
    assert gps.accuracy_m == 1.0 and gps.frame_indices.tolist() == list(range(21))  # 0..2.0 s of 0..2.3 s


# -- the metric -------------------------------------------------------------------------------
def _tour_poses(frames: int, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera poses along a winding, gently climbing walk of about 420 m (world = ENU)."""
    s = np.arange(frames) / fps
    eye = np.column_stack([80.0 * np.sin(s / 40.0) + 0.8 * s, 60.0 * (1 - np.cos(s / 25.0)) + 0.4 * s,
                           1.6 + 4.0 * np.sin(s / 60.0)])
    ahead = np.gradient(eye, axis=0)
    return look_at_w2c(eye, eye + ahead / np.linalg.norm(ahead, axis=1, keepdims=True), up=(0.0, 0.0, 1.0))


def test_gps_ate_of_the_ground_truth_equals_the_direct_value_at_the_noise_level(tmp_path):
    from wildbench.core.alignment import umeyama
    from wildbench.data.synth.gps import synthetic_gps_track
    from wildbench.data.tiny import make_tiny_sequence

    fps, noise = 2.0, 3.0
    R, t = _tour_poses(400, fps)
    seq = make_tiny_sequence(tmp_path / "tour", poses=(R, t), width=32, height=24, fps=fps)
    centres = camera_centers(R, t)
    assert 380 < np.linalg.norm(np.diff(centres, axis=0), axis=1).sum() < 480
    written = synthetic_gps_track(centres, seq.timestamps, tmp_path / "tour.gpx", noise_m=noise, seed=1)
    proc = run_cli("datasets", "add-gps", str(seq.root), "--gps", str(written.path), "--gps-accuracy", "3")
    assert proc.returncode == 0, proc.stderr
    run = tmp_path / "run"
    proc = run_cli("run", "oracle", str(seq.root), "--out", str(run), "--set", "transform=true")
    assert proc.returncode == 0, proc.stderr
    proc = run_cli("metrics", str(run), "--json")
    assert proc.returncode == 0, proc.stderr
    flat = json.loads(proc.stdout)
    # directly: the ground-truth centres against the noisy fixes, interpolated at the frames' times
    tau = seq.timestamps - seq.timestamps[0]
    used = tau <= written.times[-1]
    ref = np.column_stack([np.interp(tau[used], written.times, written.enu[:, k]) for k in range(3)])
    aligned = umeyama(centres[used], ref, with_scale=True).apply_points(centres[used])
    direct = float(np.sqrt(np.mean(np.sum((ref - aligned) ** 2, axis=1))))
    truth = np.column_stack([np.interp(tau[used], written.times, written.true_enu[:, k]) for k in range(3)])
    noise_rms = float(np.sqrt(np.mean(np.sum((ref - truth) ** 2, axis=1))))
    assert flat["gps_frames"] == int(used.sum()) == 399 and flat["gps_accuracy_m"] == 3.0
    assert abs(flat["gps_ate_m"] - direct) < 1.0 and flat["gps_ate_m"] == pytest.approx(direct, abs=0.01)
    assert 0.9 * noise_rms < flat["gps_ate_m"] <= noise_rms + 1e-6  # the alignment absorbs almost nothing
    assert abs(flat["gps_ate_m"] - noise) < 1.0
    gps_length = np.linalg.norm(np.diff(Sequence.load(seq.root).gps().enu, axis=0), axis=1).sum()
    assert flat["gps_ate_pct"] == pytest.approx(100 * flat["gps_ate_m"] / gps_length, rel=1e-6)


def test_gps_ate_horizontal_and_too_few_frames():
    from metrics.evaluate import MetricsConfig, evaluate_models
    from wildbench.core.colmap_model import ModelPoses
    from wildbench.core.gps import FrameGps

    rng = np.random.default_rng(0)
    R, t = _tour_poses(200, 1.0)
    centres = camera_centers(R, t)
    error = rng.normal(0.0, [0.1, 0.1, 2.0], size=centres.shape)  # mostly vertical
    gps = FrameGps(frame_indices=np.arange(200), timestamps=np.arange(200.0), enu=centres + error,
                   lat=np.zeros(200), lon=np.zeros(200), ele=np.zeros(200), accuracy_m=None)
    model = ModelPoses(frame_indices=np.arange(200), R=R, t=0.5 * t, intrinsics=[], n_points=0)  # half scale
    full = evaluate_models([model], n_frames=200, gps=gps)
    flat_h = evaluate_models([model], n_frames=200, gps=gps, config=MetricsConfig(gps_horizontal=True))
    assert 1.5 < full.gps_ate_m < 2.2 and flat_h.gps_ate_m < 0.3 and full.gps_scale == pytest.approx(2.0, rel=0.01)
    assert full.gps_frames == 200 and full.gps_accuracy_m is None
    few = ModelPoses(frame_indices=np.array([3, 4]), R=R[3:5], t=t[3:5], intrinsics=[], n_points=0)
    m = evaluate_models([few], n_frames=200, gps=gps)
    assert m.gps_ate_m is None and m.gps_frames == 2 and any("GPS ATE needs at least 3" in n for n in m.notes)
