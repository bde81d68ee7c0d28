"""``wildbench metrics RUN_DIR``, ``wildbench ate REF EST``, ``wildbench rpe REF EST``: thin entry points over :mod:`metrics`."""

from __future__ import annotations

import json
from pathlib import Path

import click

from wildbench.core.errors import InputError

FORMAT_CHOICE = click.Choice(["tum", "kitti", "euroc", "auto"])
ALIGN_CHOICE = click.Choice(["none", "se3", "sim3"])


def _fmt(value) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _table(rows: dict) -> str:
    width = max((len(k) for k in rows), default=0)
    return "\n".join(f"{k:<{width}}  {_fmt(v)}" for k, v in rows.items())


@click.command("metrics")
@click.argument("run_dir", type=click.Path(path_type=Path))
@click.option("--sequence", "sequence_dir", type=click.Path(path_type=Path), default=None,
              help="sequence folder (default: the one recorded in result.json, when it still exists)")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE", help="metrics config override (repeatable)")
@click.option("--json", "as_json", is_flag=True, help="print the flat metrics as JSON instead of a table")
@click.option("--describe", is_flag=True, help="also print the metric definitions")
@click.option("--psnr", "with_psnr", is_flag=True,
              help="also the CPU radiance-field PSNR proxy (metrics.psnr); writes RUN_DIR/psnr.json")
@click.option("--psnr-set", "psnr_overrides", multiple=True, metavar="KEY=VALUE",
              help="PSNR proxy config override (repeatable), e.g. iterations=600")
@click.option("--other-sequence", "other_sequence", is_flag=True,
              help="score against --sequence even when it is not the sequence the run recorded")
def metrics_command(run_dir: Path, sequence_dir: Path | None, overrides: tuple[str, ...], as_json: bool,
                    describe: bool, with_psnr: bool = False, psnr_overrides: tuple[str, ...] = (),
                    other_sequence: bool = False) -> None:
    """Score RUN_DIR, write RUN_DIR/metrics.json and print the figures.

    Refuses (exit 2, metrics.json untouched) when the run's sequence is gone
    or --sequence is not the sequence the run was made on.
    """
    from metrics.evaluate import MetricsConfig, evaluate_run, write_metrics
    from metrics.unregistered import counts_line
    from wildbench.core.config import parse_set_options

    config = MetricsConfig.from_overrides(parse_set_options(overrides))
    sequence = run_sequence(run_dir, sequence_dir, other_sequence)
    result = evaluate_run(run_dir, sequence, config)
    path = write_metrics(run_dir, result, config)
    flat = result.to_flat()
    # -- PSNR proxy (metrics.psnr): its own file, its columns appended --------------------
    psnr_path = None
    if with_psnr:
        from metrics.psnr import PROXY_LABEL, PsnrConfig, psnr_for_run, write_psnr
        from wildbench.core.progress import PrintProgress

        psnr_config = PsnrConfig.from_overrides(parse_set_options(psnr_overrides))
        psnr_result = psnr_for_run(run_dir, sequence, psnr_config, progress=PrintProgress(prefix="[psnr] "))
        psnr_path = write_psnr(run_dir, psnr_result)
        flat = {**flat, **psnr_result.columns()}
    # ---------------------------------------------------------------------------------------------
    if as_json:
        click.echo(json.dumps(flat, indent=2))
    else:
        click.echo(_table(flat))
        click.echo(counts_line(result.unregistered))
        for note in result.notes:
            click.echo(f"note: {note}")
        if psnr_path is not None:
            click.echo(f"note: psnr_proxy_* / ssim_proxy_* are a {PROXY_LABEL}")
        click.echo(f"-> {path}" + (f", {psnr_path}" if psnr_path is not None else ""))
    if describe:
        click.echo(config.describe())


def run_sequence(run_dir: Path, sequence_dir: Path | None, other_sequence: bool = False):
    """The sequence to score ``run_dir`` against: ``sequence_dir``, else the one ``result.json`` records.

    Raises :class:`InputError` when the recorded folder no longer exists, or when the sequence
    is not the one the run was made on (name, frame count or content hash differ) unless
    ``other_sequence``.  ``None`` for a run that records no sequence folder.
    """
    from wildbench.core.run import RunFolder
    from wildbench.core.sequence import Sequence

    run = RunFolder(run_dir)
    recorded = run.result.sequence or {}
    where = run.root / "result.json"
    if sequence_dir is None:
        path = recorded.get("path")
        if not path:
            return None
        if not Path(path).is_dir():
            raise InputError(where, f"sequence.path: the run's sequence folder {path} no longer exists; "
                                    "pass --sequence SEQUENCE_DIR")
        sequence_dir, given = Path(path), "its recorded folder"
    else:
        given = "--sequence"
    sequence = Sequence.load(sequence_dir, check="none")
    if other_sequence or not recorded:
        return sequence
    found = {"name": sequence.name, "n_frames": len(sequence), "hash": sequence.content_hash()}
    differ = [key for key in ("name", "n_frames", "hash") if key in recorded and recorded[key] != found[key]]
    if differ:
        def describe(info: dict) -> str:
            return f"{info.get('name')!r} ({info.get('n_frames')} frames, hash {info.get('hash')})"

        raise InputError(where, f"sequence.{differ[0]}: the run was made on {describe(recorded)}, not on "
                                f"{describe(found)} ({given}: {sequence_dir}); --other-sequence to score it anyway")
    return sequence


