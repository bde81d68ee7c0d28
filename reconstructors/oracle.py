"""``oracle``: ground-truth poses with optional, seeded corruption.

It is the reference for testing metrics and reports, never a method to rank:
its run folders carry ``reference: true`` and reports label it.  Corruptions
(all seeded, all recorded in ``result.json`` under ``details.injected``):

* ``pose_noise`` — white position noise with a standard deviation of
  ``pose_noise`` times the median step between consecutive frames (the mean
  step when the median is zero, 1 cm for a still camera), plus
  rotation noise of ``pose_noise`` times ``max(median rotation step, 0.1°)``.
* ``drift`` — random-walk position noise, per frame, in median steps.
* ``jumps`` — N translation jumps of ``jump_size`` median steps: every frame
  after the jump frame is displaced (a break between frame i and i+1).
* ``rotation_jumps`` — N rotation flips of ``rotation_jump_deg`` about the
  camera centre of the jump frame, applied to all later frames.
* ``drop`` — fraction of frames left unregistered.
* ``split`` — the frames are cut into N contiguous, disconnected models, each
  with its own random similarity transform (as independent gauges are).
* ``focal_error`` — relative error of the reported focal length.
* ``transform`` — a random similarity transform of the whole output.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from reconstructors.base import ReconstructionFailed, ReconstructionOutput, Reconstructor, ReconstructorConfig
from wildbench.core.colmap_model import build_reconstruction, image_name
from wildbench.core.config import help_text as _help
from wildbench.core.geometry import invert, rotation_angle
from wildbench.core.progress import Progress
from wildbench.core.sequence import Intrinsics, Sequence
from wildbench.core.timing import Stopwatch


@dataclass(kw_only=True)
class OracleConfig(ReconstructorConfig):
    pose_noise: float = field(default=0.0, metadata=_help("white position noise, in median frame steps"))
    drift: float = field(default=0.0, metadata=_help("random-walk position noise per frame, in median frame steps"))
    jumps: int = field(default=0, metadata=_help("number of injected translation jumps"))
    jump_size: float = field(default=25.0, metadata=_help("size of each translation jump, in median frame steps"))
    rotation_jumps: int = field(default=0, metadata=_help("number of injected rotation flips"))
    rotation_jump_deg: float = field(default=90.0, metadata=_help("angle of each rotation flip (degrees)"))
    drop: float = field(default=0.0, metadata=_help("fraction of frames left unregistered"))
    split: int = field(default=0, metadata=_help("number of disconnected models (0 or 1: one model)"))
    focal_error: float = field(default=0.0, metadata=_help("relative error of the reported focal length"))
    transform: bool = field(default=False, metadata=_help("apply a random similarity transform to the output"))
    margin: int = field(default=5, metadata=_help("frames kept free of jumps at both ends and between jumps"))

    def __post_init__(self) -> None:
        if not 0.0 <= self.drop < 1.0:
            raise ValueError(f"drop={self.drop} must be in [0, 1)")
        for key in ("pose_noise", "drift", "jumps", "rotation_jumps", "split", "margin"):
            if getattr(self, key) < 0:
                raise ValueError(f"{key}={getattr(self, key)} must not be negative")


def _random_rotations(rng: np.random.Generator, sigma_rad: float, n: int) -> np.ndarray:
    return Rotation.from_rotvec(rng.normal(0.0, sigma_rad, size=(n, 3))).as_matrix()


def _pick_frames(rng: np.random.Generator, candidates: np.ndarray, count: int, margin: int) -> np.ndarray:
    """``count`` positions in ``candidates`` at least ``margin`` apart and from both ends."""
    chosen: list[int] = []
    pool = np.arange(margin, len(candidates) - margin - 1)
    for _ in range(count):
        free = pool[[all(abs(int(p) - c) > margin for c in chosen) for p in pool]] if chosen else pool
        if len(free) == 0:
            raise ReconstructionFailed(f"cannot place {count} jumps {margin} frames apart in {len(candidates)} frames")
        chosen.append(int(rng.choice(free)))
    return np.sort(np.array(chosen, dtype=np.int64))


class OracleReconstructor(Reconstructor):
    """Ground truth, optionally corrupted; a reference for metrics and reports."""

    name = "oracle"
    Config = OracleConfig
    reference = True

    def reconstruct(self, sequence: Sequence, workdir: Path, seed: int, progress: Progress) -> ReconstructionOutput:
        cfg: OracleConfig = self.config  # type: ignore[assignment]
        timer = Stopwatch()
        gt = sequence.groundtruth()
        if gt is None:
            raise ReconstructionFailed(f"{sequence.root}: the oracle needs ground-truth poses (groundtruth.txt)")
        intrinsics = sequence.intrinsics
        if intrinsics is None:
            raise ReconstructionFailed(f"{sequence.root}: the oracle needs intrinsics in sequence.json")
        rng = np.random.default_rng(seed)
        with timer.stage("corrupt"):
            frames = np.asarray(gt.frame_indices)
            R, t = gt.R.copy(), gt.t.copy()
            R_c2w, C = invert(R, t)
            steps = np.linalg.norm(np.diff(C, axis=0), axis=1)
            median_step = float(np.median(steps)) if len(steps) else 0.0
            if median_step <= 1e-9:  # a mostly still camera: fall back to the mean step, then to 1 cm
                median_step = float(steps.mean()) if len(steps) and steps.mean() > 1e-9 else 0.01
            rot_steps = rotation_angle(np.transpose(R[1:], (0, 2, 1)) @ R[:-1]) if len(R) > 1 else np.zeros(0)
            median_rot = max(float(np.median(rot_steps)) if len(rot_steps) else 0.0, np.deg2rad(0.1))
            injected: dict = {"median_step": median_step}
            if cfg.pose_noise > 0:
                C = C + rng.normal(0.0, cfg.pose_noise * median_step, size=C.shape)
                R_c2w = R_c2w @ _random_rotations(rng, cfg.pose_noise * median_rot, len(C))
            if cfg.drift > 0:
                C = C + np.cumsum(rng.normal(0.0, cfg.drift * median_step, size=C.shape), axis=0)
            if cfg.jumps:
                where = _pick_frames(rng, frames, cfg.jumps, cfg.margin)
                for k in where:
                    direction = rng.normal(size=3)
                    C[k + 1:] += cfg.jump_size * median_step * direction / np.linalg.norm(direction)
                injected["jump_frames"] = frames[where].tolist()
            if cfg.rotation_jumps:
                where = _pick_frames(rng, frames, cfg.rotation_jumps, cfg.margin)
                for k in where:
                    axis = rng.normal(size=3)
                    flip = Rotation.from_rotvec(np.deg2rad(cfg.rotation_jump_deg) * axis / np.linalg.norm(axis)).as_matrix()
                    C[k + 1:] = (C[k + 1:] - C[k]) @ flip.T + C[k]
                    R_c2w[k + 1:] = flip @ R_c2w[k + 1:]
                injected["rotation_jump_frames"] = frames[where].tolist()
            keep = np.ones(len(frames), dtype=bool)
            if cfg.drop > 0:
                n_drop = int(round(cfg.drop * len(frames)))
                keep[rng.choice(len(frames), size=n_drop, replace=False)] = False
                injected["dropped_frames"] = frames[~keep].tolist()
            segments = np.array_split(np.arange(len(frames)), max(cfg.split, 1))
            if cfg.focal_error:
                p = list(intrinsics.params)
                n_focal = 2 if intrinsics.model in ("PINHOLE", "OPENCV") else 1
                p[:n_focal] = [v * (1.0 + cfg.focal_error) for v in p[:n_focal]]
                intrinsics = Intrinsics(model=intrinsics.model, width=intrinsics.width,
                                        height=intrinsics.height, params=tuple(p))
            reconstructions = []
            for k, segment in enumerate(segments):
                segment = segment[keep[segment]]
                if len(segment) == 0:
                    continue
                Rs, Cs = R_c2w[segment], C[segment]
                if cfg.transform or k > 0:
                    Rs, Cs = self._similarity(rng, Rs, Cs)
                R_w2c, t_w2c = invert(Rs, Cs)
                names = [image_name(sequence, int(i)) for i in frames[segment]]
                reconstructions.append(build_reconstruction(intrinsics, names, R_w2c, t_w2c,
                                                            image_ids=[int(i) + 1 for i in frames[segment]]))
            if len(segments) > 1:
                injected["split_frames"] = [int(frames[s[0]]) for s in segments[1:] if len(s)]
        progress("oracle", len(frames), len(frames))
        return ReconstructionOutput(reconstructions=reconstructions, stages=timer.stages,
                                    details={"injected": injected, "note": "oracle: ground truth reference"})

    @staticmethod
    def _similarity(rng: np.random.Generator, R_c2w: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply a random similarity x -> s Q x + b to camera-to-world poses."""
        Q = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
        s = float(np.exp(rng.uniform(-1.0, 1.0)))
        b = rng.normal(0.0, 5.0, size=3)
        return Q @ R_c2w, s * C @ Q.T + b
