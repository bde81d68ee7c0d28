"""``wildbench datasets render PRESET ...``: render a synthetic ground-truth sequence (cached)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import click

from wildbench.core.config import parse_number, parse_size
from wildbench.core.errors import InputError


def check_writable(out: Path) -> None:
    """Raise :class:`InputError` unless ``out`` can be created or replaced."""
    parent = out.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if out.exists() and not out.is_dir():
        raise InputError(out, "--out exists and is not a folder")
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(out, f"--out is not writable ({parent} does not allow creating folders)")
    if out.is_dir() and any(out.iterdir()):
        import json

        try:
            generator = json.loads((out / "sequence.json").read_text()).get("extra", {}).get("generator")
        except (OSError, ValueError, AttributeError):
            generator = None
        if generator != "wildbench.synth":
            raise InputError(out, "--out is a non-empty folder that is not a synthetic sequence; refusing to replace it")


@click.command("render")
@click.argument("preset")
@click.option("--frames", default="300", show_default=True, help="number of frames (>= 2)")
@click.option("--size", default="512x288", show_default=True, help="image size WIDTHxHEIGHT")
@click.option("--fps", default="10", show_default=True, help="frames per second of the video timeline")
@click.option("--seed", default="0", show_default=True, help="seed of world, path and actors")
@click.option("--spp", default="4", show_default=True, help="samples per pixel")
@click.option("--fov", default="70", show_default=True, help="horizontal field of view, degrees")
@click.option("--gps", type=click.Choice(["none", "gpx", "csv"]), default="none", show_default=True,
              help="also a noisy 1 Hz GPS track of the path (gps_track.gpx|csv, matched to the frames as gps.csv)")
@click.option("--gps-noise", default="3", show_default=True, help="RMS 3D error of the GPS fixes, metres")
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="sequence folder to write (default: only the cache; its path is printed)")
@click.option("--force", is_flag=True, help="render again even when cached")
def render_command(preset: str, frames: str, size: str, fps: str, seed: str, spp: str, fov: str,
                   out: Path | None, force: bool, gps: str = "none", gps_noise: str = "3") -> None:
    """Render PRESET of the synthetic mitsuba world as a sequence folder with full ground truth.

    Presets: forward, rotation, crowd, textureless, loop, far, drone, tour, lookalike.
    Results are cached by (preset, seed, size, frames, fps, spp, fov, generator version).
    """
    from wildbench.core.progress import PrintProgress
    from wildbench.data.synth.generate import RenderConfig, cached_folder, copy_sequence, is_complete, render_cached

    width, height = parse_size(size, "--size", positive=True)
    config = RenderConfig(preset=preset, frames=parse_number(frames, int, "--frames"), width=width, height=height,
                          fps=parse_number(fps, float, "--fps"), seed=parse_number(seed, int, "--seed"),
                          spp=parse_number(spp, int, "--spp"), fov=parse_number(fov, float, "--fov"), gps=gps,
                          gps_noise_m=parse_number(gps_noise, float, "--gps-noise")).validate()
    if out is not None:
        out = out.expanduser().resolve()
        check_writable(out)
        if not force and is_complete(out, config):
            click.echo(f"up to date: {out}")
            return
    if force:
        shutil.rmtree(cached_folder(config), ignore_errors=True)
    cache = cached_folder(config)
    if not is_complete(cache, config):
        click.echo(estimate(config, cache.parent if out is None else out), err=True)
    progress = PrintProgress(prefix=f"{preset}: ")
    folder = render_cached(config, progress=progress)
    if out is not None and out != folder:
        copy_sequence(folder, out)
        folder = out
    click.echo(f"{config.spec()} -> {folder}")


def estimate(config, folder: Path) -> str:
    """The line printed before a render: frames, size and about how much disk it needs (and has)."""
    from wildbench.data.synth.generate import format_bytes

    text = (f"rendering {config.frames} frames of {config.width}x{config.height} at {config.spp} spp: about "
            f"{format_bytes(config.disk_bytes())} on disk; progress follows")
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    try:
        free = shutil.disk_usage(existing).free
    except OSError:
        return text
    if config.disk_bytes() > free:
        text += f" (warning: only {format_bytes(free)} free under {existing})"
    return text


def register(group: click.Group) -> None:
    group.add_command(render_command)
