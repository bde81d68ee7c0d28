"""The datasets manifest: schema, transcription against the paper, published numbers, dataset names, fetch."""

from __future__ import annotations

import re
import shutil
import sys
import tomllib

import pytest

from tests.conftest import REPO, SHARED, run_cli
from wildbench.core.errors import InputError
from wildbench.data.ingest import manifest as mf

TABLE_II = ["yanshan_park", "taicang_park", "uppsala", "nanxun_ancient_town", "helsingborg_seq1",
            "helsingborg_seq2", "lund", "the_backyard"]
PAPER = SHARED / "reference" / "paper.tex"


def raw_entries() -> dict[str, dict]:
    return {p.stem: tomllib.loads(p.read_text()) for p in sorted((mf.manifest_dir() / "sequences").glob("*.toml"))}


def test_every_entry_validates_against_the_schema():
    schema = mf.load_schema()
    entries = raw_entries()
    assert sorted(entries) == sorted(TABLE_II)
    for name, data in entries.items():
        assert mf.validate(data, schema) == [], name
        assert mf.check_consistency(data) == [], name
    loaded = mf.load_manifest()
    assert list(loaded) == sorted(TABLE_II)
    assert all(e.width == 512 and e.height == 288 and e.fps in (3, 10) for e in loaded.values())


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d["extraction"].pop("expected_frames"), "missing key 'expected_frames'"),
    (lambda d: d["extraction"].__setitem__("fps", 25), "must be one of [3, 10]"),
    (lambda d: d["extraction"].__setitem__("width", 640), "must be 512"),
    (lambda d: d["source"].__setitem__("start_s", "later"), "matches none"),
    (lambda d: d["published"]["overall"]["colmap"].__setitem__("models", "2"), "must be of type integer"),
    (lambda d: d["published"]["overall"]["ours"].pop("breaks"), "missing key 'breaks'"),
    (lambda d: d.__setitem__("director", "x"), "unknown key 'director'"),
    (lambda d: d["source"].__setitem__("url", "youtu.be/x"), "does not match"),
])
def test_schema_rejects_bad_entries(mutate, message):
    data = raw_entries()["lund"]
    mutate(data)
    errors = mf.validate(data, mf.load_schema())
    assert any(message in e for e in errors), errors


def test_consistency_checks_catch_transcription_slips():
    data = raw_entries()["uppsala"]
    data["published"]["overall"]["glomap"]["registered"] = 2600  # more than the 2533 frames
    data["source"]["start_s"] = 1200  # the URL says t=1262
    errors = mf.check_consistency(data)
    assert any("registered 2600 > frames 2533" in e for e in errors)
    assert any("disagrees with the URL" in e for e in errors)


def test_a_broken_entry_is_an_error_naming_the_file(tmp_path, monkeypatch):
    folder = tmp_path / "manifest"
    shutil.copytree(mf.manifest_dir(), folder)
    text = (folder / "sequences" / "lund.toml").read_text().replace("expected_frames = 2700", "expected_frames = -5")
    (folder / "sequences" / "lund.toml").write_text(text)
    with pytest.raises(InputError, match=r"lund.toml: invalid manifest entry: .*expected_frames"):
        mf.load_manifest(folder)
    (folder / "sequences" / "lund.toml").write_text("name = [")
    with pytest.raises(InputError, match="lund.toml: cannot parse"):
        mf.load_manifest(folder)


def test_unknowns_are_marked_not_invented():
    entries = mf.load_manifest()
    no_offset = {n for n, e in entries.items() if not e.start_known}
    assert no_offset == {"yanshan_park", "taicang_park", "nanxun_ancient_town", "the_backyard"}
    assert {n: e.start_s for n, e in entries.items() if e.start_known} == {
        "uppsala": 1262, "helsingborg_seq1": 300, "helsingborg_seq2": 1200, "lund": 1800}
    assert all(e.drone is None for e in entries.values())  # the paper does not say which are drone videos
    assert {n for n, e in entries.items() if e.fps_basis == "derived"} == {"helsingborg_seq1", "helsingborg_seq2",
                                                                          "lund"}


def _numbers(cell: str) -> list[float]:
    return [float(x) for x in re.findall(r"\d+(?:\.\d+)?", re.sub(r"\\(fs|nd|rd)", "", cell))]


def _row(text: str, label: str, pos: int) -> tuple[list[float], int]:
    """The last three numbers of the first table row containing ``label`` after ``pos``."""
    at = text.index(label, pos)
    end = text.index("\\\\", at)
    return _numbers(text[at + len(label):end])[-3:], end


