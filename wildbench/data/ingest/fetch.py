"""``wildbench datasets fetch NAME``: a manifest video, downloaded (or given) and ingested into the cache.

An entry with a ``[gps]`` table gets its GPS track too: a local file is read where the entry says, a URL
downloaded into ``<cache>/gps/``; the track is read and checked before any frame is ingested and attached
afterwards by :func:`wildbench.data.ingest.gps.attach_gps`, as ``datasets ingest --gps`` does.
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

from wildbench.core.errors import InputError
from wildbench.core.gps import FrameGps
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import Sequence
from wildbench.data.ingest.core import IngestConfig, ingest
from wildbench.data.ingest.gps import DEFAULT_MAX_GAP_S, GpsTrack, attach_gps, read_track
from wildbench.data.ingest.manifest import ManifestEntry, get_entry, sequence_folder

#: yt-dlp format: best video-only stream up to 1080p (no ffmpeg merge needed), else the best single file.
YTDLP_FORMAT = "bv*[height<=1080][ext=mp4]/bv*[height<=1080]/b[height<=1080]/b"


@dataclass(kw_only=True)
class FetchResult:
    sequence: Sequence
    video: Path
    warnings: list[str] = field(default_factory=list)
    #: The frames' GPS positions and the track they came from, when the entry has a ``[gps]`` table.
    gps: FrameGps | None = None
    gps_track: GpsTrack | None = None


def videos_dir() -> Path:
    from wildbench.data.datasets import cache_dir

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


def gps_dir() -> Path:
    from wildbench.data.datasets import cache_dir

    return cache_dir() / "gps"


def _gps_where(entry: ManifestEntry) -> str:
    return f"manifest entry {entry.name!r}, gps.source {entry.gps.source!r}"


def download_track(entry: ManifestEntry, progress: Progress = null_progress) -> Path:
    """The entry's GPS track URL downloaded into ``<cache>/gps/<name>.<format>`` (kept for later fetches)."""
    import urllib.request

    target = gps_dir() / f"{entry.name}.{entry.gps.format}"
    if target.is_file():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    stage = target.with_name(f".{target.name}.part")
    progress("download", 0, None, url=entry.gps.source)
    try:
        with urllib.request.urlopen(entry.gps.source, timeout=60) as response:
            stage.write_bytes(response.read())
    except Exception as exc:  # no network, 404, TLS, timeout: all end the same way
        stage.unlink(missing_ok=True)
        raise InputError(entry.path, f"{_gps_where(entry)}: cannot download ({' '.join(str(exc).split())[-200:]}); "
                                     f"the network may be unreachable: save the track as {target} and fetch again, "
                                     "or fetch with --no-gps") from None
    stage.replace(target)
    return target


def manifest_track(entry: ManifestEntry, progress: Progress = null_progress) -> GpsTrack:
    """The entry's GPS track, read and checked (a URL downloaded first); errors name the manifest file and
    entry."""
    if entry.gps.is_url:
        path = download_track(entry, progress)
    else:
        path = entry.gps.local_path()
        if not path.is_file():
            raise InputError(entry.path, f"{_gps_where(entry)}: no such GPS track file {path}"
                                         + (" (a relative path is relative to the entry's file)"
                                            if not Path(entry.gps.source).expanduser().is_absolute() else ""))
    try:
        return read_track(path)
    except InputError as exc:
        raise InputError(entry.path, f"{_gps_where(entry)}: {exc}") from None


def fetch(name: str, *, from_file: str | Path | None = None, start: float | None = None,
          out: str | Path | None = None, progress: Progress = null_progress,
          overwrite: bool = False, gps: bool = True) -> FetchResult:
    """Ingest manifest entry ``name`` (downloading it unless ``from_file``) with its manifest settings.

    ``start`` overrides the manifest's start offset; where the paper gives none
    and no ``start`` is passed, the clip starts at 0 s and a warning says so.
    An entry's GPS track (``[gps]``) is attached unless ``gps`` is False.
    """
    entry = get_entry(name)
    warnings: list[str] = []
    track = manifest_track(entry, progress) if gps and entry.gps is not None else None  # before any frame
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
    frame_gps = None
    if track is not None:
        source = entry.gps.source if entry.gps.is_url else str(entry.gps.local_path())
        try:
            frame_gps = attach_gps(seq.root, track, offset_s=entry.gps.offset_s, accuracy_m=entry.gps.accuracy_m,
                                   max_gap_s=DEFAULT_MAX_GAP_S if entry.gps.max_gap_s is None
                                   else entry.gps.max_gap_s, source=source)
        except InputError as exc:
            raise InputError(entry.path, f"{_gps_where(entry)}: {exc} (the frames are ingested, without GPS)") \
                from None
        if len(frame_gps) < len(seq):
            warnings.append(f"GPS for {len(frame_gps)} of {len(seq)} frames: the track does not cover the rest "
                            f"(gps.offset_s {entry.gps.offset_s:g})")
        seq = Sequence.load(seq.root, check="none")
    return FetchResult(sequence=seq, video=video, warnings=warnings, gps=frame_gps, gps_track=track)
