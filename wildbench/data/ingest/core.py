"""Ingestion: a video file or a folder of images into a sequence folder.

Frames are chosen on a fixed time grid ``start + k / fps`` (``k = 0, 1, ...``,
up to ``start + duration``): each grid time takes the decoded frame nearest
to it (the first frame at or after ``time - half a source frame``), and every
frame keeps its exact presentation time (PTS) as its timestamp, in seconds
from the start of the video stream.  A frame is used once even when ``fps``
exceeds the source rate.  For a folder of images, ``fps`` is the rate of the
images themselves (image ``i`` has timestamp ``i / fps``); without one,
``DEFAULT_FOLDER_FPS`` is assumed and ``sequence.json`` says so (``extra.fps_source``).

Without a size the sequence is ``DEFAULT_SIZE`` in the source's orientation
(transposed for a portrait source, height > width).  Known intrinsics of the
source (``IngestConfig.intrinsics``, in source pixels) are carried through the
crop and resize and written as the sequence's ``PINHOLE`` camera, so that
reconstructors take them as known instead of self-calibrating.

Ingestion is resumable: frames go to ``.<out>.ingest/`` beside ``out`` with a
journal, an interrupted ingest restarted with the same arguments continues
where it stopped, and the finished sequence folder is byte-identical to one
made in a single run.  Re-running a finished ingest is a no-op.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
from dataclasses import asdict, dataclass, replace
from fractions import Fraction
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from wildbench.core.config import parse_size as _parse_size
from wildbench.core.errors import InputError
from wildbench.core.fsutil import atomic_write_json
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import Intrinsics, Sequence, SequenceWriter

INGEST_FORMAT = "wildbench-ingest/1"
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")
RESIZE_MODES = ("crop", "stretch")
#: Output size (width, height) when none is given, for a landscape source; transposed for a portrait one.
DEFAULT_SIZE = (512, 288)
#: Rate assumed for a folder of images given without one (frames per second).
DEFAULT_FOLDER_FPS = 30.0
#: ``--size WxH`` to ``(width, height)``: :func:`wildbench.core.config.parse_size`, by its name here too.
parse_size = _parse_size


@dataclass(kw_only=True, frozen=True)
class IngestConfig:
    """How to turn a video or an image folder into a sequence."""

    #: Video: frames per second to extract (None: every frame). Folder: the rate of its images
    #: (None: ``DEFAULT_FOLDER_FPS``, assumed).
    fps: float | None = None
    #: Output size (None: ``DEFAULT_SIZE`` in the source's orientation).
    width: int | None = None
    height: int | None = None
    #: Seconds into the source where the sequence starts.
    start: float = 0.0
    #: Seconds of source to take (None: to the end).
    duration: float | None = None
    #: Stop after this many frames (None: no limit).
    max_frames: int | None = None
    #: ``crop``: centre-crop to the target aspect ratio, then resize; ``stretch``: resize only.
    resize: str = "crop"
    #: ``png`` or ``jpg`` for decoded frames (folder images already at the target size are copied as they are).
    image_format: str = "png"
    #: Sequence name (default: the output folder's name).
    name: str | None = None
    #: Known pinhole camera of the source, in its pixels: ``(f,)`` (principal point at the image centre)
    #: or ``(fx, fy, cx, cy)``; None: unknown (reconstructors self-calibrate).
    intrinsics: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.fps is not None and not (np.isfinite(self.fps) and self.fps > 0):
            raise InputError(None, f"--fps must be positive, got {self.fps}")
        if (self.width is None) != (self.height is None):
            raise InputError(None, f"--size needs both width and height, got {self.width}x{self.height}")
        if self.width is not None and (self.width <= 0 or self.height <= 0):
            raise InputError(None, f"--size must be positive, got {self.width}x{self.height}")
        if self.intrinsics is not None:
            object.__setattr__(self, "intrinsics", check_intrinsics(self.intrinsics))
        if self.start < 0:
            raise InputError(None, f"--start must be >= 0, got {self.start}")
        if self.duration is not None and not self.duration > 0:
            raise InputError(None, f"--duration must be positive, got {self.duration}")
        if self.resize not in RESIZE_MODES:
            raise InputError(None, f"resize must be one of {RESIZE_MODES}, got {self.resize!r}")
        if self.image_format not in ("png", "jpg"):
            raise InputError(None, f"image format must be png or jpg, got {self.image_format!r}")

    @property
    def end(self) -> float:
        return float("inf") if self.duration is None else self.start + self.duration


def check_intrinsics(values: tuple[float, ...] | list[float], text: str | None = None) -> tuple[float, ...]:
    """``(f,)`` or ``(fx, fy, cx, cy)`` as floats, finite, focal lengths positive; else InputError naming
    ``--intrinsics``."""
    given = text if text is not None else ",".join(f"{v:g}" if isinstance(v, (int, float)) else str(v)
                                                   for v in values)
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise InputError(None, f"--intrinsics {given!r}: expected numbers f or fx,fy,cx,cy (pixels)") from None
    if len(out) not in (1, 4):
        raise InputError(None, f"--intrinsics {given!r}: expected f or fx,fy,cx,cy (pixels), got {len(out)} values")
    if not all(np.isfinite(out)):
        raise InputError(None, f"--intrinsics {given!r}: values must be finite")
    for name, value in zip(("fx", "fy") if len(out) == 4 else ("f",), out):
        if not value > 0:
            raise InputError(None, f"--intrinsics {given!r}: focal length {name} = {value:g} must be positive")
    return out


def parse_intrinsics(text: str) -> tuple[float, ...]:
    """``"1500"`` -> ``(1500.0,)``, ``"1500,1490,960,540"`` -> ``(fx, fy, cx, cy)`` (source pixels)."""
    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise InputError(None, f"--intrinsics {text!r}: expected numbers f or fx,fy,cx,cy (pixels)") from None
    return check_intrinsics(values, text)


def default_size(src_size: tuple[int, int]) -> tuple[int, int]:
    """``DEFAULT_SIZE`` in the orientation of a source of ``src_size`` (width, height): portrait if taller."""
    w, h = DEFAULT_SIZE
    return (h, w) if src_size[1] > src_size[0] else (w, h)


def crop_box(w: int, h: int, width: int, height: int, mode: str) -> tuple[int, int, int, int]:
    """``(x0, y0, cw, ch)``: the part of a ``w`` x ``h`` image that :func:`fit_image` resizes to the output."""
    if mode == "crop":
        target = width / height
        if w / h > target:  # too wide
            cw = max(1, int(round(h * target)))
            return (w - cw) // 2, 0, cw, h
        if w / h < target:
            ch = max(1, int(round(w / target)))
            return 0, (h - ch) // 2, w, ch
    return 0, 0, w, h


def fitted_intrinsics(values: tuple[float, ...], src_size: tuple[int, int], width: int, height: int,
                      mode: str, source: Path | None = None) -> Intrinsics:
    """The ``PINHOLE`` camera of the output images for a source camera ``values`` (``(f,)`` or
    ``(fx, fy, cx, cy)`` in source pixels) after :func:`fit_image`'s crop and resize."""
    w, h = src_size
    where = f"the {w}x{h} source" + (f" {source.name}" if source is not None else "")
    if w <= 0 or h <= 0:
        raise InputError(source, "--intrinsics: the source does not say its image size, so the camera cannot be "
                                 "scaled to the output")
    fx, fy, cx, cy = (values[0], values[0], w / 2.0, h / 2.0) if len(values) == 1 else values
    for name, value, limit in (("cx", cx, w), ("cy", cy, h)):
        if not 0 <= value <= limit:
            raise InputError(None, f"--intrinsics: principal point {name} = {value:g} is outside {where} "
                                   f"(0..{limit} pixels)")
    x0, y0, cw, ch = crop_box(w, h, width, height, mode)
    sx, sy = width / cw, height / ch
    return Intrinsics.pinhole(fx=fx * sx, fy=fy * sy, cx=(cx - x0) * sx, cy=(cy - y0) * sy, width=width,
                              height=height)