@pytest.fixture(scope="module")
def paper() -> str:
    if not PAPER.is_file():
        pytest.skip(f"paper not found at {PAPER}")
    return PAPER.read_text()


def test_table_ii_matches_the_paper(paper):
    table = paper[paper.index("%% file: tables/model_eval.tex"):paper.index("\\label{tab:overall_res}")]
    for name, entry in mf.load_manifest().items():
        pos = table.index(entry.url)
        if name == "helsingborg_seq2":
            pos = table.index("{Seq-2}", pos)
        line_start = table.rindex("\n", 0, table.index("\\#~Registered", pos))
        frames = int(re.findall(r"\{(\d+)\}\s*&\s*\\#~Registered", table[line_start:])[0])
        assert frames == entry.expected_frames, name
        registered, end = _row(table, "\\#~Registered", pos)
        models, end = _row(table, "\\#~Models", end)
        breaks, end = _row(table, "\\#~Breaks", end)
        minutes, end = _row(table, "Time(min)", end)
        for i, method in enumerate(("colmap", "glomap", "ours")):
            row = entry.published["overall"][method]
            assert [row["registered"], row["models"], row["breaks"], row["minutes"]] == \
                [registered[i], models[i], breaks[i], minutes[i]], (name, method)
    average, _ = _row(table, "\\textbf{Time Average}", 0)
    printed = mf.paper_info()["overall_time_average_min"]
    assert [printed["colmap"], printed["glomap"], printed["ours"]] == average
    ours = [e.published["overall"]["ours"]["minutes"] for e in mf.load_manifest().values()]
    assert round(sum(ours) / len(ours)) == printed["ours"]


def test_psnr_tables_match_the_paper(paper):
    table = paper[paper.index("\\label{tab:psnr}"):paper.index("%% file: tables/short_seq_compare.tex")]
    titles = {"yanshan_park": "Yanshan Park", "taicang_park": "Taicang Park", "uppsala": "Uppsala",
              "helsingborg_seq1": "Helsingborg-1", "helsingborg_seq2": "Helsingborg-2", "lund": "Lund"}
    entries = mf.load_manifest()
    assert {n for n, e in entries.items() if "psnr" in e.published} == set(titles)
    for name, title in titles.items():
        pos = table.index("\\multirow{4}{*}{" + title + "}")
        avg, end = _row(table, "Avg", pos)
        low, end = _row(table, "min", end)
        high, _ = _row(table, "max", end)
        for i, method in enumerate(("colmap", "glomap", "ours")):
            assert entries[name].published["psnr"][method] == {"avg": avg[i], "min": low[i], "max": high[i]}
    clipped = paper[paper.index("\\label{tab:he-psnr-clipped}"):]
    for segment in entries["helsingborg_seq1"].published["psnr_clipped"]:
        values, _ = _row(clipped, f"frame {segment['frames'][0]}--{segment['frames'][1]}", 0)
        assert [segment["colmap"], segment["glomap"], segment["ours"]] == values


def test_published_numbers():
    everything = mf.published_numbers("helsingborg_seq1")
    assert everything["overall"]["glomap"] == {"registered": 2382, "models": 1, "breaks": 29, "minutes": 154}
    ours = mf.published_numbers("helsingborg_seq1", "wildslam")
    assert ours["overall"]["registered"] == 2700 and ours["psnr"]["avg"] == 14.72
    assert ours["psnr_clipped"] == [{"frames": [0, 500], "psnr": 14.05}, {"frames": [500, 1000], "psnr": 15.74}]
    assert "psnr" not in mf.published_numbers("the_backyard", "colmap")
    everything["overall"]["glomap"]["registered"] = 0  # a copy: the manifest is not changed
    assert mf.published_numbers("helsingborg_seq1")["overall"]["glomap"]["registered"] == 2382
    with pytest.raises(InputError, match="not in the datasets manifest"):
        mf.published_numbers("atlantis")
    with pytest.raises(InputError, match="no numbers for method"):
        mf.published_numbers("lund", "orbslam")


