"""``wildbench datasets ingest | fetch | import | manifest``: real data into sequence folders."""

from __future__ import annotations

import json
from pathlib import Path

import click

from wildbench.core.fsutil import check_writable
from wildbench.core.progress import PrintProgress


def gps_options(command):
    """``--gps TRACK``, ``--gps-offset``, ``--gps-accuracy``, ``--gps-max-gap`` (see :mod:`wildbench.data.ingest.gps`)."""
    options = [
        click.option("--gps", "gps", type=click.Path(path_type=Path), default=None, metavar="TRACK.gpx|TRACK.csv",
                     help="GPS track of the video: stored with the sequence as gps.csv (per-frame ENU metres, "
                          "origin at the first fix) for the gps_ate_m metric. CSV: a header with time (ISO 8601 "
                          "or seconds), lat, lon and optionally ele/alt."),
        click.option("--gps-offset", "gps_offset", type=float, default=None, metavar="SECONDS",
                     help="Track time of frame 0, in seconds after the track's first fix (default 0: the first "
                          "fix is frame 0's time; negative when the video started before the track)."),
        click.option("--gps-accuracy", "gps_accuracy", type=float, default=None, metavar="METRES",
                     help="The track's stated accuracy (recorded, reported as gps_accuracy_m)."),
        click.option("--gps-max-gap", "gps_max_gap", type=float, default=None, metavar="SECONDS",
                     help="Frames between fixes further apart than this get no GPS (default: 10)."),
    ]
    for option in reversed(options):
        command = option(command)
    return command


def read_gps_options(gps: Path | None, offset: float | None, accuracy: float | None, max_gap: float | None):
    """The parsed track and its settings, checked before any work starts (None without ``--gps``)."""
    from wildbench.core.errors import InputError
    from wildbench.data.ingest.gps import DEFAULT_MAX_GAP_S, check_gps_options, read_track

    if gps is None:
        given = [flag for flag, value in (("--gps-offset", offset), ("--gps-accuracy", accuracy),
                                          ("--gps-max-gap", max_gap)) if value is not None]
        if given:
            raise InputError(None, f"{given[0]} needs --gps TRACK")
        return None
    settings = {"offset_s": 0.0 if offset is None else offset, "accuracy_m": accuracy,
                "max_gap_s": DEFAULT_MAX_GAP_S if max_gap is None else max_gap}
    check_gps_options(**settings)
    return read_track(gps), settings


def attach_and_report(root: Path, gps_input) -> None:
    """Attach a track read by :func:`read_gps_options` to the sequence folder ``root`` and print one line."""
    from wildbench.data.ingest.gps import attach_gps

    track, settings = gps_input
    gps = attach_gps(root, track, **settings)
    accuracy = settings["accuracy_m"]
    click.echo(f"{root}: GPS for {len(gps)} frames from {track.path} ({len(track)} fixes over "
               f"{track.duration:.1f} s, offset {settings['offset_s']:g} s"
               + ("" if accuracy is None else f", accuracy {accuracy:g} m") + f", path {gps.path_length():.1f} m)")


@click.command("ingest")
@click.argument("source", type=click.Path(path_type=Path))
@click.option("--fps", type=float, default=None,
              help="Video: frames per second to extract (default: every frame). Image folder: the rate of its "
                   "images (default: 30, assumed, and recorded as assumed).")
@click.option("--size", "size", default=None,
              help="Output size WIDTHxHEIGHT (default: 512x288, or 288x512 for a portrait source).")
@click.option("--intrinsics", default=None, metavar="FX,FY,CX,CY|F",
              help="Known pinhole camera of the source in its pixels (F: principal point at the image centre); "
                   "scaled to the output size and recorded, so reconstructors do not self-calibrate.")
@click.option("--start", type=float, default=0.0, show_default=True, help="Seconds into the source to start.")
@click.option("--duration", type=float, default=None, help="Seconds of source to take (default: to the end).")
@click.option("--max-frames", type=int, default=None, help="Stop after this many frames.")
@click.option("--resize", type=click.Choice(["crop", "stretch"]), default="crop", show_default=True,
              help="crop: centre-crop to the output aspect ratio first; stretch: resize only.")
