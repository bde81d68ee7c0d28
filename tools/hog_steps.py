"""What HOG's pyramid step buys, on sequences with ground-truth semantics: people pixels boxed, other pixels boxed,
CPU per frame, for each step between the detector's pyramid levels.

Every third frame of each sequence is run through ``detect_people`` (the classical masks' people, smallest
person as in ``ClassicalMasks``, OpenCV on one thread) at each step; a pixel counts as masked when one of its
frame's padded boxes holds it (``boxes_to_keep``), a person pixel when the semantics label it pedestrian.

    .venv/bin/python tools/hog_steps.py SEQUENCE_FOLDER [SEQUENCE_FOLDER ...] [--steps 1.05,1.1,1.15]
"""

from __future__ import annotations

import sys
import time

import cv2
import numpy as np

from reconstructors.priors import classical_masks as masks
from wildbench.core.sequence import Sequence
from wildbench.core.labels import LABEL_IDS


def main(argv: list[str]) -> None:
    steps = (1.05, 1.1, 1.15)
    if "--steps" in argv:
        k = argv.index("--steps")
        steps = tuple(float(s) for s in argv[k + 1].split(","))
        argv = argv[:k] + argv[k + 2:]
    if not argv:
        sys.exit(__doc__)
    cv2.setNumThreads(1)
    hog = cv2.HOGDescriptor()
    hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
    for root in argv:
        sequence = Sequence.load(root)
        smallest = max(masks.MIN_PERSON_HEIGHT, int(round(masks.MIN_PERSON_SHARE * sequence.height)))
        totals = {step: np.zeros(5) for step in steps}  # people boxed, people, others boxed, others, CPU s
        frames = range(0, len(sequence), 3)
        for index in frames:
            image, person = sequence.read_image(index), sequence.read_semantics(index) == LABEL_IDS["pedestrian"]
            for step in steps:
                start = time.process_time()
                boxes, _ = masks.detect_people(image, hog=hog, min_height=smallest, scale_step=step)
                keep = (masks.boxes_to_keep(boxes, *image.shape[:2]) if len(boxes)
                        else np.ones(person.shape, bool))
                totals[step] += [(~keep & person).sum(), person.sum(), (~keep & ~person).sum(), (~person).sum(),
                                 time.process_time() - start]
        print(sequence.name + ": " + " | ".join(
            f"step {step}: people {t[0] / max(t[1], 1):.3f}, others {t[2] / max(t[3], 1):.4f}, "
            f"{1e3 * t[4] / len(frames):.0f} CPU ms" for step, t in totals.items()), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
