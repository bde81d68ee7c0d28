"""What the post-refinement returns: the refined model, the focal before and after, the frames it lost."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from wildbench.core.timing import StageTiming


@dataclass(kw_only=True)
class LostFrame:
    """A frame that was registered in the input but not after refinement."""

    frame_index: int
    name: str
    stage: str  # extract | triangulate | ba: where it was lost
    reason: str
    keypoints: int = 0
    observations: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {"frame_index": self.frame_index, "name": self.name, "stage": self.stage, "reason": self.reason,
                "keypoints": self.keypoints, "observations": self.observations}


@dataclass(kw_only=True)
class RefineResult:
    """What :func:`refine_reconstruction` returns.

    ``reconstruction`` is a new ``pycolmap.Reconstruction`` (the input is not modified): image names as in
    the input, image and camera ids those of the refinement's database, lost frames present but unregistered.
    """

    reconstruction: Any  # pycolmap.Reconstruction
    mode: str
    focal_before: float
    focal_after: float
    camera_before: dict[str, Any]
    camera_after: dict[str, Any]
    registered_before: int
    registered_after: int
    lost: list[LostFrame]
    stages: list[StageTiming]
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def lost_frames(self) -> list[int]:
        """Frame indices of the lost frames, sorted."""
        return sorted(f.frame_index for f in self.lost)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary for ``result.json`` (everything but the reconstruction itself)."""
        change = (self.focal_after - self.focal_before) / self.focal_before if self.focal_before else 0.0
        return {
            "mode": self.mode,
            "focal_before": self.focal_before,
            "focal_after": self.focal_after,
            "focal_change_rel": change,
            "camera_before": self.camera_before,
            "camera_after": self.camera_after,
            "registered_before": self.registered_before,
            "registered_after": self.registered_after,
            "n_lost": len(self.lost),
            "lost": [f.to_dict() for f in self.lost],
            "stages": [{"name": s.name, "wall_s": s.wall_s, "cpu_s": s.cpu_s} for s in self.stages],
            "details": self.details,
        }