def test_manifest_names_are_dataset_names(tiny_sequence_dir):
    from wildbench.data.datasets import list_datasets, resolve_sequence

    names = {name for kind, name, _ in list_datasets() if kind == "manifest"}
    assert names == set(TABLE_II)
    with pytest.raises(InputError, match=r"not ingested yet: run 'wildbench datasets fetch lund'.*--from-file"):
        resolve_sequence("lund")
    folder = mf.sequence_folder("lund")
    shutil.copytree(tiny_sequence_dir, folder)
    try:
        assert resolve_sequence("lund") == folder
        assert any(n == "lund" and "[ingested]" in text for _, n, text in list_datasets())
    finally:
        shutil.rmtree(folder)


def test_fetch_without_yt_dlp_says_how_to_give_the_file(monkeypatch):
    from wildbench.data.ingest.fetch import fetch

    monkeypatch.setitem(sys.modules, "yt_dlp", None)  # import fails as if not installed
    monkeypatch.setenv("PATH", "/nonexistent")
    with pytest.raises(InputError, match=r"yt-dlp is not installed.*fetch lund --from-file VIDEO"):
        fetch("lund")


def test_fetch_from_file_uses_the_manifest_settings(tmp_path, monkeypatch):
    from tests.helpers.video import make_video, source_index
    from wildbench.data.ingest.fetch import fetch

    folder = tmp_path / "manifest"
    shutil.copytree(mf.manifest_dir(), folder)
    entry = (folder / "sequences" / "lund.toml").read_text()
    entry = entry.replace("?t=1800", "?t=1").replace("start_s = 1800", "start_s = 1") \
        .replace("expected_frames = 2700", "expected_frames = 6").replace("duration_s = 900.0", "duration_s = 2.0") \
        .replace("registered = 2700", "registered = 6").replace("registered = 2697", "registered = 6") \
        .replace("registered = 1437", "registered = 6")
    (folder / "sequences" / "lund.toml").write_text(entry)
    monkeypatch.setenv("WILDBENCH_MANIFEST", str(folder))
    video = make_video(tmp_path / "lund.mp4", n=120, size=(96, 54))
    result = fetch("lund", from_file=video)
    seq = result.sequence
    assert result.warnings == []
    assert seq.root == mf.sequence_folder("lund") and len(seq) == 6 and (seq.width, seq.height) == (512, 288)
    assert [round(t, 6) for t in seq.timestamps] == [1.0, 1.333333, 1.666667, 2.0, 2.333333, 2.666667]
    assert source_index(seq, 1) == 40
    assert seq.info.extra["manifest"]["start_from"] == "manifest"
    from wildbench.data.datasets import resolve_sequence

    assert resolve_sequence("lund") == seq.root
    # the paper gives no offset for the backyard: start at 0 and say so
    backyard = fetch("the_backyard", from_file=video, out=tmp_path / "yard")
    assert any("no start offset" in w for w in backyard.warnings)
    assert any("578" in w for w in backyard.warnings)  # a 4 s video is not the paper's clip
    assert backyard.sequence.timestamps[0] == 0.0


def test_cli_manifest_and_fetch_errors():
    result = run_cli("datasets", "manifest", "uppsala")
    assert result.returncode == 0
    assert "2533 frames" in result.stdout and "registered  2531" in result.stdout
    result = run_cli("datasets", "fetch", "lund", "--from-file", "/nonexistent/video.mp4")
    assert result.returncode == 2 and "error: /nonexistent/video.mp4: --from-file" in result.stderr


# -- a GPS track per entry ([gps]) ---------------------------------------------------------------
@pytest.mark.parametrize("gps, message", [
    ({"source": "t.gpx", "accuracy_m": -1.0}, "gps.accuracy_m: -1.0 <= exclusive minimum 0"),
    ({"source": "t.gpx", "max_gap_s": 0}, "gps.max_gap_s: 0 <= exclusive minimum 0"),
    ({"source": "t.gpx", "offset_s": "5 s"}, "gps.offset_s: must be of type number"),
    ({"source": "t.gpx", "offset_s": float("nan")}, "gps.offset_s: nan is not a finite number"),
    ({"source": "t.gpx", "accuracy_m": float("inf")}, "gps.accuracy_m: inf is not a finite number"),
    ({"offset_s": 1.0}, "missing key 'source'"),
    ({"source": "t.gpx", "offset": 1.0}, "unknown key 'offset'"),
    ({"source": ""}, "gps.source: too short"),
    ({"source": "track.txt"}, "gps.source: 'track.txt' is not a .gpx or .csv file"),
    ({"source": "t.csv", "format": "gpx"}, "gps.format 'gpx' disagrees with the file 't.csv'"),
    ({"source": "t.gpx", "format": "kml"}, "gps.format: must be one of ['gpx', 'csv']"),
    ({"source": "ftp://example.org/t.gpx"}, "neither a file path nor an http(s):// URL"),
    ({"source": "https://example.org/track?id=3"}, "does not end in .gpx or .csv; say which with gps.format"),
])
def test_a_bad_gps_table_is_an_error_naming_the_file_and_the_field(tmp_path, gps, message):
    data = raw_entries()["lund"]
    data["gps"] = gps
    errors = mf.validate(data, mf.load_schema()) or mf.check_consistency(data)
    assert any(message in e for e in errors), errors
    # the same through the manifest's loader: one error naming the entry's file
    folder = tmp_path / "manifest"
    shutil.copytree(mf.manifest_dir(), folder)
    with open(folder / "sequences" / "lund.toml", "a") as f:
        f.write("\n[gps]\n" + "".join(f"{k} = {_toml(v)}\n" for k, v in gps.items()))
    with pytest.raises(InputError, match=r"lund.toml: invalid manifest entry: .*" + re.escape(message)):
        mf.load_manifest(folder)


