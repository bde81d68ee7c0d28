"""Per-stage wall/CPU timing and peak memory of the current process."""

from __future__ import annotations

import resource
import time
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable, Iterator


@dataclass(kw_only=True)
class StageTiming:
    name: str
    wall_s: float
    cpu_s: float  # this process plus finished child processes


def _cpu_seconds() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def peak_rss_mb() -> float:
    """Peak resident set size of this process (MiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def peak_rss_children_mb() -> float:
    """Peak resident set size of the largest finished child process (MiB)."""
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0


class Stopwatch:
    """Collects :class:`StageTiming` entries; a stage entered twice accumulates.

    CPU seconds come from ``cpu_clock``: by default this process and its finished children (``getrusage``);
    ``time.process_time`` is cheaper where a stage is entered many times a second and starts no child,
    ``time.thread_time`` counts only the calling thread (stages timed on two threads at once).
    """

    def __init__(self, cpu_clock: Callable[[], float] | None = None) -> None:
        self._stages: dict[str, StageTiming] = {}
        self._cpu = cpu_clock or _cpu_seconds

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        wall0, cpu0 = time.perf_counter(), self._cpu()
        try:
            yield
        finally:
            self.add(name, time.perf_counter() - wall0, self._cpu() - cpu0)

    def add(self, name: str, wall_s: float, cpu_s: float) -> None:
        if name in self._stages:
            self._stages[name].wall_s += wall_s
            self._stages[name].cpu_s += cpu_s
        else:
            self._stages[name] = StageTiming(name=name, wall_s=wall_s, cpu_s=cpu_s)

    @property
    def stages(self) -> list[StageTiming]:
        return list(self._stages.values())
