"""What the classical masks cost a frame, HOG on every frame against the default probes, on one or more sequences.

Each sequence's frames are masked in order by ``ClassicalMasks`` twice in one process, once with
``detect_every=1`` (the people detector on every frame) and once with the defaults (probes), OpenCV on one
thread; prints the CPU milliseconds a frame of each, how many frames HOG ran on, and the ratio.

    .venv/bin/python tools/mask_cost.py SEQUENCE_FOLDER [SEQUENCE_FOLDER ...]
"""

from __future__ import annotations

import sys
import time

import cv2

from reconstructors.priors.classical_masks import ClassicalMasks
from wildbench.core.sequence import Sequence


def mask_cost(sequence: Sequence, **options) -> tuple[float, int]:
    """CPU seconds a frame to mask every frame of ``sequence`` in order, and the frames HOG ran on."""
    masks = ClassicalMasks(sequence, **options)
    start = time.process_time()
    for index in range(len(sequence)):
        masks.keep_mask(index)
    return (time.process_time() - start) / len(sequence), len(masks.people_frames())


def main(argv: list[str]) -> None:
    if not argv:
        sys.exit(__doc__)
    cv2.setNumThreads(1)
    for folder in argv:
        sequence = Sequence.load(folder)
        every, n_every = mask_cost(sequence, detect_every=1)
        probes, n_probes = mask_cost(sequence)
        print(f"{sequence.name}: {len(sequence)} frames; every frame {1000 * every:.1f} CPU ms a frame "
              f"(HOG on {n_every}), probes {1000 * probes:.1f} ms ({n_probes}), {every / probes:.2f}x", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
