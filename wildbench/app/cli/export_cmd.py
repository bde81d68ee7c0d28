"""``wildbench export nerfstudio RUN_DIR --out DIR``: run folders in other tools' formats."""

from __future__ import annotations

from pathlib import Path

import click

from wildbench.core.errors import InputError
from wildbench.core.fsutil import check_writable
from wildbench.data.datasets import resolve_sequence


@click.group("export")
def export_group() -> None:
    """Export a run folder for other tools."""


@export_group.command("nerfstudio")
@click.argument("run_dir", type=click.Path(path_type=Path))
@click.option("--out", "out", required=True, type=click.Path(path_type=Path), help="folder to write")
@click.option("--sequence", "sequence", default=None, help="sequence folder or name (default: the run's own)")
@click.option("--unregistered", type=click.Choice(["identity", "first", "skip"]), default="identity",
              show_default=True, help="pose of frames the largest model did not register (identity: the paper)")
@click.option("--segment-frames", type=int, default=None,
              help="write one folder per segment of N frames (the paper: 500) as OUT/segment_KKK")
@click.option("--symlink", is_flag=True, help="link the images instead of copying them")
def nerfstudio_command(run_dir: Path, out: Path, sequence: str | None, unregistered: str,
                       segment_frames: int | None, symlink: bool) -> None:
    """Write transforms.json (OpenGL camera-to-world) and images for nerfstudio.

    The paper's protocol (Nerfacto, 500-frame segments, every 8th frame held out):

    \b
      wildbench export nerfstudio RUN_DIR --out DIR --segment-frames 500
      ns-train nerfacto --data DIR/segment_000 nerfstudio-data --eval-mode interval --eval-interval 8
      ns-eval --load-config outputs/.../config.yml --output-path segment_000.json
    """
    from wildbench.data.export.nerfstudio import NS_TRAIN_COMMAND, export_nerfstudio

    if segment_frames is not None and segment_frames < 1:
        raise InputError(None, f"--segment-frames {segment_frames}: expected a positive number of frames per segment")
    check_writable(out)
    seq = resolve_sequence(sequence) if sequence else None
    folders = export_nerfstudio(run_dir, out, sequence=seq, unregistered=unregistered,  # type: ignore[arg-type]
                                segment_frames=segment_frames, images="symlink" if symlink else "copy")
    for folder in folders:
        click.echo(f"{folder / 'transforms.json'}\n  {NS_TRAIN_COMMAND.format(dir=folder)}")


def register(main: click.Group) -> None:
    main.add_command(export_group)
