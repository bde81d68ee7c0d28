"""Frames read ahead on a second thread (reconstructors.wildslam.reader): same results, errors where they belong."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.reader import Prefetcher
from reconstructors.wildslam.slam import WildSlamReconstructor
from wildbench.core.colmap_model import model_poses
from wildbench.core.progress import null_progress
from wildbench.core.sequence import Sequence
from wildbench.core.timing import Stopwatch


def test_prefetcher_reads_on_one_worker_thread_and_raises_in_the_caller():
    threads, order = set(), []

    def read(f: int) -> int:
        threads.add(threading.get_ident())
        order.append(f)
        if f == 7:
            raise ValueError("frame 7 is corrupt")
        return 10 * f

    timer = Stopwatch(time.thread_time)
    with Prefetcher(read, timer) as reader:
        reader.prefetch([1, 2, 3])
        assert [reader(f) for f in (1, 2, 3, 4)] == [10, 20, 30, 40]
        reader.prefetch([7])
        with pytest.raises(ValueError, match="frame 7"):
            reader(7)
    assert order == [1, 2, 3, 4, 7] and len(threads) == 1 and threading.get_ident() not in threads
    assert [s.name for s in timer.stages] == ["read_wait"]


def test_reading_ahead_gives_the_same_reconstruction(tiny_sequence_dir, tmp_path):
    """threads=2 (default: masks and decoding on a second thread) and threads=1 give identical poses, and so
    does OpenCV on one thread (opencv_threads=1, the default) or on its own setting (0)."""
    import cv2

    seq = Sequence.load(tiny_sequence_dir)
    cv_before = cv2.getNumThreads()
    poses, stages = [], []
    for threads, cv_threads in ((1, 1), (2, 1), (2, 0)):
        out = WildSlamReconstructor(WildSlamConfig(threads=threads, opencv_threads=cv_threads, refine="off")
                                    ).reconstruct(seq, tmp_path / f"{threads}-{cv_threads}", 0, null_progress)
        poses.append([(p.frame_indices, p.R, p.t) for p in (model_poses(r, seq) for r in out.reconstructions)])
        stages.append({s.name for s in out.stages})
    (a,), (b,), (c,) = poses
    assert all(np.array_equal(x, y) for x, y in zip(a, b)) and all(np.array_equal(x, y) for x, y in zip(a, c))
    assert "read" in stages[0] and {"read", "read_wait"} <= stages[1]
    assert cv2.getNumThreads() == cv_before


def test_opencv_threads_holds_the_setting_inside_and_restores_it():
    import cv2

    from reconstructors.wildslam.opencv_threads import opencv_threads

    before = cv2.getNumThreads()
    with opencv_threads(1):
        assert cv2.getNumThreads() == 1
    assert cv2.getNumThreads() == before
    with opencv_threads(0):  # OpenCV's own setting, untouched
        assert cv2.getNumThreads() == before
    with pytest.raises(ValueError, match="opencv_threads"):
        WildSlamConfig(opencv_threads=-1)
