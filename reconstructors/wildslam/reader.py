"""Frames read ahead of the VO on a background thread.

Reading a frame (decode, the classical people and sky masks, the depth prior) does not depend on the VO's
state, and its heavy parts (OpenCV's HOG, image decoding) release the GIL, so with ``threads >= 2`` a
:class:`Prefetcher` reads the next frames of a pass while the VO tracks the current one.  Every read goes
through its one worker thread, in the order asked for, so a mask provider is never called from two threads at
once, and each frame's input is the one reading in line gives.  Its stages are timed with the worker thread's
own CPU clock (``Stopwatch(time.thread_time)``); the time the VO spent waiting for a frame is the stage
``read_wait``.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from typing import Callable, Generic, Iterable, TypeVar

from wildbench.core.timing import Stopwatch

T = TypeVar("T")


class Prefetcher(Generic[T]):
    """``read(frame)`` run on one background thread for frames announced by :meth:`prefetch`."""

    def __init__(self, read: Callable[[int], T], timer: Stopwatch):
        self._read = read
        self._timer = timer
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="wildslam-read")
        self._pending: dict[int, Future] = {}

    def prefetch(self, frames: Iterable[int]) -> None:
        """Start reading ``frames`` (those not already pending), in order."""
        for f in frames:
            if int(f) not in self._pending:
                self._pending[int(f)] = self._pool.submit(self._read, int(f))

    def __call__(self, frame: int) -> T:
        """Frame ``frame``'s input (read now on the worker when it was not announced); its errors are raised
        here, in the caller's thread."""
        future = self._pending.pop(int(frame), None) or self._pool.submit(self._read, int(frame))
        with self._timer.stage("read_wait"):
            return future.result()

    def close(self) -> None:
        """Drop frames announced but not read yet and stop the worker."""
        for future in self._pending.values():
            future.cancel()
        self._pending.clear()
        self._pool.shutdown(wait=True)

    def __enter__(self) -> "Prefetcher[T]":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
