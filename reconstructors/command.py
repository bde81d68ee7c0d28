"""``command``: benchmark any external program (DPVO, DROID-SLAM, MASt3R-SLAM binaries ...).

The config's ``command`` is a shell command template.  Placeholders, each
replaced by a shell-quoted value:

``{images}`` images folder, ``{intrinsics}`` a text file ``fx fy cx cy``
(DPVO's calibration format), ``{intrinsics_json}`` the same as JSON,
``{out}`` an empty output folder, ``{sequence}`` the sequence folder,
``{seed}``, ``{fx} {fy} {cx} {cy} {width} {height}``, ``{timestamps}`` a
file with one ``timestamp image_name`` line per frame.  Paths are absolute
(the program runs inside the run's scratch folder).  A template with an
unknown placeholder or an unbalanced brace is refused when the config is
built, before any run starts; write a literal brace as ``{{`` or ``}}``.

The program must leave in ``{out}`` either ``trajectory.txt`` (TUM,
camera-to-world; timestamps in seconds, or frame indices with
``timestamps=index``) or COLMAP model(s): ``{out}/sparse/<k>/``,
``{out}/models/<k>/`` or ``{out}`` itself.  It runs in its own process
group with a wall-time limit; a crash, a hang or unreadable output becomes a
failed/timeout run carrying the tail of the program's output.
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import string
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from reconstructors.base import (ReconstructionFailed, ReconstructionOutOfMemory, ReconstructionOutput,
                                 ReconstructionTimeout, Reconstructor, ReconstructorConfig, out_of_memory_line)
from wildbench.core.colmap_model import build_reconstruction, image_name, read_reconstruction
from wildbench.core.errors import InputError
from wildbench.core.logs import collapse_repeats, read_end
from wildbench.core.progress import Progress
from wildbench.core.sequence import Intrinsics, Sequence
from wildbench.core.timing import Stopwatch
from wildbench.core.trajectory import associate, read_tum

LOG_TAIL_CHARS = 4000
#: Every placeholder the command template may use.
PLACEHOLDERS = ("images", "intrinsics", "intrinsics_json", "out", "sequence", "seed", "fx", "fy", "cx", "cy",
                "width", "height", "timestamps")
#: Focal length prior when the sequence has no intrinsics: COLMAP's default, 1.2 max(W, H).
FOCAL_PRIOR_FACTOR = 1.2


@dataclass(kw_only=True)
class CommandConfig(ReconstructorConfig):
    command: str = field(default="", metadata={"help": "shell command template (see module docs for placeholders)"})
    timeout: float = field(default=3600.0, metadata={"help": "wall-time limit in seconds"})
    output: Literal["auto", "tum", "colmap"] = field(default="auto", metadata={"help": "what the program writes"})
    timestamps: Literal["seconds", "index"] = field(
        default="seconds", metadata={"help": "TUM timestamps are seconds or frame indices"})
    time_tolerance: float = field(default=0.01, metadata={"help": "TUM timestamp association tolerance (s)"})

    def __post_init__(self) -> None:
        if self.timeout <= 0:
            raise ValueError(f"timeout={self.timeout} must be positive")
        check_template(self.command)


def check_template(template: str) -> None:
    """Raise ValueError unless ``template`` fills with the known placeholders (braces balanced, names known)."""
    try:
        fields = [name for _, name, _, _ in string.Formatter().parse(template) if name is not None]
    except ValueError as exc:
        raise ValueError(f"command {template!r}: {exc} (write a literal brace as {{{{ or }}}})") from None
    unknown = sorted({name for name in fields if name not in PLACEHOLDERS})
    if unknown:
        raise ValueError(f"command {template!r}: unknown placeholder(s) "
                         f"{', '.join('{' + n + '}' for n in unknown)}; known: "
                         f"{', '.join('{' + n + '}' for n in PLACEHOLDERS)} (write a literal brace as {{{{ or }}}})")
    try:
        template.format(**{name: "x" for name in PLACEHOLDERS})
    except (KeyError, IndexError, ValueError, AttributeError) as exc:
        raise ValueError(f"command {template!r}: cannot be filled ({type(exc).__name__}: {exc})") from None


def _tail(path: Path) -> str:
    """The end of the program's output, repeated lines collapsed into one with a count."""
    return collapse_repeats(read_end(path))[-LOG_TAIL_CHARS:]


def _kill_group(process: subprocess.Popen) -> None:
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            return
        try:
            process.wait(timeout=3)
            return
        except subprocess.TimeoutExpired:
            continue


