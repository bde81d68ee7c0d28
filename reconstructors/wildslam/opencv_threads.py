"""Run the VO passes with OpenCV's parallel loops on a given number of threads, restoring the setting afterwards.

During the passes two threads are already busy: the VO (LK, patch selection, loop-closure SIFT) and, with
``threads >= 2``, the reader (decoding, HOG, sky).  OpenCV splitting each of their calls (a millisecond of LK,
tens of HOG) over its own pool on top adds synchronisation and pool threads competing for the same cores.
The functions the VO uses give the same bits on one thread as on several (``docs/results.md``).
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Iterator


@contextmanager
def opencv_threads(n: int) -> Iterator[None]:
    """Within the block OpenCV runs its parallel loops on ``n`` threads (``n <= 0``: leave OpenCV's setting)."""
    if n <= 0:
        yield
        return
    import cv2

    saved = cv2.getNumThreads()
    cv2.setNumThreads(int(n))
    try:
        yield
    finally:
        cv2.setNumThreads(saved)
