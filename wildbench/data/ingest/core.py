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

The settings and the fitting of a frame to the output size are in :mod:`.config`, the video and folder
sources in :mod:`.sources`; this module is the resumable ingest itself.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np

from wildbench.core.errors import InputError
from wildbench.core.fsutil import atomic_write_json
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import Sequence, SequenceWriter
from wildbench.data.ingest.config import (DEFAULT_FOLDER_FPS, DEFAULT_SIZE, IMAGE_SUFFIXES, INGEST_FORMAT,
                                          RESIZE_MODES, IngestConfig, check_intrinsics, crop_box, default_size,
                                          file_fingerprint, fit_image, fitted_intrinsics, natural_key,
                                          parse_intrinsics, parse_size)
from wildbench.data.ingest.sources import FolderSource, SourceFrame, VideoSource, folder_fingerprint

__all__ = ["DEFAULT_FOLDER_FPS", "DEFAULT_SIZE", "IMAGE_SUFFIXES", "INGEST_FORMAT", "RESIZE_MODES", "FolderSource",
           "IngestConfig", "SourceFrame", "VideoSource", "check_intrinsics", "crop_box", "default_size",
           "file_fingerprint", "fit_image", "fitted_intrinsics", "folder_fingerprint", "ingest", "natural_key",
           "parse_intrinsics", "parse_size"]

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
