"""Video and image-folder ingestion: frame choice, timestamps, resuming, and clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import run_cli
from tests.helpers.video import H, W, make_video, source_index
from wildbench.core.config import parse_size
from wildbench.core.errors import InputError
from wildbench.core.sequence import Sequence
from wildbench.data.ingest.core import IngestConfig, ingest

@pytest.fixture(scope="module")
def video(tmp_path_factory) -> Path:
    return make_video(tmp_path_factory.mktemp("video") / "grey.mp4")


def folder_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def test_parse_size():
    assert parse_size("512x288") == (512, 288)
    with pytest.raises(InputError, match="WIDTHxHEIGHT"):
        parse_size("512by288")


def test_video_at_lower_fps_picks_nearest_frames_with_exact_pts(video, tmp_path):
    seq = ingest(video, tmp_path / "s", IngestConfig(fps=10, width=W, height=H))
    assert len(seq) == 30
    # 30 fps source, 10 fps grid: source frames 0, 3, 6, ... at their own PTS
    np.testing.assert_allclose(seq.timestamps, np.arange(30) * 3 / 30, atol=1e-9)
    assert [source_index(seq, i) for i in range(0, 30, 7)] == [0, 21, 42, 63, 84]
    pts = seq.info.extra["ingest"]["frame_pts"]
    assert len(pts) == 30 and pts == sorted(pts)


def test_video_every_frame_start_duration_and_seek(video, tmp_path):
    every = ingest(video, tmp_path / "all", IngestConfig(fps=None, width=W, height=H))
    assert len(every) == 90
    assert [source_index(every, i) for i in (0, 45, 89)] == [0, 45, 89]
    # --start past 1 s seeks; the frames must be the ones a full decode gives
    part = ingest(video, tmp_path / "part", IngestConfig(fps=30, width=W, height=H, start=1.5, duration=1.0))
    assert len(part) == 30
    np.testing.assert_allclose(part.timestamps, every.timestamps[45:75], atol=1e-9)
    assert source_index(part, 0) == 45 and source_index(part, 29) == 74
    # fps above the source rate: each source frame once
    fast = ingest(video, tmp_path / "fast", IngestConfig(fps=60, width=W, height=H, max_frames=10))
    assert len(fast) == 10
    np.testing.assert_allclose(fast.timestamps, every.timestamps[:10], atol=1e-9)


def test_video_resize_crop_and_stretch(tmp_path):
    wide = make_video(tmp_path / "wide.mp4", n=6, size=(128, 48))
    crop = ingest(wide, tmp_path / "c", IngestConfig(fps=30, width=64, height=48))
    stretch = ingest(wide, tmp_path / "s", IngestConfig(fps=30, width=32, height=24, resize="stretch"))
    assert crop.read_image(0).shape == (48, 64, 3) and stretch.read_image(0).shape == (24, 32, 3)
    assert crop.info.extra["ingest"]["source_info"]["width"] == 128


class Interrupt(Exception):
    pass


def test_interrupted_ingest_resumes_to_the_same_folder(video, tmp_path):
    config = IngestConfig(fps=15, width=W, height=H, start=0.5)
    clean = ingest(video, tmp_path / "clean" / "seq", config)

    out = tmp_path / "resumed" / "seq"

    def stop_half_way(stage, done, total=None, **info):
        if done >= 12:
            raise Interrupt()

    with pytest.raises(Interrupt):
        ingest(video, out, config, stop_half_way)
    assert not out.exists()
    work = out.parent / ".seq.ingest"
    assert len((work / "journal.jsonl").read_text().splitlines()) == 12
    # a torn journal line (killed mid-write) is dropped, not trusted
    with open(work / "journal.jsonl", "a") as handle:
        handle.write('{"i": 12, "t": 1.3')
    seen = []
    seq = ingest(video, out, config, lambda stage, done, total=None, **info: seen.append((done, info)))
    assert seen[0] == (12, {"resumed": 12})
    assert not work.exists()
    assert len(seq) == len(clean) == 38  # 0.5, 0.5667, ... 2.9667 s
    a, b = folder_bytes(clean.root), folder_bytes(seq.root)
    assert a.keys() == b.keys() and all(a[k] == b[k] for k in a if k != "sequence.json")
    ja, jb = json.loads(a["sequence.json"]), json.loads(b["sequence.json"])
    ja.pop("name"), jb.pop("name")
    ja["extra"]["ingest"]["params"].pop("source"), jb["extra"]["ingest"]["params"].pop("source")
    assert ja == jb
    # finished: running again changes nothing
    mtime = (out / "sequence.json").stat().st_mtime_ns
    ingest(video, out, config)
    assert (out / "sequence.json").stat().st_mtime_ns == mtime
    with pytest.raises(InputError, match="other input or settings"):
        ingest(video, out, IngestConfig(fps=5, width=W, height=H))


def test_changed_settings_discard_the_partial_work(video, tmp_path):
    out = tmp_path / "seq"

    def stop(stage, done, total=None, **info):
        if done >= 5:
            raise Interrupt()

    with pytest.raises(Interrupt):
        ingest(video, out, IngestConfig(fps=10, width=W, height=H), stop)
    seq = ingest(video, out, IngestConfig(fps=5, width=W, height=H))
    np.testing.assert_allclose(seq.timestamps, np.arange(15) / 5, atol=1e-9)


def test_corrupt_and_truncated_videos_name_the_file(tmp_path):
    garbage = tmp_path / "garbage.mp4"
    garbage.write_bytes(np.random.default_rng(0).integers(0, 256, 20000, dtype=np.uint8).tobytes())
    with pytest.raises(InputError, match="garbage.mp4: cannot open video"):
        ingest(garbage, tmp_path / "o1", IngestConfig(fps=3))
    # moov atom at the end: cutting the file loses the index
    plain = make_video(tmp_path / "plain.mp4", n=60)
    cut = tmp_path / "cut_plain.mp4"
    cut.write_bytes(plain.read_bytes()[: plain.stat().st_size // 2])
    with pytest.raises(InputError, match="cut_plain.mp4: cannot open video"):
        ingest(cut, tmp_path / "o2", IngestConfig(fps=3))
    # moov first (faststart): the header promises frames the file no longer has
    fast = make_video(tmp_path / "fast.mp4", n=60, options={"movflags": "faststart"})
    cut = tmp_path / "cut_fast.mp4"
    cut.write_bytes(fast.read_bytes()[: fast.stat().st_size // 2])
    with pytest.raises(InputError, match=r"cut_fast.mp4: (corrupt or truncated|video data ends)"):
        ingest(cut, tmp_path / "o3", IngestConfig(fps=10, width=W, height=H))
    assert not (tmp_path / "o3").exists()


def test_missing_codec_is_a_clear_error(tmp_path):
    avi = make_video(tmp_path / "ok.avi", n=5, codec="mjpeg")
    data = avi.read_bytes()
    assert b"MJPG" in data
    bad = tmp_path / "unknown_codec.avi"
    bad.write_bytes(data.replace(b"MJPG", b"QQQQ"))  # a FourCC no ffmpeg build decodes
    with pytest.raises(InputError, match="unknown_codec.avi: no decoder for its video codec"):
        ingest(bad, tmp_path / "o", IngestConfig(fps=3))


def test_start_past_the_end(video, tmp_path):
    with pytest.raises(InputError, match="past the end"):
        ingest(video, tmp_path / "o", IngestConfig(fps=3, start=10.0))


def write_images(folder: Path, n: int, size=(W, H), suffix=".png", names=None) -> list[Path]:
    import cv2

    folder.mkdir(parents=True, exist_ok=True)
    files = []
    for i in range(n):
        name = names[i] if names else f"img_{i}{suffix}"
        image = np.full((size[1], size[0], 3), 10 * i, np.uint8)
        cv2.imwrite(str(folder / name), image)
        files.append(folder / name)
    return files


def test_folder_ingest_natural_order_copy_and_resize(tmp_path):
    files = write_images(tmp_path / "imgs", 12)  # img_0 .. img_11: natural order, not lexical
    seq = ingest(tmp_path / "imgs", tmp_path / "same", IngestConfig(fps=6, width=W, height=H))
    assert len(seq) == 12
    np.testing.assert_allclose(seq.timestamps, np.arange(12) / 6)
    assert (seq.root / seq.frames[11].image).read_bytes() == files[11].read_bytes()  # copied as is
    assert seq.info.extra["ingest"]["source_files"][:3] == ["img_0.png", "img_1.png", "img_2.png"]
    small = ingest(tmp_path / "imgs", tmp_path / "small", IngestConfig(fps=6, width=32, height=24, start=1.0,
                                                                        image_format="jpg"))
    assert len(small) == 6 and small.frames[0].image.endswith(".jpg")
    assert small.read_image(0).shape == (24, 32, 3) and abs(small.read_image(0).mean() - 60) < 3  # img_6


def test_folder_errors_name_the_file(tmp_path):
    write_images(tmp_path / "a", 3)
    (tmp_path / "a" / "notes.txt").write_text("not a frame")
    with pytest.raises(InputError, match=r"notes.txt: not an image file"):
        ingest(tmp_path / "a", tmp_path / "o", IngestConfig(fps=3))
    write_images(tmp_path / "b", 3)
    write_images(tmp_path / "b", 1, size=(W + 2, H), names=["img_9.png"])
    with pytest.raises(InputError, match=r"img_9.png: image is 66x48 but img_0.png is 64x48"):
        ingest(tmp_path / "b", tmp_path / "o", IngestConfig(fps=3))
    write_images(tmp_path / "c", 2)
    (tmp_path / "c" / "img_5.png").write_bytes(b"\x89PNG\r\n\x1a\n broken")
    with pytest.raises(InputError, match=r"img_5.png: unreadable or corrupt image"):
        ingest(tmp_path / "c", tmp_path / "o", IngestConfig(fps=3))
    # a JPEG cut short: the header is fine, the pixels are not
    write_images(tmp_path / "d", 2, size=(256, 192), suffix=".jpg")
    jpg = tmp_path / "d" / "img_1.jpg"
    jpg.write_bytes(jpg.read_bytes()[:400])
    with pytest.raises(InputError, match=r"img_1.jpg: unreadable or corrupt image"):
        ingest(tmp_path / "d", tmp_path / "o", IngestConfig(fps=3, width=W, height=H))
    with pytest.raises(InputError, match="no such video file or image folder"):
        ingest(tmp_path / "nothing", tmp_path / "o", IngestConfig(fps=3))


def test_cli_ingest_and_its_errors(video, tmp_path):
    result = run_cli("datasets", "ingest", str(video), "--fps", "5", "--size", f"{W}x{H}", "--duration", "1",
                     "--out", str(tmp_path / "cli"))
    assert result.returncode == 0, result.stderr
    assert "5 frames" in result.stdout and "ingest: 5/5" in result.stderr
    assert len(Sequence.load(tmp_path / "cli")) == 5
    garbage = tmp_path / "broken.mov"
    garbage.write_bytes(b"\x00" * 5000)
    result = run_cli("datasets", "ingest", str(garbage), "--fps", "3", "--out", str(tmp_path / "o"))
    assert result.returncode == 2
    assert result.stderr.startswith("error: ") and "broken.mov" in result.stderr


# -- the real clips ---------------------------------------------------------------
def test_real_bear_video(shared_real, tmp_path):
    import av

    video = shared_real / "davis_bear" / "bear.mp4"
    with av.open(str(video)) as container:
        stream = container.streams.video[0]
        pts = [f.pts for f in container.decode(stream)]
        time_base = float(stream.time_base)
    seq = ingest(video, tmp_path / "bear", IngestConfig(fps=30, width=512, height=288))
    assert len(seq) == 82 == len(pts)
    np.testing.assert_allclose(seq.timestamps, np.array(pts) * time_base, atol=1e-9)
    assert seq.info.extra["ingest"]["frame_pts"] == pts
    Sequence.load(seq.root, check="decode")
    third = ingest(video, tmp_path / "bear10", IngestConfig(fps=10, width=512, height=288))
    assert len(third) == 28  # 0.0, 0.1, ..., 2.7 s of a 2.73 s clip
    np.testing.assert_allclose(third.timestamps, np.arange(28) / 10, atol=1e-9)


def test_real_image_folders(shared_real, tmp_path):
    bedroom = ingest(shared_real / "sam2_bedroom" / "frames", tmp_path / "bedroom",
                     IngestConfig(fps=30, width=512, height=288, image_format="jpg"))
    assert len(bedroom) == 200 and (bedroom.width, bedroom.height) == (512, 288)
    np.testing.assert_allclose(bedroom.timestamps[:3], [0, 1 / 30, 2 / 30])
    living = ingest(shared_real / "cut3r_livingroom_001" / "frames", tmp_path / "living",
                    IngestConfig(fps=1, width=512, height=288))
    assert len(living) == 13
    assert living.info.extra["ingest"]["source_files"][0] == "frame_0001.jpg"
    assert living.info.extra["ingest"]["source_info"]["width"] == 1920
    Sequence.load(living.root, check="decode")


def test_ingest_killed_with_sigkill_resumes_to_the_same_folder(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    video = make_video(tmp_path / "long.mp4", n=300, size=(128, 96))
    args = ["datasets", "ingest", str(video), "--fps", "30", "--size", "128x96"]
    ingest(video, tmp_path / "clean", IngestConfig(fps=30, width=128, height=96))
    out = tmp_path / "killed"
    exe = Path(sys.executable).with_name("wildbench")
    proc = subprocess.Popen([str(exe), *args, "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    journal = tmp_path / ".killed.ingest" / "journal.jsonl"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if journal.is_file() and len(journal.read_text().splitlines()) >= 20:
            os.kill(proc.pid, signal.SIGKILL)
            break
        time.sleep(0.005)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the ingest finished before it could be killed"
    assert not out.exists()
    resumed = run_cli(*args, "--out", str(out))
    assert resumed.returncode == 0, resumed.stderr
    assert "resumed=" in resumed.stderr and "resumed=0" not in resumed.stderr
    a, b = folder_bytes(tmp_path / "clean"), folder_bytes(out)
    assert a.keys() == b.keys() and all(a[k] == b[k] for k in a if k != "sequence.json")
    ja, jb = json.loads(a["sequence.json"]), json.loads(b["sequence.json"])
    assert ja["frames"] == jb["frames"] and len(ja["frames"]) == 300
