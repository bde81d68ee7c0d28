"""Step 1 of the self-calibration: the frames it uses, sharp and with enough flow between them
(:func:`select_init_frames`; :mod:`reconstructors.calib.init` has the whole procedure)."""

from __future__ import annotations

from typing import Any

import numpy as np

from reconstructors.calib.config import CalibConfig
from wildbench.core.progress import Progress, null_progress
from wildbench.core.sequence import Sequence


def sharpness(gray: np.ndarray) -> float:
    """Variance of the Laplacian of a grey image (higher = sharper)."""
    import cv2

    return float(cv2.Laplacian(gray, cv2.CV_32F).var())


def _median_flow(a: np.ndarray, b: np.ndarray, method: str) -> float:
    """Median optical-flow magnitude (pixels) from grey image ``a`` to ``b``."""
    import cv2

    if method == "dis":
        dis = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_FAST)
        flow = dis.calc(a, b, None)
    else:
        flow = cv2.calcOpticalFlowFarneback(a, b, None, 0.5, 3, 15, 3, 5, 1.2, 0)
    return float(np.median(np.linalg.norm(flow, axis=2)))


def _analysis_image(sequence: Sequence, index: int, size: int) -> np.ndarray:
    import cv2

    gray = sequence.read_image(index, gray=True)
    scale = size / max(gray.shape)
    if scale < 1.0:
        gray = cv2.resize(gray, (max(1, round(gray.shape[1] * scale)), max(1, round(gray.shape[0] * scale))),
                          interpolation=cv2.INTER_AREA)
    return gray


class _SharpnessScan:
    """The scanned frames' sharpness, read in order and only as far as asked, and each frame's threshold:
    ``sharpness_ratio`` times the median over its ``sharpness_window`` neighbours (the window clipped to the
    scan by repeating its first and last frame), or over the whole scan when the window is 0 or covers it."""

    def __init__(self, sequence: Sequence, config: CalibConfig, n_scan: int) -> None:
        self.sequence, self.config, self.n_scan = sequence, config, n_scan
        self.local = 0 < config.sharpness_window < n_scan
        self.half = config.sharpness_window // 2
        self.images: dict[int, np.ndarray] = {}
        self.sharp: list[float] = []
        self._scan_median: float | None = None  # without a local window: the whole scan's, computed once

    def _read_to(self, last: int) -> None:
        while len(self.sharp) <= min(last, self.n_scan - 1):
            i = len(self.sharp)
            self.images[i] = _analysis_image(self.sequence, i, self.config.analysis_size)
            self.sharp.append(sharpness(self.images[i]))

    def threshold(self, i: int) -> float:
        if not self.local:
            if self._scan_median is None:
                self._read_to(self.n_scan - 1)
                self._scan_median = float(np.median(self.sharp))
            return self.config.sharpness_ratio * self._scan_median
        self._read_to(i + self.half)
        window = np.clip(np.arange(i - self.half, i + self.half + 1), 0, self.n_scan - 1)
        return self.config.sharpness_ratio * float(np.median(np.asarray(self.sharp)[window]))

    def image(self, i: int) -> np.ndarray:
        self._read_to(i)
        return self.images[i]

    def forget_before(self, i: int) -> None:
        """Drop the analysis images of the frames before ``i`` (their sharpness stays)."""
        for k in [k for k in self.images if k < i]:
            del self.images[k]


def select_init_frames(sequence: Sequence, config: CalibConfig,
                       progress: Progress = null_progress) -> tuple[list[int], dict[str, Any]]:
    """Frames for the initialisation: sharp, and with enough flow to the previous one (see module doc).

    Returns the selected frame indices (the first sharp frame, then each frame whose median flow from the
    last selected one reaches ``min_flow``) and statistics of the scan.  Frames are read in order and only
    as far as the selection needs (with a local sharpness window, ``sharpness_window // 2`` frames past the
    last one examined).  A camera that barely moves gives fewer frames than the mappers need
    (``min_registered``, or ``n_init`` when smaller): the scan is then repeated with ``min_flow`` halved, at
    most ``min_flow_halvings`` times, and the first scan that finds enough is used (the last one when none
    does).
    """
    enough = min(config.frames_to_map, config.n_init)
    min_flow = config.min_flow
    tried: list[dict[str, Any]] = []
    for _ in range(config.min_flow_halvings + 1):
        selected, stats = _select_at(sequence, config, min_flow, progress)
        tried.append({"min_flow": min_flow, "n_found": stats["n_found"]})
        if stats["n_found"] >= enough:
            break
        min_flow /= 2.0
    stats["min_flow"] = tried[-1]["min_flow"]
    stats["min_flow_scans"] = tried
    return selected, stats


def _select_at(sequence: Sequence, config: CalibConfig, min_flow: float,
               progress: Progress) -> tuple[list[int], dict[str, Any]]:
    """One scan of :func:`select_init_frames` with the flow threshold ``min_flow`` (a share of the longer side)."""
    n_scan = min(len(sequence), config.max_scan)
    scan = _SharpnessScan(sequence, config, n_scan)
    selected: list[int] = []
    flows: list[float] = []
    thresholds: list[float] = []
    n_blurry = 0
    min_flow_px = 0.0
    for i in range(n_scan):
        threshold = scan.threshold(i)
        thresholds.append(threshold)
        if scan.sharp[i] < threshold:
            n_blurry += 1
            continue
        longer_side = max(scan.image(i).shape)
        if not selected:
            min_flow_px = min_flow * longer_side
            selected.append(i)
            continue
        flow = _median_flow(scan.image(selected[-1]), scan.image(i), config.flow)
        if flow >= min_flow_px:
            scan.forget_before(i)
            selected.append(i)
            flows.append(flow / longer_side)
            progress("calib.select", len(selected), config.n_init)
            if len(selected) >= config.n_init:
                break
    n_found = len(selected)
    if n_found > config.max_frames:  # the same stretch of video, fewer frames: evenly over the selection
        keep = np.round(np.linspace(0, n_found - 1, config.max_frames)).astype(int)
        selected = [selected[k] for k in keep]
    stats = {"n_scanned": len(scan.sharp), "n_examined": len(thresholds), "n_blurry": n_blurry, "n_found": n_found,
             "sharpness_threshold": float(np.median(thresholds)) if thresholds else 0.0,
             "sharpness_window": config.sharpness_window, "min_flow_px": min_flow_px,
             "analysis_size": config.analysis_size, "flow": config.flow,
             "median_selected_flow": float(np.median(flows)) if flows else 0.0, "n_selected": len(selected)}
    return selected, stats