class CommandReconstructor(Reconstructor):
    """Runs an external program and reads back its trajectory or COLMAP model."""

    name = "command"
    Config = CommandConfig

    def reconstruct(self, sequence: Sequence, workdir: Path, seed: int, progress: Progress) -> ReconstructionOutput:
        cfg: CommandConfig = self.config  # type: ignore[assignment]
        if not cfg.command.strip():
            raise ReconstructionFailed("command: no command given (--set command='prog {images} {out}')")
        timer = Stopwatch()
        workdir = Path(workdir).resolve()  # the program runs inside workdir: its paths must not be relative
        intrinsics, intrinsics_source = self._intrinsics(sequence)
        out = workdir / "out"
        out.mkdir(parents=True, exist_ok=True)
        values = self._placeholders(sequence, workdir, out, intrinsics, seed)
        try:
            command = cfg.command.format(**{k: shlex.quote(str(v)) for k, v in values.items()})
        except (KeyError, IndexError, ValueError) as exc:
            raise ReconstructionFailed(f"command template {cfg.command!r}: bad placeholder {exc}") from None
        log_path = workdir / "command.log"
        details = {"command": command, "intrinsics_source": intrinsics_source}
        progress("command", 0, None)
        with timer.stage("command"), open(log_path, "wb") as log:
            process = subprocess.Popen(["bash", "-c", command], stdout=log, stderr=subprocess.STDOUT,
                                       stdin=subprocess.DEVNULL, cwd=workdir, start_new_session=True)
            start = time.monotonic()
            try:
                code = process.wait(timeout=cfg.timeout)
            except subprocess.TimeoutExpired:
                _kill_group(process)
                raise ReconstructionTimeout(
                    f"command exceeded its time limit of {cfg.timeout:g} s; output tail:\n{_tail(log_path)}",
                    details=details, stages=timer.stages) from None
            except BaseException:
                _kill_group(process)
                raise
            finally:
                details["command_wall_s"] = time.monotonic() - start
        details["exit_code"] = code
        log_text = _tail(log_path)
        if code != 0:
            what = f"killed by signal {-code}" if code < 0 else f"exited with code {code}"
            memory = out_of_memory_line(log_text)
            if memory:  # e.g. a MemoryError under the run's address-space cap
                raise ReconstructionOutOfMemory(f"command {what} out of memory ({memory}); output tail:\n{log_text}",
                                                details=details, stages=timer.stages)
            raise ReconstructionFailed(f"command {what}; output tail:\n{log_text}", details=details,
                                       stages=timer.stages)
        with timer.stage("read_output"):
            try:
                reconstructions = self._read_output(sequence, out, intrinsics)
            except InputError as exc:
                raise ReconstructionFailed(f"command output unreadable: {exc}; output tail:\n{log_text}",
                                           details=details, stages=timer.stages) from None
        progress("command", 1, 1)
        return ReconstructionOutput(reconstructions=reconstructions, stages=timer.stages, details=details,
                                    log=log_text)

    @staticmethod
    def _intrinsics(sequence: Sequence) -> tuple[Intrinsics, str]:
        if sequence.intrinsics is not None:
            return sequence.intrinsics.scaled(sequence.width, sequence.height), "sequence"
        f = FOCAL_PRIOR_FACTOR * max(sequence.width, sequence.height)
        return (Intrinsics.pinhole(fx=f, fy=f, cx=sequence.width / 2, cy=sequence.height / 2, width=sequence.width,
                                   height=sequence.height), f"prior f = {FOCAL_PRIOR_FACTOR} max(W, H)")

    @staticmethod
    def _placeholders(sequence: Sequence, workdir: Path, out: Path, intrinsics: Intrinsics, seed: int) -> dict:
        K = intrinsics.K()
        fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
        calib = workdir / "intrinsics.txt"
        calib.write_text(f"{fx} {fy} {cx} {cy}\n")
        calib_json = workdir / "intrinsics.json"
        calib_json.write_text(json.dumps(intrinsics.to_dict()))
        stamps = workdir / "timestamps.txt"
        stamps.write_text("".join(f"{f.timestamp!r} {image_name(sequence, f.index)}\n" for f in sequence.frames))
        return {"images": (sequence.root / "images").resolve(), "intrinsics": calib, "intrinsics_json": calib_json,
                "out": out, "sequence": sequence.root.resolve(), "seed": seed, "fx": fx, "fy": fy, "cx": cx,
                "cy": cy, "width": sequence.width, "height": sequence.height, "timestamps": stamps}

    def _read_output(self, sequence: Sequence, out: Path, intrinsics: Intrinsics) -> list:
        cfg: CommandConfig = self.config  # type: ignore[assignment]
        if cfg.output in ("auto", "colmap"):
            model_dirs = [d for parent in (out / "sparse", out / "models") if parent.is_dir()
                          for d in sorted(parent.iterdir()) if (d / "cameras.bin").is_file()
                          or (d / "cameras.txt").is_file()]
            if not model_dirs and ((out / "cameras.bin").is_file() or (out / "cameras.txt").is_file()):
                model_dirs = [out]
            if model_dirs:
                return [read_reconstruction(d) for d in model_dirs]
            if cfg.output == "colmap":
                raise InputError(out, "no COLMAP model found (expected sparse/<k>/, models/<k>/ or cameras.bin)")
        trajectory_file = out / "trajectory.txt"
        if not trajectory_file.is_file():
            raise InputError(out, "the program wrote neither trajectory.txt nor a COLMAP model")
        trajectory = read_tum(trajectory_file)
        if cfg.timestamps == "index":
            index = np.rint(trajectory.timestamps).astype(np.int64)
            valid = (np.abs(trajectory.timestamps - index) < 1e-6) & (index >= 0) & (index < len(sequence))
            i_est, i_frame = np.nonzero(valid)[0], index[valid]
        else:
            i_frame, i_est = associate(sequence.timestamps, trajectory.timestamps, cfg.time_tolerance)
        if len(i_est) == 0:
            raise InputError(trajectory_file, "no pose matches a frame timestamp")
        names = [image_name(sequence, int(i)) for i in i_frame]
        return [build_reconstruction(intrinsics, names, trajectory.R[i_est], trajectory.t[i_est],
                                     image_ids=[int(i) + 1 for i in i_frame])]
