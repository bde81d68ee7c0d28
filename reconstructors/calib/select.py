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


def select_init_frames(sequence: Sequence, config: CalibConfig,
                       progress: Progress = null_progress) -> tuple[list[int], dict[str, Any]]:
    """Frames for the initialisation: sharp, and with enough flow to the previous one (see module doc).

    Returns the selected frame indices (the first sharp frame, then each frame
    whose median flow from the last selected one reaches ``min_flow``) and
    statistics of the scan.
    """
    n_scan = min(len(sequence), config.max_scan)
    images = [_analysis_image(sequence, i, config.analysis_size) for i in range(n_scan)]
    sharp = np.array([sharpness(g) for g in images])
    if 0 < config.sharpness_window < n_scan:
        from scipy.ndimage import median_filter

        local = median_filter(sharp, size=config.sharpness_window, mode="nearest")
    else:
        local = np.full_like(sharp, np.median(sharp))
    threshold = config.sharpness_ratio * local
    is_sharp = sharp >= threshold
    min_flow_px = config.min_flow * max(images[0].shape)
    selected: list[int] = []
    flows: list[float] = []
    for i in np.flatnonzero(is_sharp):
        if not selected:
            selected.append(int(i))
            continue
        flow = _median_flow(images[selected[-1]], images[i], config.flow)
        if flow >= min_flow_px:
            selected.append(int(i))
            flows.append(flow / max(images[0].shape))
            progress("calib.select", len(selected), config.n_init)
            if len(selected) >= config.n_init:
                break
    stats = {"n_scanned": n_scan, "n_blurry": int(np.sum(~is_sharp)),
             "sharpness_threshold": float(np.median(threshold)), "sharpness_window": config.sharpness_window,
             "min_flow_px": min_flow_px, "analysis_size": config.analysis_size, "flow": config.flow,
             "median_selected_flow": float(np.median(flows)) if flows else 0.0, "n_selected": len(selected)}
    return selected, stats
