"""Where ingested frames come from: a video file (PyAV) or a folder of images, frame by frame with timestamps."""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, replace
from fractions import Fraction
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from wildbench.core.errors import InputError
from wildbench.data.ingest.config import DEFAULT_FOLDER_FPS, IMAGE_SUFFIXES, IngestConfig, fit_image, natural_key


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
