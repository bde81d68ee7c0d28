"""What the classical masks cost a frame: HOG on every frame, the default probes, and probes searching the frames
between them only around the probes' boxes (``between="near"``), on one or more sequences.

Each sequence's frames are masked in order by ``ClassicalMasks`` three times in one process (OpenCV on one
thread); prints per variant the CPU milliseconds a frame, how many frames HOG ran on, the share of pixels whose
keep-mask differs from HOG on every frame, and the share masked.

    .venv/bin/python tools/mask_cost.py SEQUENCE_FOLDER [SEQUENCE_FOLDER ...]
"""

from __future__ import annotations

import sys
import time

import cv2
import numpy as np

from reconstructors.priors.classical_masks import ClassicalMasks
from wildbench.core.sequence import Sequence

#: variant name -> ClassicalMasks options
VARIANTS = {"every frame": {"detect_every": 1}, "probes": {}, "probes, near": {"between": "near"}}


def mask_cost(sequence: Sequence, **options) -> tuple[float, int, np.ndarray]:
    """CPU seconds a frame to mask every frame of ``sequence`` in order, the frames HOG ran on, the keep-masks."""
    masks = ClassicalMasks(sequence, **options)
    start = time.process_time()
    keeps = np.stack([masks.keep_mask(index) for index in range(len(sequence))])
    return (time.process_time() - start) / len(sequence), len(masks.people_frames()), keeps


def main(argv: list[str]) -> None:
    if not argv:
        sys.exit(__doc__)
    cv2.setNumThreads(1)
    for folder in argv:
        sequence = Sequence.load(folder)
        results = {name: mask_cost(sequence, **options) for name, options in VARIANTS.items()}
        reference = results["every frame"][2]
        parts = [f"{name} {1000 * cpu:.1f} CPU ms a frame (HOG on {n}, differ {np.mean(keeps != reference):.4f}, "
                 f"masked {1 - keeps.mean():.4f})" for name, (cpu, n, keeps) in results.items()]
        print(f"{sequence.name}: {len(sequence)} frames; " + "; ".join(parts), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
