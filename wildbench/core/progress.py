"""Progress reporting: algorithms call a callback, the CLI decides how to show it."""

from __future__ import annotations

import sys
import time
from typing import Protocol, TextIO


class Progress(Protocol):
    def __call__(self, stage: str, done: int, total: int | None = None, **info: object) -> None:
        """Report that ``done`` of ``total`` units of ``stage`` are finished."""


def null_progress(stage: str, done: int, total: int | None = None, **info: object) -> None:
    """A progress callback that shows nothing."""


class PrintProgress:
    """Prints ``stage done/total (rate/s, ETA)`` lines, at most every ``interval`` seconds per stage."""

    def __init__(self, stream: TextIO | None = None, interval: float = 2.0, prefix: str = ""):
        self.stream = stream or sys.stderr
        self.interval = interval
        self.prefix = prefix
        self._started: dict[str, tuple[float, int]] = {}
        self._last: dict[str, float] = {}

    def __call__(self, stage: str, done: int, total: int | None = None, **info: object) -> None:
        now = time.monotonic()
        start, start_done = self._started.setdefault(stage, (now, done))
        finished = total is not None and done >= total
        if not finished and now - self._last.get(stage, -1e9) < self.interval:
            return
        self._last[stage] = now
        elapsed = now - start
        rate = (done - start_done) / elapsed if elapsed > 0 else 0.0
        parts = [f"{self.prefix}{stage}: {done}" + (f"/{total}" if total is not None else "")]
        if rate > 0:
            parts.append(f"{rate:.1f}/s")
            if total is not None and not finished:
                parts.append(f"ETA {(total - done) / rate:.0f}s")
        parts += [f"{k}={v}" for k, v in info.items()]
        print("  ".join(parts), file=self.stream, flush=True)