def fit_image(image: np.ndarray, width: int, height: int, mode: str) -> np.ndarray:
    """Resize an (H, W, 3) image to ``width`` x ``height`` (centre-cropping first in ``crop`` mode)."""
    import cv2

    h, w = image.shape[:2]
    if (w, h) == (width, height):
        return image
    x0, y0, cw, ch = crop_box(w, h, width, height, mode)
    image = image[y0:y0 + ch, x0:x0 + cw]
    shrink = image.shape[1] > width or image.shape[0] > height
    return cv2.resize(np.ascontiguousarray(image), (width, height),
                      interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def file_fingerprint(path: Path) -> str:
    """sha256 of a file's size, first and last MiB: cheap identity for resuming."""
    h = hashlib.sha256()
    size = path.stat().st_size
    h.update(str(size).encode())
    with open(path, "rb") as handle:
        h.update(handle.read(1 << 20))
        if size > 1 << 20:
            handle.seek(max(size - (1 << 20), 1 << 20))
            h.update(handle.read())
    return h.hexdigest()[:16]


def natural_key(name: str) -> list[Any]:
    """Sort key that puts ``frame_2`` before ``frame_10``."""
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", name)]


# -- sources --------------------------------------------------------------------
@dataclass(kw_only=True)
class SourceFrame:
    timestamp: float
    image: np.ndarray | None = None  # RGB at the target size, or ...
    file: Path | None = None  # ... a file to copy as it is
    pts: int | None = None


class VideoSource:
    """A video file decoded with PyAV (ffmpeg)."""

    kind = "video"

    def __init__(self, path: Path, config: IngestConfig):
        import av

        self.path, self.config = path, config
        container = self._open()
        try:
            stream = container.streams.video[0]
            self.time_base = Fraction(stream.time_base)
            self.start_pts = int(stream.start_time or 0)
            rate = stream.average_rate or stream.guessed_rate
            self.rate = float(rate) if rate else None
            if stream.codec_context is None:
                raise self._no_decoder()
            self.codec = stream.codec_context.name
            self.src_size = (int(stream.codec_context.width or 0), int(stream.codec_context.height or 0))
            if stream.duration:
                self.src_duration: float | None = float(stream.duration * self.time_base)
            elif container.duration:
                self.src_duration = container.duration / av.time_base
            else:
                self.src_duration = None
            self.src_frames = int(stream.frames or 0) or None
        finally:
            container.close()
        if self.src_duration is not None and config.start >= self.src_duration:
            raise InputError(path, f"--start {config.start:g} s is past the end of the video "
                                   f"({self.src_duration:.2f} s)")
        # half a source frame: a grid time takes the nearest frame
        self.eps = 0.5 / self.rate if self.rate else 1e-3

    def _open(self):
        import av

        try:
            container = av.open(str(self.path))
        except av.error.FFmpegError as exc:
            raise InputError(self.path, f"cannot open video: {exc.strerror or exc} (corrupt, truncated, "
                                        "or not a video file)") from None
        if not container.streams.video:
            container.close()
            raise InputError(self.path, "has no video stream")
        return container

    def _no_decoder(self) -> InputError:
        import av

        version = ".".join(str(v) for v in av.library_versions.get("libavcodec", ()))
        return InputError(self.path, f"no decoder for its video codec in this ffmpeg build (PyAV {av.__version__}, "
                                     f"libavcodec {version}); re-encode it (e.g. 'ffmpeg -i {self.path.name} -c:v "
                                     "libx264 out.mp4') or install a PyAV whose ffmpeg has the codec")

    def describe(self) -> dict[str, Any]:
        return {"codec": self.codec, "width": self.src_size[0], "height": self.src_size[1],
                "rate": self.rate, "duration": self.src_duration, "frames": self.src_frames,
                "time_base": str(self.time_base)}

    def expected_count(self) -> int | None:
        cfg = self.config
        end = min(cfg.end, self.src_duration) if self.src_duration is not None else cfg.end
        if not np.isfinite(end):
            return cfg.max_frames
        if cfg.fps is None:
            n = int(round((end - cfg.start) * self.rate)) if self.rate else None
        else:
            n = int(np.ceil((end - cfg.start) * cfg.fps - 1e-9))
        return n if cfg.max_frames is None or n is None else min(n, cfg.max_frames)

    def _grid(self, k: int) -> float:
        return self.config.start + k / self.config.fps

    def _next_k(self, t: float) -> int:
        """Index of the first grid time after frame time ``t`` (+ eps)."""
        k = max(0, int(np.floor((t + self.eps - self.config.start) * self.config.fps)))
        while self._grid(k) <= t + self.eps:
            k += 1
        while k > 0 and self._grid(k - 1) > t + self.eps:
            k -= 1
        return k

    def frames(self, done: int, last_time: float | None) -> Iterator[SourceFrame]:
        """Chosen frames after the ``done`` already ingested (the last at ``last_time``)."""
        import av

        cfg = self.config
        wanted_from = cfg.start - self.eps if last_time is None else last_time
        k = 0 if last_time is None or cfg.fps is None else self._next_k(last_time)
        count = done
        for attempt in ("seek", "from-start"):
            container = self._open()
            stream = container.streams.video[0]
            stream.thread_type = "AUTO"  # frame/slice threads: same pictures, faster
            seeked = attempt == "seek" and wanted_from > 1.0
            if seeked:
                container.seek(self.start_pts + int(wanted_from / self.time_base), stream=stream, backward=True)
            first, last_decoded = True, None
            try:
                for frame in container.decode(stream):
                    if frame.pts is None:
                        raise InputError(self.path, "a decoded frame has no timestamp (PTS)")
                    t = float((frame.pts - self.start_pts) * self.time_base)
                    if first:
                        first = False
                        if seeked and t > wanted_from + self.eps:
                            break  # the seek overshot: decode from the start instead
                    last_decoded = t
                    if last_time is not None and t <= last_time + 1e-9:
                        continue
                    if t < cfg.start - self.eps:
                        continue
                    if cfg.max_frames is not None and count >= cfg.max_frames:
                        return
                    if cfg.fps is None:
                        if t >= cfg.end:
                            return
                    else:
                        if self._grid(k) >= cfg.end - 1e-9:
                            return
                        if t + self.eps < self._grid(k):
                            continue
                        k = self._next_k(t)
                    image = frame.to_ndarray(format="rgb24")
                    yield SourceFrame(timestamp=t, pts=int(frame.pts),
                                      image=fit_image(image, cfg.width, cfg.height, cfg.resize))
                    count += 1
                    last_time = t
                else:
                    self._check_complete(last_decoded, count)
                    return
            except av.error.DecoderNotFoundError:
                raise self._no_decoder() from None
            except av.error.FFmpegError as exc:
                where = "" if last_decoded is None else f" after t={last_decoded:.3f} s"
                raise InputError(self.path, f"corrupt or truncated video data{where}: "
                                            f"{exc.strerror or exc}") from None
            finally:
                container.close()
            if not seeked:
                return

    def _check_complete(self, last_decoded: float | None, count: int) -> None:
        """A stream that ends well before its header's duration is a truncated file."""
        if last_decoded is None:
            raise InputError(self.path, "no frame could be decoded (corrupt or truncated video)")
        if self.src_duration is None:
            return
        period = 1.0 / self.rate if self.rate else 0.0
        needed = min(self.config.end, self.src_duration)
        if last_decoded + period < needed - max(3 * period, 0.25):
            raise InputError(self.path, f"video data ends at {last_decoded + period:.2f} s but the file says it lasts "
                                        f"{self.src_duration:.2f} s (truncated file?)")


class FolderSource:
    """A folder of images, in natural name order; all must be images of one size."""

    kind = "images"

    def __init__(self, path: Path, config: IngestConfig):
        from PIL import Image, UnidentifiedImageError

        if config.fps is None:
            config = replace(config, fps=DEFAULT_FOLDER_FPS)
        self.path, self.config = path, config
        entries = sorted((p for p in path.iterdir() if not p.name.startswith(".")), key=lambda p: natural_key(p.name))
        files = []
        size = None
        for entry in entries:
            if entry.is_dir():
                raise InputError(entry, "a folder inside an image folder (expected only image files)")
            if entry.suffix.lower() not in IMAGE_SUFFIXES:
                raise InputError(entry, f"not an image file (expected {', '.join(IMAGE_SUFFIXES)}); "
                                        "remove it from the image folder")
            try:
                with Image.open(entry) as im:
                    this = im.size
            except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
                raise InputError(entry, f"unreadable or corrupt image ({exc})") from None
            if size is None:
                size, first = this, entry
            elif this != size:
                raise InputError(entry, f"image is {this[0]}x{this[1]} but {first.name} is {size[0]}x{size[1]}: "
                                        "all images in a folder must have one size")
            files.append(entry)
        if not files:
            raise InputError(path, "no image files in the folder")
        self.files, self.src_size = files, size
        times = np.arange(len(files)) / config.fps
        keep = (times >= config.start - 1e-9) & (times < config.end - 1e-9)
        self.selected = [(float(times[i]), files[i]) for i in np.nonzero(keep)[0]]
        if config.max_frames is not None:
            self.selected = self.selected[:config.max_frames]
        if not self.selected:
            raise InputError(path, f"no images between --start {config.start:g} s and the end of the selection")

    def describe(self) -> dict[str, Any]:
        return {"images": len(self.files), "width": self.src_size[0], "height": self.src_size[1]}

    def expected_count(self) -> int:
        return len(self.selected)

    def frames(self, done: int, last_time: float | None) -> Iterator[SourceFrame]:
        from PIL import Image

        cfg = self.config
        for t, file in self.selected[done:]:
            try:
                with Image.open(file) as im:
                    image = np.asarray(im.convert("RGB"))
            except (OSError, SyntaxError, ValueError) as exc:
                raise InputError(file, f"unreadable or corrupt image ({exc})") from None
            if (image.shape[1], image.shape[0]) == (cfg.width, cfg.height):
                yield SourceFrame(timestamp=t, file=file)
            else:
                yield SourceFrame(timestamp=t, image=fit_image(image, cfg.width, cfg.height, cfg.resize))


def folder_fingerprint(path: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(path.iterdir()):
        if p.is_file():
            h.update(f"{p.name}:{p.stat().st_size};".encode())
    return h.hexdigest()[:16]


# -- the resumable work folder ------------------------------------------------------
class _Work:
    """``.<out>.ingest/``: params.json, journal.jsonl and frames/ of an ingest in progress."""

    def __init__(self, out: Path, params: dict[str, Any]):
        self.root = out.parent / f".{out.name}.ingest"
        self.frames: list[dict[str, Any]] = []
        params_file = self.root / "params.json"
        same = False
        if params_file.is_file():
            try:
                same = json.loads(params_file.read_text()) == params
            except (OSError, json.JSONDecodeError):
                same = False
        if not same:
            shutil.rmtree(self.root, ignore_errors=True)
            (self.root / "frames").mkdir(parents=True)
            atomic_write_json(params_file, params)
        else:
            self._read_journal()
        self._journal = open(self.root / "journal.jsonl", "a")

    def _read_journal(self) -> None:
        journal = self.root / "journal.jsonl"
        lines = journal.read_text().splitlines(keepends=True) if journal.is_file() else []
        good = 0
        for line in lines:
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                break
            if not line.endswith("\n") or row.get("i") != len(self.frames) or \
                    not (self.root / row["file"]).is_file():
                break
            self.frames.append(row)
            good += len(line)
        with open(journal, "a") as handle:  # drop a torn last line
            handle.truncate(good)

    @property
    def last_time(self) -> float | None:
        return self.frames[-1]["t"] if self.frames else None

    def add(self, frame: SourceFrame, image_format: str) -> None:
        import cv2

        index = len(self.frames)
        if frame.file is not None:
            rel = f"frames/{index:06d}{frame.file.suffix.lower()}"
            tmp = self.root / f"{rel}.tmp"
            shutil.copyfile(frame.file, tmp)
        else:
            rel = f"frames/{index:06d}.{image_format}"
            tmp = self.root / f"frames/{index:06d}.tmp.{image_format}"
            if not cv2.imwrite(str(tmp), np.ascontiguousarray(frame.image[:, :, ::-1])):
                raise OSError(f"cannot write {tmp}")
        os.replace(tmp, self.root / rel)
        row = {"i": index, "t": frame.timestamp, "file": rel}
        if frame.pts is not None:
            row["pts"] = frame.pts
        self._journal.write(json.dumps(row) + "\n")
        self._journal.flush()
        os.fsync(self._journal.fileno())
        self.frames.append(row)

    def close(self) -> None:
        self._journal.close()

    def remove(self) -> None:
        self.close()
        shutil.rmtree(self.root, ignore_errors=True)


def ingest(source: str | Path, out: str | Path, config: IngestConfig, progress: Progress = null_progress,
           overwrite: bool = False, extra: dict[str, Any] | None = None) -> Sequence:
    """Ingest a video file or an image folder ``source`` into the sequence folder ``out``."""
    source, out = Path(source), Path(out)
    if not source.exists():
        raise InputError(source, "no such video file or image folder")
    fps_assumed = source.is_dir() and config.fps is None
    if fps_assumed:
        config = replace(config, fps=DEFAULT_FOLDER_FPS)
    src: VideoSource | FolderSource = FolderSource(source, config) if source.is_dir() else VideoSource(source, config)
    if config.width is None:
        width, height = default_size(src.src_size)
        config = replace(config, width=width, height=height)
    src.config = config
    camera = None if config.intrinsics is None else \
        fitted_intrinsics(config.intrinsics, src.src_size, config.width, config.height, config.resize, source)
    settings = asdict(config)
    if config.intrinsics is None:
        del settings["intrinsics"]  # the params of sequences ingested before the key existed
    params = {"format": INGEST_FORMAT, "kind": src.kind, "source": str(source.resolve()),
              "fingerprint": folder_fingerprint(source) if source.is_dir() else file_fingerprint(source),
              "config": settings}
    if extra:
        params["extra"] = extra
    existing = out / "sequence.json"
    if existing.is_file():
        try:
            old = json.loads(existing.read_text()).get("extra", {}).get("ingest", {}).get("params")
        except (OSError, json.JSONDecodeError):
            old = None
        if old == json.loads(json.dumps(params)):
            shutil.rmtree(out.parent / f".{out.name}.ingest", ignore_errors=True)  # left by a crash after finishing
            seq = Sequence.load(out, check="none")
            progress("ingest", len(seq), len(seq), note="already ingested")
            return seq
        if not overwrite:
            raise InputError(out, "already holds a sequence made from other input or settings (use --overwrite)")
    elif out.exists() and any(out.iterdir()) and not overwrite:
        raise InputError(out, "output folder exists and is not a sequence folder (use --overwrite)")
    work = _Work(out, params)
    total = src.expected_count()
    resumed = len(work.frames)
    try:
        progress("ingest", resumed, total, resumed=resumed)
        for frame in src.frames(resumed, work.last_time):
            work.add(frame, config.image_format)
            progress("ingest", len(work.frames), total)
    finally:
        work.close()
    if not work.frames:
        raise InputError(source, f"no frames between {config.start:g} s and {config.end:g} s")
    info = {"params": params, "source_info": src.describe(), "frame_pts": [r.get("pts") for r in work.frames]}
    if src.kind == "images":
        info["source_files"] = [f.name for _, f in src.selected]
        del info["frame_pts"]
    out_extra: dict[str, Any] = {"ingest": info}
    if fps_assumed:
        out_extra["fps_source"] = f"assumed ({DEFAULT_FOLDER_FPS:g} fps: an image folder given without --fps)"
    if camera is not None:
        out_extra["intrinsics_source"] = "user (--intrinsics, scaled from the source's pixels)"
        out_extra["source_intrinsics"] = {"width": src.src_size[0], "height": src.src_size[1],
                                          "params": list(config.intrinsics)}
    if extra:
        out_extra.update(extra)
    writer = SequenceWriter(out, name=config.name or out.name, source=str(source), fps=config.fps or src.rate or 0.0,
                            width=config.width, height=config.height, intrinsics=camera, extra=out_extra,
                            overwrite=True)
    try:
        for row in work.frames:
            writer.add_frame(timestamp=row["t"], image_file=work.root / row["file"])
        seq = writer.close()
    except BaseException:
        writer.abort()
        raise
    work.remove()
    progress("ingest", len(seq), len(seq), frames=len(seq))
    return seq