def _toml(value) -> str:
    if isinstance(value, str):
        return '"' + value + '"'
    if isinstance(value, float) and value != value:
        return "nan"
    if value == float("inf"):
        return "inf"
    return repr(value)


def test_good_gps_tables_load():
    data = raw_entries()["lund"]
    for gps in ({"source": "tracks/lund.gpx"}, {"source": "/data/lund.CSV", "offset_s": -2.5, "accuracy_m": 5},
                {"source": "https://example.org/track?id=3", "format": "csv", "max_gap_s": 30, "note": "phone"}):
        data["gps"] = gps
        assert mf.validate(data, mf.load_schema()) == [] and mf.check_consistency(data) == [], gps
    assert all(e.gps is None for e in mf.load_manifest().values())  # the paper gives no GPS


def _manifest_with_gps(tmp_path, monkeypatch, gps_toml: str):
    """A copy of the manifest whose lund entry is a 6-frame clip from 1 s (as in the fetch test) with ``[gps]``."""
    folder = tmp_path / "manifest"
    if folder.exists():
        shutil.rmtree(folder)
    shutil.copytree(REPO / "datasets_manifest", folder)
    entry = (folder / "sequences" / "lund.toml").read_text()
    entry = entry.replace("?t=1800", "?t=1").replace("start_s = 1800", "start_s = 1") \
        .replace("expected_frames = 2700", "expected_frames = 6").replace("duration_s = 900.0", "duration_s = 2.0") \
        .replace("registered = 2700", "registered = 6").replace("registered = 2697", "registered = 6") \
        .replace("registered = 1437", "registered = 6")
    (folder / "sequences" / "lund.toml").write_text(entry + "\n[gps]\n" + gps_toml)
    mf._load.cache_clear()
    monkeypatch.setenv("WILDBENCH_MANIFEST", str(folder))
    return folder


def _track(path, noise_m: float = 0.0):
    """A 4 Hz track of a 3 s walk east at 2 m/s (first fix at 0 s)."""
    import numpy as np

    from wildbench.data.synth.gps import synthetic_gps_track

    times = np.linspace(0.0, 3.0, 13)
    centres = np.column_stack([2.0 * times, np.zeros_like(times), np.zeros_like(times)])
    return synthetic_gps_track(centres, times, path, noise_m=noise_m, rate_hz=4.0)


