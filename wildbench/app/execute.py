"""Run one reconstructor on one sequence and publish its run folder.

This is the single place that turns a reconstructor's outcome (models, a
:class:`ReconstructionFailed`, any other exception) into a run folder; the
``run`` command and the compare workers both call :func:`execute`.
"""

from __future__ import annotations

import shutil
import tempfile
import time
import traceback
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Mapping

from reconstructors.base import ReconstructionFailed, ReconstructionOutOfMemory, ReconstructionTimeout, Reconstructor
from wildbench.core.colmap_model import model_poses
from wildbench.core.progress import Progress, null_progress
from wildbench.core.run import RunResult, machine_info, package_versions, trajectory_of, write_run
from wildbench.core.sequence import Sequence
from wildbench.core.timing import _cpu_seconds, peak_rss_children_mb, peak_rss_mb


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def execute(reconstructor: Reconstructor, sequence: Sequence, run_dir: str | Path, *, seed: int = 0,
            progress: Progress = null_progress, label: str | None = None, keep_work: bool = False,
            extra: Mapping[str, Any] | None = None) -> RunResult:
    """Reconstruct ``sequence`` and write ``run_dir``; never raises for a method's failure."""
    run_dir = Path(run_dir)
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    workdir = Path(tempfile.mkdtemp(prefix=f".{run_dir.name}.work-", dir=run_dir.parent))
    result = RunResult(status="ok", method=reconstructor.name, config=reconstructor.config.to_dict(), seed=seed,
                       label=label, reference=reconstructor.reference,
                       sequence={"name": sequence.name, "path": str(sequence.root.resolve()),
                                 "hash": sequence.content_hash(), "n_frames": len(sequence)},
                       versions=package_versions(), machine=machine_info(), started_at=_now(),
                       details=dict(extra or {}))
    wall0, cpu0 = time.perf_counter(), _cpu_seconds()
    reconstructions: list = []
    log = None
    try:
        output = reconstructor.reconstruct(sequence, workdir, seed, progress)
        reconstructions = list(output.reconstructions)
        result.stages = list(output.stages)
        result.details.update(output.details)
        log = output.log
        if not any(r.num_reg_images() for r in reconstructions):
            result.status = "failed"
            result.error = "the method produced no registered image"
    except ReconstructionTimeout as exc:
        result.status, result.error = "timeout", exc.reason
        result.details.update(exc.details)
        result.stages = exc.stages
    except ReconstructionOutOfMemory as exc:
        result.status, result.error = "oom", exc.reason
        result.details.update(exc.details)
        result.stages = exc.stages
    except ReconstructionFailed as exc:
        result.status, result.error = "failed", exc.reason
        result.details.update(exc.details)
        result.stages = exc.stages
    except MemoryError:
        result.status, result.error = "oom", "MemoryError: " + traceback.format_exc(limit=-3)
    except Exception as exc:  # noqa: BLE001 - a crashing method becomes a failed run, never a crashed harness
        result.status = "failed"
        result.error = f"{type(exc).__name__}: {exc}\n" + traceback.format_exc(limit=-5)
    finally:
        result.wall_s = time.perf_counter() - wall0
        result.cpu_s = _cpu_seconds() - cpu0
        result.peak_rss_mb = max(peak_rss_mb(), peak_rss_children_mb())
        result.finished_at = _now()
        if keep_work:
            result.details["workdir"] = str(workdir)
    reconstructions = sorted(reconstructions, key=lambda r: r.num_reg_images(), reverse=True)
    trajectories = [trajectory_of(model_poses(r, sequence), sequence) for r in reconstructions]
    try:
        write_run(run_dir, result, reconstructions, trajectories[0] if trajectories else None, log,
                  trajectories=trajectories)
    finally:
        if not keep_work:
            shutil.rmtree(workdir, ignore_errors=True)
    return result