@click.option("--image-format", type=click.Choice(["png", "jpg"]), default="png", show_default=True)
@click.option("--name", default=None, help="Sequence name (default: the output folder's name).")
@click.option("--out", "out", type=click.Path(path_type=Path), required=True, help="Sequence folder to write.")
@click.option("--overwrite", is_flag=True, help="Replace an existing, different sequence folder.")
@gps_options
def ingest_command(source: Path, fps: float | None, size: str | None, intrinsics: str | None, start: float,
                   duration: float | None, max_frames: int | None, resize: str, image_format: str, name: str | None,
                   out: Path, overwrite: bool, gps: Path | None = None, gps_offset: float | None = None,
                   gps_accuracy: float | None = None, gps_max_gap: float | None = None) -> None:
    """Turn a video file (exact PTS timestamps) or a folder of images into a sequence folder.

    Resumable: an interrupted ingest restarted with the same arguments continues where it
    stopped; re-running a finished one does nothing (but for --gps, which is matched again).
    """
    from wildbench.data.ingest.core import DEFAULT_FOLDER_FPS, IngestConfig, ingest, parse_intrinsics, parse_size

    check_writable(out)
    gps_input = read_gps_options(gps, gps_offset, gps_accuracy, gps_max_gap)
    width, height = parse_size(size) if size is not None else (None, None)
    camera = parse_intrinsics(intrinsics) if intrinsics is not None else None
    config = IngestConfig(fps=fps, width=width, height=height, start=start, duration=duration,
                          max_frames=max_frames, resize=resize, image_format=image_format, name=name,
                          intrinsics=camera)
    if fps is None and source.is_dir():
        click.echo(f"warning: {source}: an image folder without --fps: assumed {DEFAULT_FOLDER_FPS:g} fps "
                   f"(image i at i / {DEFAULT_FOLDER_FPS:g} s), recorded as assumed in sequence.json", err=True)
    seq = ingest(source, out, config, PrintProgress(), overwrite=overwrite)
    camera_text = "" if seq.intrinsics is None else \
        ", intrinsics " + ",".join(f"{v:.6g}" for v in seq.intrinsics.params)
    click.echo(f"{out}: {len(seq)} frames, {seq.width}x{seq.height}, "
               f"t = {seq.timestamps[0]:.3f} .. {seq.timestamps[-1]:.3f} s{camera_text}")
    if gps_input is not None:
        attach_and_report(out, gps_input)


@click.command("add-gps")
@click.argument("sequence", type=click.Path(path_type=Path))
@gps_options
def add_gps_command(sequence: Path, gps: Path | None, gps_offset: float | None, gps_accuracy: float | None,
                    gps_max_gap: float | None) -> None:
    """Attach a GPS track (--gps TRACK) to the existing sequence folder SEQUENCE (replacing any earlier one).

    The same as 'datasets ingest --gps' for a sequence made otherwise (datasets import, render).
    """
    from wildbench.core.errors import InputError
    from wildbench.core.sequence import Sequence

    if gps is None:
        raise InputError(None, "add-gps needs --gps TRACK.gpx|TRACK.csv")
    Sequence.load(sequence, check="none")
    attach_and_report(sequence, read_gps_options(gps, gps_offset, gps_accuracy, gps_max_gap))


@click.command("fetch")
@click.argument("name")
@click.option("--from-file", "from_file", type=click.Path(path_type=Path), default=None,
              help="Use this video file instead of downloading (when the network or yt-dlp is unavailable).")
@click.option("--start", type=float, default=None, help="Override the manifest's start offset (seconds).")
@click.option("--out", "out", type=click.Path(path_type=Path), default=None,
              help="Sequence folder (default: the dataset cache, so NAME works as a dataset name).")
@click.option("--overwrite", is_flag=True, help="Replace an existing, different sequence folder.")
@click.option("--no-gps", "no_gps", is_flag=True,
              help="Leave out the GPS track the manifest entry names ([gps]), e.g. when its URL is unreachable.")
def fetch_command(name: str, from_file: Path | None, start: float | None, out: Path | None, overwrite: bool,
                  no_gps: bool = False) -> None:
    """Download manifest entry NAME with yt-dlp (or take --from-file) and ingest it with its manifest settings.

    An entry with a [gps] table gets its GPS track attached as 'datasets ingest --gps' does.
    """
    from wildbench.data.ingest.fetch import fetch

    if out is not None:
        check_writable(out)
    result = fetch(name, from_file=from_file, start=start, out=out, progress=PrintProgress(), overwrite=overwrite,
                   gps=not no_gps)
    for warning in result.warnings:
        click.echo(f"warning: {warning}", err=True)
    click.echo(f"{result.sequence.root}: {len(result.sequence)} frames from {result.video}")
    if result.gps is not None:
        track, entry_gps = result.gps_track, result.sequence.info.extra["gps"]
        click.echo(f"{result.sequence.root}: GPS for {len(result.gps)} frames from {entry_gps['source']} "
                   f"({len(track)} fixes over {track.duration:.1f} s, offset {entry_gps['offset_s']:g} s"
                   + ("" if entry_gps["accuracy_m"] is None else f", accuracy {entry_gps['accuracy_m']:g} m")
                   + f", path {result.gps.path_length():.1f} m)")


