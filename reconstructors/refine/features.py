"""The refinement's SIFT when ``features=reuse``: the keyframes' from the caller, the other frames' by OpenCV.

The SLAM's loop closer has already run OpenCV's SIFT on every keyframe it described (for place recognition
and loop verification); :class:`ReusedFeatures` hands those to the refinement, so that the keyframes are not
extracted a second time.  The other frames are described by the same detector (:func:`other_frame_features`),
smaller, so that their matches to the keyframes come from one kind of feature.  Both are written into the
refinement's database in COLMAP's conventions by :func:`reconstructors.colmap.common.write_opencv_features`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from reconstructors.loop.verify import Features, VerifyConfig, sift_features
from wildbench.core.sequence import Sequence


@dataclass(frozen=True)
class ReusedFeatures:
    """OpenCV SIFT features a caller already computed for some frames."""

    by_frame: Mapping[int, Features]  # frame index -> features, points in the frame's own pixels
    side: int  # the longer side of the finest image their SIFT detected in (after its doubling, if any)

    def strongest(self, frame: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Points and descriptors of frame ``frame``'s ``n`` strongest features."""
        chosen = self.by_frame[frame].strongest_subset(n)
        return chosen.points, chosen.descriptors


def other_frame_features(sequence: Sequence, frame: int, side: int, max_features: int
                         ) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV SIFT of frame ``frame`` resized to ``side`` pixels on its longer side, without SIFT's doubled
    first octave; a frame smaller than ``side`` is not enlarged but gets the doubled octave (as COLMAP's
    extraction of the other frames does, ``RefineConfig.others_sift``).  Points (N, 2) in the frame's own
    pixels and descriptors, at most ``max_features`` of them."""
    gray = sequence.read_image(frame, gray=True)
    points, descriptors, _ = sift_features(gray, VerifyConfig(max_keypoints=max_features, min_side=0),
                                           first_octave=-1 if side > max(gray.shape) else 0, max_side=side)
    if descriptors is None:
        return np.zeros((0, 2)), np.zeros((0, 128), np.float32)
    return points, descriptors
