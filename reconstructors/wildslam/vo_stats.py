"""What one model's visual odometry counts, and the exception that ends the model."""

from dataclasses import dataclass


class TrackingLost(Exception):
    """The current model cannot continue; ``reason`` says why."""

    def __init__(self, frame: int, reason: str):
        super().__init__(reason)
        self.frame, self.reason = frame, reason


@dataclass(kw_only=True)
class VOStats:
    frames_offered: int = 0
    frames_dropped_before_init: int = 0
    keyframes_culled: int = 0
    max_probe_flow: float = 0.0
    max_patches: int = 0
    init_error: str = ""
    pnp_jumps_refused: int = 0
    #: Frames whose centre was held: a rotation alone explained their tracked patches (turns in place, pans).
    frames_rotation_dominant: int = 0
    #: BA runs whose scale, with no baseline to fix it, was set by the ground plane (``depth_hold_ground``).
    ground_gauges: int = 0