def _pair(ref: Path, est: Path, fmt: str, est_fmt: str | None, max_diff: float):
    """Matched camera-to-world poses of two trajectory files, and their pose counts."""
    from metrics.io import detect_format, matched_pair, read_trajectory
    from wildbench.core.geometry import invert

    ref_fmt = detect_format(ref) if fmt == "auto" else fmt
    est_fmt = est_fmt or fmt
    est_fmt = detect_format(est) if est_fmt == "auto" else est_fmt
    if (ref_fmt == "kitti") != (est_fmt == "kitti"):
        raise InputError(est if est_fmt != "kitti" else ref,
                         "KITTI files have no timestamps; both files must be KITTI to be matched by index")
    ref_traj = read_trajectory(ref, ref_fmt, strict=False)
    est_traj = read_trajectory(est, est_fmt, strict=False)
    for path, traj in ((ref, ref_traj), (est, est_traj)):
        _warn_not_increasing(path, traj.timestamps)
    r, e = matched_pair(ref_traj, est_traj, ref_path=ref, est_path=est, fmt=ref_fmt, max_diff=max_diff)
    return invert(r.R, r.t), invert(e.R, e.t), len(ref_traj), len(est_traj)


def _warn_not_increasing(path: Path, stamps) -> None:
    """One warning line when a file's timestamps repeat or go back (kept and matched as evo does)."""
    from wildbench.core.trajectory import count_not_increasing

    count = count_not_increasing(stamps)
    if count:
        click.echo(f"warning: {path}: {count} of {len(stamps)} poses have a timestamp not greater than the one "
                   "before (repeated or out of order); kept in file order and matched by nearest timestamp, "
                   "as evo does", err=True)


def _stats_rows(stats, prefix: str = "") -> dict:
    return {f"{prefix}{k}": v for k, v in stats.to_dict().items()}


def _alignment_error(est: Path, exc: Exception) -> InputError:
    return InputError(est, f"cannot align: {exc}")


@click.command("ate")
@click.argument("ref", type=click.Path(path_type=Path))
@click.argument("est", type=click.Path(path_type=Path))
@click.option("--format", "fmt", type=FORMAT_CHOICE, default="tum", show_default=True, help="format of REF (and EST)")
@click.option("--est-format", type=FORMAT_CHOICE, default=None, help="format of EST when it differs from REF's")
@click.option("--align", "alignment", type=ALIGN_CHOICE, default="none", show_default=True,
              help="Umeyama alignment of EST to REF (evo's -a = se3, -as = sim3)")
@click.option("--t-max-diff", "max_diff", type=float, default=0.01, show_default=True,
              help="timestamp association tolerance (s)")
@click.option("--json", "as_json", is_flag=True, help="print JSON")
def ate_command(ref: Path, est: Path, fmt: str, est_format: str | None, alignment: str, max_diff: float,
                as_json: bool) -> None:
    """Absolute trajectory error of EST against REF (camera centres; evo_ape's translation part)."""
    from metrics.accuracy import ate
    from metrics.align import AlignmentError

    (rR, rC), (eR, eC), n_ref, n_est = _pair(ref, est, fmt, est_format, max_diff)
    try:
        res = ate(rR, rC, eR, eC, alignment)
    except AlignmentError as exc:
        raise _alignment_error(est, exc) from None
    rows = {"alignment": alignment, "n_ref": n_ref, "n_est": n_est, "n_matched": res.stats.n,
            "scale": res.alignment.s, **_stats_rows(res.stats)}
    click.echo(json.dumps(rows, indent=2) if as_json else _table(rows))


@click.command("rpe")
@click.argument("ref", type=click.Path(path_type=Path))
@click.argument("est", type=click.Path(path_type=Path))
@click.option("--format", "fmt", type=FORMAT_CHOICE, default="tum", show_default=True, help="format of REF (and EST)")
@click.option("--est-format", type=FORMAT_CHOICE, default=None, help="format of EST when it differs from REF's")
@click.option("--align", "alignment", type=ALIGN_CHOICE, default="none", show_default=True,
              help="Umeyama alignment of EST to REF (evo's -a = se3, -as = sim3)")
@click.option("--delta", type=float, default=1.0, show_default=True, help="pair spacing")
@click.option("--delta-unit", type=click.Choice(["frames", "m"]), default="frames", show_default=True)
@click.option("--all-pairs", is_flag=True, help="every i with i + delta (evo's --all_pairs)")
@click.option("--pairs-from-reference", is_flag=True, help="pick distance pairs on REF's path (evo's flag)")
@click.option("--t-max-diff", "max_diff", type=float, default=0.01, show_default=True,
              help="timestamp association tolerance (s)")
@click.option("--json", "as_json", is_flag=True, help="print JSON")
def rpe_command(ref: Path, est: Path, fmt: str, est_format: str | None, alignment: str, delta: float,
                delta_unit: str, all_pairs: bool, pairs_from_reference: bool, max_diff: float,
                as_json: bool) -> None:
    """Relative pose error of EST against REF, translation and rotation (degrees), as evo_rpe."""
    from metrics.accuracy import rpe
    from metrics.align import AlignmentError

    (rR, rC), (eR, eC), n_ref, n_est = _pair(ref, est, fmt, est_format, max_diff)
    try:
        res = rpe(rR, rC, eR, eC, delta=delta, delta_unit=delta_unit, alignment=alignment, all_pairs=all_pairs,
                  pairs_from_reference=pairs_from_reference)
    except AlignmentError as exc:
        raise _alignment_error(est, exc) from None
    except ValueError as exc:
        raise InputError(est, str(exc)) from None
    rows = {"alignment": alignment, "delta": delta, "delta_unit": delta_unit, "n_matched": len(rC),
            "n_pairs": res.trans_stats.n, **_stats_rows(res.trans_stats, "trans_"),
            **_stats_rows(res.rot_stats, "rot_deg_")}
    click.echo(json.dumps(rows, indent=2) if as_json else _table(rows))


def register(main: click.Group) -> None:
    main.add_command(metrics_command)
    main.add_command(ate_command)
    main.add_command(rpe_command)