def test_fetch_attaches_the_entrys_local_gps_track_as_ingest_gps_does(tmp_path, monkeypatch):
    import numpy as np

    from tests.helpers.video import make_video
    from wildbench.core.sequence import Sequence
    from wildbench.data.ingest.fetch import fetch

    folder = _manifest_with_gps(tmp_path, monkeypatch,
                                'source = "tracks/lund.csv"  # relative to this file\noffset_s = 0.5\n'
                                'accuracy_m = 4.0\nnote = "phone in a pocket"\n')
    track = _track(folder / "sequences" / "tracks" / "lund.csv")
    entry = mf.get_entry("lund")
    assert entry.gps.format == "csv" and entry.gps.local_path() == track.path
    result = run_cli("datasets", "manifest", "lund")
    assert result.returncode == 0 and "GPS track: tracks/lund.csv (csv; offset 0.5 s, accuracy 4 m)" in result.stdout
    video = make_video(tmp_path / "lund.mp4", n=120, size=(96, 54))
    result = fetch("lund", from_file=video, out=tmp_path / "seq")
    seq = result.sequence
    assert result.warnings == [] and len(result.gps) == 6
    gps = seq.gps()
    assert gps.accuracy_m == 4.0 and gps.frame_indices.tolist() == list(range(6))
    extra = seq.info.extra["gps"]
    assert extra["offset_s"] == 0.5 and extra["source"] == str(track.path) and extra["track"] == "gps_track.csv"
    # frame i is 0.5 + i / 3 s into the track: 2 m/s east from the first fix
    np.testing.assert_allclose(gps.enu[:, 0], 2.0 * (0.5 + np.arange(6) / 3.0), atol=1e-3)
    # gps=False (fetch --no-gps) leaves it out; 'datasets add-gps' with the entry's settings then writes the
    # very same gps.csv
    bare = fetch("lund", from_file=video, out=tmp_path / "bare", gps=False)
    assert bare.gps is None and Sequence.load(bare.sequence.root).gps() is None
    proc = run_cli("datasets", "add-gps", str(bare.sequence.root), "--gps", str(track.path), "--gps-offset", "0.5",
                   "--gps-accuracy", "4")
    assert proc.returncode == 0, proc.stderr
    assert (bare.sequence.root / "gps.csv").read_text() == (seq.root / "gps.csv").read_text()
    assert Sequence.load(bare.sequence.root).info.extra["gps"] == extra


def test_a_missing_or_broken_entry_track_stops_fetch_before_any_frame(tmp_path, monkeypatch):
    from tests.helpers.video import make_video

    video = make_video(tmp_path / "lund.mp4", n=120, size=(96, 54))
    _manifest_with_gps(tmp_path, monkeypatch, 'source = "missing.gpx"\n')
    out = tmp_path / "seq"
    proc = run_cli("datasets", "fetch", "lund", "--from-file", str(video), "--out", str(out))
    assert proc.returncode == 2 and not out.exists()
    assert re.search(r"error: \S*lund\.toml: manifest entry 'lund', gps\.source 'missing\.gpx': no such GPS track "
                     r"file \S*missing\.gpx \(a relative path is relative to the entry's file\)", proc.stderr), \
        proc.stderr
    folder = _manifest_with_gps(tmp_path, monkeypatch, 'source = "bad.csv"\n')
    (folder / "sequences" / "bad.csv").write_text("time,lat,lon\n0,46.0,7.0\n1,north,7.0\n")
    proc = run_cli("datasets", "fetch", "lund", "--from-file", str(video), "--out", str(out))
    assert proc.returncode == 2 and not out.exists()
    assert re.search(r"lund\.toml: manifest entry 'lund', gps\.source 'bad\.csv': \S*bad\.csv: line 3: lat 'north' "
                     "is not a number", proc.stderr), proc.stderr
    # the video alone, on request
    proc = run_cli("datasets", "fetch", "lund", "--from-file", str(video), "--out", str(out), "--no-gps")
    assert proc.returncode == 0 and (out / "sequence.json").is_file() and not (out / "gps.csv").exists()


def test_a_gps_url_is_downloaded_into_the_cache_once(tmp_path, monkeypatch):
    import functools
    import http.server
    import threading

    from tests.helpers.video import make_video
    from wildbench.data.ingest.fetch import fetch, gps_dir

    served = tmp_path / "served"
    served.mkdir()
    _track(served / "walk.gpx")
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    handler = functools.partial(Quiet, directory=str(served))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}"
        _manifest_with_gps(tmp_path, monkeypatch, f'source = "{url}/walk?v=2"\nformat = "gpx"\n')
        video = make_video(tmp_path / "lund.mp4", n=120, size=(96, 54))
        with pytest.raises(InputError, match=r"lund.toml: manifest entry 'lund', gps.source '.*/walk\?v=2': "
                                             r"cannot download .*404.*save the track as .*lund\.gpx"):
            fetch("lund", from_file=video, out=tmp_path / "a")
        assert not (tmp_path / "a").exists() and not (gps_dir() / "lund.gpx").exists()
        _manifest_with_gps(tmp_path, monkeypatch, f'source = "{url}/walk.gpx"\n')
        result = fetch("lund", from_file=video, out=tmp_path / "b")
        assert (gps_dir() / "lund.gpx").read_bytes() == (served / "walk.gpx").read_bytes()
        assert result.sequence.info.extra["gps"]["source"] == f"{url}/walk.gpx" and len(result.gps) == 6
    finally:
        server.shutdown()
        shutil.rmtree(gps_dir(), ignore_errors=True)