@click.command("import")
@click.argument("format", type=click.Choice(["tum", "euroc", "kitti", "tartanair", "7scenes", "colmap",
                                            "nerfstudio"]))
@click.argument("path", type=click.Path(path_type=Path))
@click.option("--out", "out", type=click.Path(path_type=Path), required=True, help="Sequence folder to write.")
@click.option("--first", type=int, default=0, show_default=True, help="First frame index.")
@click.option("--stride", type=int, default=1, show_default=True, help="Keep every N-th frame.")
@click.option("--max-frames", type=int, default=None, help="At most this many frames.")
@click.option("--depth/--no-depth", default=True, show_default=True, help="Write depth/ when the dataset has it.")
@click.option("--undistort/--keep-distortion", default=None,
              help="Undistort to PINHOLE, or keep the distortion in the intrinsics "
                   "(default: TUM fr1/fr2 undistort, EuRoC keeps OPENCV).")
@click.option("--fps", type=float, default=None, help="Frame rate for formats without timestamps.")
@click.option("--camera", type=int, default=0, show_default=True, help="KITTI camera 0-3.")
@click.option("--images", type=click.Path(path_type=Path), default=None, help="COLMAP: the image folder.")
@click.option("--poses", type=click.Path(path_type=Path), default=None, help="KITTI: the poses file.")
@click.option("--name", default=None, help="Sequence name (default: the output folder's name).")
@click.option("--intrinsics", default=None, metavar="FX,FY,CX,CY",
              help="Record this pinhole camera instead of the dataset's (e.g. 525,525,320,240 for 7-Scenes colour).")
@click.option("--overwrite", is_flag=True, help="Replace an existing output folder.")
def import_command(format: str, path: Path, out: Path, first: int, stride: int, max_frames: int | None,
                   depth: bool, undistort: bool | None, fps: float | None, camera: int, images: Path | None,
                   poses: Path | None, name: str | None, intrinsics: str | None, overwrite: bool) -> None:
    """Read a dataset with ground truth into a sequence folder.

    FORMAT: tum, euroc, kitti, tartanair, 7scenes, colmap, nerfstudio (a NeRF / instant-ngp / nerfstudio
    transforms.json, or the folder that holds it).
    """
    from wildbench.core.errors import InputError
    from wildbench.data.ingest.readers import READERS, ReaderConfig

    check_writable(out)
    camera_params = None
    if intrinsics is not None:
        try:
            camera_params = tuple(float(v) for v in intrinsics.split(","))
        except ValueError:
            raise InputError(None, f"--intrinsics must be FX,FY,CX,CY, got {intrinsics!r}") from None
    config = ReaderConfig(first=first, stride=stride, max_frames=max_frames, depth=depth, undistort=undistort,
                          fps=fps, camera=camera, images=images, poses=poses, name=name, intrinsics=camera_params)
    seq = READERS[format](path, out, config, PrintProgress(), overwrite=overwrite)
    gt = seq.groundtruth()
    click.echo(f"{out}: {len(seq)} frames, {seq.width}x{seq.height}, "
               f"{0 if gt is None else len(gt)} ground-truth poses"
               + (", depth" if seq.has("depth") else ""))


@click.command("manifest")
@click.argument("name", required=False)
@click.option("--json", "as_json", is_flag=True, help="Print the entry (or all entries) as JSON.")
def manifest_command(name: str | None, as_json: bool) -> None:
    """List the paper's real-video sequences, or show one with its published numbers."""
    from wildbench.data.ingest.manifest import get_entry, load_manifest

    entries = [get_entry(name)] if name else list(load_manifest().values())
    if as_json:
        click.echo(json.dumps({e.name: e.raw for e in entries}, indent=2))
        return
    for entry in entries:
        click.echo(f"{entry.name}: {entry.describe()}")
        if name and entry.gps is not None:
            click.echo(f"  GPS track: {entry.gps.describe()}")
        if name:
            for method, row in entry.published["overall"].items():
                psnr = entry.published.get("psnr", {}).get(method)
                click.echo(f"  {method:<7} registered {row['registered']:>5}  models {row['models']}  "
                           f"breaks {row['breaks']:>2}  {row['minutes']:>4} min"
                           + (f"  PSNR avg {psnr['avg']} (min {psnr['min']}, max {psnr['max']})" if psnr else ""))


def register(datasets: click.Group) -> None:
    """Add the ingestion subcommands to ``wildbench datasets``."""
    for command in (ingest_command, add_gps_command, fetch_command, import_command, manifest_command):
        datasets.add_command(command)
