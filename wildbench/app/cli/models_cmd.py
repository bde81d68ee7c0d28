"""``wildbench models list | pull | verify | import-depth``: the learned priors' models and their cache.

``list`` and ``verify`` read local files only (they work offline); ``pull`` downloads into the Hugging
Face cache (``HF_HUB_CACHE`` / ``HF_HOME``) and records the files' SHA-256 for ``verify``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import click


@click.group("models")
def models() -> None:
    """Learned depth and mask models: presets, the Hugging Face cache, external depth maps."""


@models.command("list")
def list_command() -> None:
    """Show the known presets (depth_model= / mask_model= values) and whether each is cached."""
    from reconstructors.priors.models import MODEL_PRESETS, cached_snapshot, hub_cache_dir, parse_model_spec

    presets = list(MODEL_PRESETS.values())
    width = max(len(p.id) for p in presets)
    click.echo(f"{'id':<{width}}  task   size     revision (default, pinned)                cached  licence; predicts")
    for p in presets:
        cached = cached_snapshot(parse_model_spec(p.id)) is not None
        click.echo(f"{p.id:<{width}}  {p.task:<5}  ~{p.size_mb:>4.0f} MB  {p.revision}  {'yes' if cached else 'no ':<6}"
                   f"  {p.licence}; {p.predicts}")
    click.echo(f"(cache: {hub_cache_dir()}; use as --set depth=learned --set depth_model=ID, ID@REVISION for "
               "another revision; fetch with: wildbench models pull ID)")


@models.command("pull")
@click.argument("ids", nargs=-1, required=True, metavar="ID[@REVISION]...")
@click.option("--force", is_flag=True, help="download again even when cached")
def pull_command(ids: tuple[str, ...], force: bool) -> None:
    """Download models into the Hugging Face cache and record their files' SHA-256.

    A preset without @REVISION gets its pinned revision; another id gets main.
    """
    from reconstructors.priors.models import hub_cache_dir, parse_model_spec, pull
    from wildbench.core.errors import InputError

    specs = [parse_model_spec(value) for value in ids]
    for spec in specs:
        if spec.source != "hub":
            raise InputError(None, f"{spec.value}: not a hub id org/name[@revision]")
    for spec in specs:
        try:
            path = pull(spec, force=force)
        except Exception as exc:  # the hub's errors: no network, no such repo or revision, gated
            raise InputError(None, f"cannot pull {spec.repo_id}@{spec.revision} into {hub_cache_dir()}: "
                             f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}") from None
        files = [p for p in path.rglob("*") if p.is_file()]
        size = sum(p.stat().st_size for p in files) / 1e6
        click.echo(f"{spec.repo_id}@{path.name}: {len(files)} files, {size:.1f} MB in {path}")


@models.command("verify")
@click.argument("ids", nargs=-1, metavar="[ID[@REVISION]...]")
def verify_command(ids: tuple[str, ...]) -> None:
    """Check cached models against the SHA-256 recorded when they were pulled (every pulled model by default).

    Exit code 1 when a file is missing or changed, or a named model is not cached or has no record.
    """
    from reconstructors.priors.models import hub_cache_dir, verify

    results = verify(ids)
    if not results:
        click.echo(f"no model pulled into {hub_cache_dir()} (wildbench models pull ID)")
        return
    for r in results:
        where = f"{r.id}@{r.commit}" if r.commit else r.id
        if r.ok:
            click.echo(f"ok      {where} ({r.files} files match their pull record)")
        else:
            click.echo(f"FAILED  {where}: " + "; ".join(r.problems))
    if not all(r.ok for r in results):
        sys.exit(1)


@models.command("import-depth")
@click.argument("sequence")
@click.argument("source", type=click.Path(path_type=Path))
@click.option("--out", type=click.Path(path_type=Path), default=None,
              help="folder to write (default: the sequence's depth/, when it holds no other depth)")
@click.option("--pattern", default=None, help="source file name per frame: {stem}, {index}, {name} placeholders "
              "(default: {stem}, {name}, {index:06d} ... with .npy .npz .png .tif .pfm)")
@click.option("--scale", type=float, default=1.0, show_default=True,
              help="metres per source unit (0.001 for millimetre PNGs)")
@click.option("--inverse", is_flag=True, help="the files hold inverse depth (disparity): depth = scale / value")
@click.option("--kind", type=click.Choice(["learned", "sensor"]), default="learned", show_default=True,
              help="what made the maps: learned runs record input learned-depth, sensor rgbd")
@click.option("--predictor", default="", help="name of the model that made them (recorded)")
@click.option("--resize", type=click.Choice(["nearest", "linear"]), default="nearest", show_default=True,
              help="how maps of another size (same aspect ratio) are resized to the frames")
@click.option("--allow-missing", is_flag=True, help="frames without a file get no depth instead of an error")
@click.option("--overwrite", is_flag=True, help="replace depth imported before")
def import_depth_command(sequence: str, source: Path, out: Path | None, pattern: str | None, scale: float,
                         inverse: bool, kind: str, predictor: str, resize: str, allow_missing: bool,
                         overwrite: bool) -> None:
    """Write SEQUENCE's depth maps (for --set depth=file) from an external predictor's files in SOURCE."""
    from reconstructors.priors.external import import_depth
    from wildbench.core.sequence import Sequence
    from wildbench.data.datasets import resolve_sequence

    seq = Sequence.load(resolve_sequence(sequence))
    record = import_depth(seq, source, out=out, pattern=pattern, scale=scale, inverse=inverse, kind=kind,
                          predictor=predictor, resize=resize, allow_missing=allow_missing, overwrite=overwrite)
    target = out or seq.root / "depth"
    use = "--set depth=file" + ("" if out is None else f" --set depth_folder={target}")
    missing = f", {len(record['missing'])} without depth" if record["missing"] else ""
    click.echo(f"{seq.name}: {record['frames']} depth maps from {source} -> {target}{missing} (run with {use})")


def register(main: click.Group) -> None:
    main.add_command(models)
