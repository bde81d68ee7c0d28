"""``wildbench datasets fetch NAME``: a manifest video, downloaded (or given) and ingested into the cache."""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from wildbench.errors import InputError
from wildbench.ingest.core import IngestConfig, ingest
from wildbench.ingest.manifest import ManifestEntry, get_entry, sequence_folder
from wildbench.progress import Progress, null_progress
from wildbench.sequence import Sequence

#: yt-dlp format: best video-only stream up to 1080p (no ffmpeg merge needed), else the best single file.
YTDLP_FORMAT = "bv*[height<=1080][ext=mp4]/bv*[height<=1080]/b[height<=1080]/b"


@dataclass(kw_only=True)
class FetchResult:
    sequence: Sequence
    video: Path
    warnings: list[str] = field(default_factory=list)


def videos_dir() -> Path:
    from wildbench.datasets import cache_dir

    return cache_dir() / "videos"


def _how_by_hand(entry: ManifestEntry) -> str:
    return (f"download {entry.url} yourself (any tool, best quality up to 1080p) and run "
            f"'wildbench datasets fetch {entry.name} --from-file VIDEO'")


def download(entry: ManifestEntry, progress: Progress = null_progress) -> Path:
    """Download the entry's video with yt-dlp (Python module or executable) into the cache."""
    target_dir = videos_dir()
    existing = sorted(target_dir.glob(f"{entry.youtube_id}.*")) if target_dir.is_dir() else []
    existing = [p for p in existing if p.suffix not in (".part", ".ytdl")]
    if existing:
        return existing[0]
    target_dir.mkdir(parents=True, exist_ok=True)
    template = str(target_dir / f"{entry.youtube_id}.%(ext)s")
    url = f"https://www.youtube.com/watch?v={entry.youtube_id}"
    progress("download", 0, None, url=url)
    try:
        import yt_dlp  # type: ignore[import-not-found]
    except ImportError:
        yt_dlp = None
    try:
        if yt_dlp is not None:
            with yt_dlp.YoutubeDL({"format": YTDLP_FORMAT, "outtmpl": template, "quiet": True,
                                   "noprogress": True, "noplaylist": True}) as ydl:
                ydl.download([url])
        elif shutil.which("yt-dlp"):
            subprocess.run(["yt-dlp", "-f", YTDLP_FORMAT, "-o", template, "--no-playlist", url],
                           check=True, capture_output=True, text=True, timeout=3600)
        else:
            raise InputError(None, f"cannot download {entry.name}: yt-dlp is not installed "
                                   f"('pip install yt-dlp'); or {_how_by_hand(entry)}")
    except InputError:
        raise
    except Exception as exc:  # network down, video gone, yt-dlp error: all end the same way
        detail = getattr(exc, "stderr", None) or str(exc)
        detail = " ".join(str(detail).split())[-300:]
        raise InputError(None, f"cannot download {url} ({detail}); the network may be unreachable: "
                               f"{_how_by_hand(entry)}") from None
    found = [p for p in sorted(target_dir.glob(f"{entry.youtube_id}.*")) if p.suffix not in (".part", ".ytdl")]
    if not found:
        raise InputError(target_dir, f"yt-dlp finished but wrote no video for {entry.youtube_id}; "
                                     f"{_how_by_hand(entry)}")
    return found[0]


def fetch(name: str, *, from_file: str | Path | None = None, start: float | None = None,
          out: str | Path | None = None, progress: Progress = null_progress,
          overwrite: bool = False) -> FetchResult:
    """Ingest manifest entry ``name`` (downloading it unless ``from_file``) with its manifest settings.

    ``start`` overrides the manifest's start offset; where the paper gives none
    and no ``start`` is passed, the clip starts at 0 s and a warning says so.
    """
    entry = get_entry(name)
    warnings: list[str] = []
    if from_file is not None:
        video = Path(from_file).expanduser()
        if not video.is_file():
            raise InputError(video, "--from-file: no such video file")
    else:
        video = download(entry, progress)
    if start is None:
        if entry.start_known:
            start = entry.start_s
        else:
            start = 0.0
            warnings.append(f"the paper gives no start offset for {name} (it cut a preview section by hand): "
                            "starting at 0 s; pass --start SECONDS to choose one")
    config = IngestConfig(fps=entry.fps, width=entry.width, height=entry.height, start=float(start),
                          duration=entry.duration_s + 0.5 / entry.fps, max_frames=entry.expected_frames, name=name)
    extra = {"manifest": {"name": name, "url": entry.url, "start_s": float(start),
                          "start_from": "manifest" if entry.start_known and start == entry.start_s else
                          ("assumed 0" if not entry.start_known and start == 0.0 else "user"),
                          "expected_frames": entry.expected_frames}}
    seq = ingest(video, Path(out) if out else sequence_folder(name), config, progress, overwrite=overwrite,
                 extra=extra)
    if len(seq) != entry.expected_frames:
        warnings.append(f"{len(seq)} frames ingested, the paper's Table II has {entry.expected_frames} "
                        "(a different cut or a shorter video)")
    return FetchResult(sequence=seq, video=video, warnings=warnings)
