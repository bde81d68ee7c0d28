"""Run folders: what a reconstructor leaves behind.

Layout (``FORMAT`` = ``wildbench-run/1``)::

    result.json      RunResult: status, error, method, config, seed, versions, machine, stages, peak RSS
    models/<k>/      COLMAP binary models, one per disconnected model, largest first (k = 0, 1, ...)
    trajectory.txt   TUM trajectory of the largest model (camera-to-world); ``#`` lines say which model
                     and how many frames of the sequence it holds
    trajectories/<k>.txt  TUM trajectory of each model k (the same k as ``models/<k>``)
    log.txt          optional captured output (repeated lines collapsed into one with a count)

A run folder is published by renaming a complete staging folder into place
(:func:`wildbench.core.fsutil.staged_directory`), and ``result.json`` is the
last file written inside it, so a folder with a ``result.json`` is complete.
"""

from __future__ import annotations

import json
import os
import platform
import socket
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, Literal

import numpy as np

from wildbench.core.errors import InputError
from wildbench.core.fsutil import atomic_write_json, staged_directory, to_jsonable
from wildbench.core.logs import collapse_repeats
from wildbench.core.timing import StageTiming
from wildbench.core.trajectory import Trajectory, read_tum, write_tum

FORMAT = "wildbench-run/1"
Status = Literal["ok", "failed", "timeout", "oom", "killed"]
#: ``killed``: ended by a signal from outside (SIGKILL) with no sign of running out of memory.
STATUSES = ("ok", "failed", "timeout", "oom", "killed")
VERSIONED_PACKAGES = ("wildbench", "numpy", "scipy", "pycolmap", "opencv-python-headless", "torch", "mitsuba")


@dataclass(kw_only=True)
class ModelSummary:
    index: int
    n_images: int
    n_points: int


@dataclass(kw_only=True)
class RunResult:
    """The contents of ``result.json``."""

    status: Status
    method: str
    config: dict[str, Any]
    seed: int
    error: str | None = None
    label: str | None = None
    sequence: dict[str, Any] = field(default_factory=dict)  # name, path, hash, n_frames
    versions: dict[str, str] = field(default_factory=dict)
    machine: dict[str, Any] = field(default_factory=dict)
    stages: list[StageTiming] = field(default_factory=list)
    wall_s: float = 0.0
    cpu_s: float = 0.0
    peak_rss_mb: float = 0.0
    models: list[ModelSummary] = field(default_factory=list)
    #: Method-specific facts worth keeping (calibration path taken, why a new model started, priors used ...).
    details: dict[str, Any] = field(default_factory=dict)
    #: True for results that are not a reconstruction but a reference (the oracle).
    reference: bool = False
    started_at: str = ""
    finished_at: str = ""
    format: str = FORMAT

    def to_dict(self) -> dict[str, Any]:
        return to_jsonable(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "RunResult":
        data = dict(data)
        data["stages"] = [StageTiming(**s) for s in data.get("stages", [])]
        data["models"] = [ModelSummary(**m) for m in data.get("models", [])]
        known = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in data.items() if k in known})

    @property
    def n_registered(self) -> int:
        """Registered images in the largest model."""
        return self.models[0].n_images if self.models else 0


def package_versions() -> dict[str, str]:
    versions = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return versions


def machine_info() -> dict[str, Any]:
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        import psutil

        memory_gb = round(psutil.virtual_memory().total / 2**30, 1)
    except ImportError:
        memory_gb = None
    return {"hostname": socket.gethostname(), "platform": platform.platform(), "cpu": cpu,
            "cores": os.cpu_count(), "memory_gb": memory_gb}


def write_run(run_dir: str | Path, result: RunResult, reconstructions: list | None = None,
              trajectory: Trajectory | None = None, log: str | None = None,
              trajectories: list[Trajectory] | None = None) -> Path:
    """Publish a complete run folder atomically (replacing an older one).

    ``reconstructions`` are ``pycolmap.Reconstruction`` objects; they are
    written largest first and ``result.models`` is filled from them.
    ``trajectory`` is the largest model's (``trajectory.txt``);
    ``trajectories`` holds one per model in the same order, largest first
    (``trajectories/<k>.txt``).
    """
    run_dir = Path(run_dir)
    reconstructions = sorted(reconstructions or [], key=lambda r: r.num_reg_images(), reverse=True)
    with staged_directory(run_dir) as stage:
        result.models = []
        for k, rec in enumerate(reconstructions):
            folder = stage / "models" / str(k)
            folder.mkdir(parents=True)
            rec.write(str(folder))
            result.models.append(ModelSummary(index=k, n_images=int(rec.num_reg_images()),
                                              n_points=int(rec.num_points3D())))
        n_models = max(len(reconstructions), len(trajectories or []))
        if trajectory is not None and len(trajectory):
            write_tum(stage / "trajectory.txt", trajectory,
                      trajectory_comments(trajectory, result.sequence.get("n_frames"), n_models))
        for k, model in enumerate(trajectories or []):
            if len(model):
                write_tum(stage / "trajectories" / f"{k}.txt", model,
                          trajectory_comments(model, result.sequence.get("n_frames"), n_models, k))
        if log:
            (stage / "log.txt").write_text(collapse_repeats(log))
        atomic_write_json(stage / "result.json", result.to_dict())
    return run_dir


def trajectory_comments(trajectory: Trajectory, n_frames: int | None, n_models: int, index: int = 0) -> list[str]:
    """The ``#`` lines of a run's trajectory file: which model it is and how many frames it holds."""
    of = f" of {n_frames}" if n_frames else ""
    if index == 0:
        which = "model 0 (the largest" + (f" of {n_models} models; each one is in trajectories/<k>.txt)"
                                          if n_models > 1 else ", the only model)")
    else:
        which = f"model {index} of {n_models} (models/{index}; largest first)"
    return [f"{which}: {len(trajectory)}{of} frames"]


class RunFolder:
    """Read access to a finished run folder."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        path = self.root / "result.json"
        if not path.is_file():
            raise InputError(self.root, "not a finished run folder (no result.json)")
        try:
            self.result = RunResult.from_dict(json.loads(path.read_text()))
        except (json.JSONDecodeError, TypeError, KeyError) as exc:
            raise InputError(path, f"malformed result.json ({exc})") from None

    @staticmethod
    def is_complete(root: str | Path) -> bool:
        return (Path(root) / "result.json").is_file()

    def model_dirs(self) -> list[Path]:
        models = self.root / "models"
        if not models.is_dir():
            return []
        return sorted((p for p in models.iterdir() if p.is_dir() and p.name.isdigit()), key=lambda p: int(p.name))

    def reconstructions(self) -> list:
        from wildbench.core.colmap_model import read_reconstruction

        return [read_reconstruction(p) for p in self.model_dirs()]

    def trajectory(self) -> Trajectory | None:
        path = self.root / "trajectory.txt"
        return read_tum(path) if path.is_file() else None


def trajectory_of(model_poses, sequence) -> Trajectory:
    """TUM-ready trajectory of a model's registered frames, stamped with the frames' timestamps."""
    stamps = sequence.timestamps[model_poses.frame_indices]
    return Trajectory(timestamps=stamps, R=model_poses.R, t=model_poses.t,
                      frame_indices=np.asarray(model_poses.frame_indices))
