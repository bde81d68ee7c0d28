"""The live view of a compare: the sequence x method matrix, running jobs (stage, frame rate) and an ETA.

:class:`MatrixState` is the pure bookkeeping (tested); :class:`LiveView`
draws it on a terminal (redrawn in place) or, when the stream is not a
terminal, as one line per finished run plus a status line now and then.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from typing import TextIO

from wildbench.app.runner.plan import Plan, RunTask

FINAL = ("ok", "failed", "timeout", "oom", "killed")


@dataclass(kw_only=True)
class Running:
    task: RunTask
    stage: str = "queued"
    done: int = 0
    total: int | None = None
    rate: float | None = None
    elapsed: float = 0.0


@dataclass(kw_only=True)
class MatrixState:
    """Status of every run of a plan: skipped (finished before), ok/failed/timeout/oom/killed, running, queued."""

    plan: Plan
    slots: int = 1
    status: dict[str, str] = field(default_factory=dict)  # key -> status
    durations: dict[str, list[float]] = field(default_factory=dict)  # label -> wall times of runs finished now
    running: dict[str, Running] = field(default_factory=dict)
    t0: float = field(default_factory=time.monotonic)

    def __post_init__(self) -> None:
        for task in self.plan.tasks:
            self.status.setdefault(task.key, "queued")

    def skip(self, task: RunTask, status: str) -> None:
        self.status[task.key] = f"skipped:{status}"

    def finish(self, task: RunTask, status: str, wall_s: float) -> None:
        self.status[task.key] = status
        self.running.pop(task.key, None)
        if status in FINAL:
            self.durations.setdefault(task.label, []).append(wall_s)

    def poll(self, pending: list[RunTask]) -> None:
        """Read the progress files of unfinished runs: those with one are running."""
        now = time.time()
        for task in pending:
            try:
                data = json.loads((task.state_dir / "progress.json").read_text())
            except (OSError, ValueError):
                self.running.pop(task.key, None)
                continue
            self.running[task.key] = Running(task=task, stage=str(data.get("stage")), done=int(data.get("done") or 0),
                                             total=data.get("total"), rate=data.get("rate"),
                                             elapsed=max(0.0, now - float(data.get("started") or now)))
            self.status[task.key] = "running"

    def counts(self) -> dict[str, int]:
        out = {"done": 0, "skipped": 0, "running": 0, "queued": 0, "ok": 0, "failed": 0}
        for task in self.plan.tasks:
            status = self.status[task.key]
            final = status.removeprefix("skipped:")
            if status.startswith("skipped:"):
                out["skipped"] += 1
            if final in FINAL:
                out["done"] += 1
                out["ok" if final == "ok" else "failed"] += 1
            elif status == "running":
                out["running"] += 1
            elif status == "queued":
                out["queued"] += 1
        return out

    def eta_s(self) -> float | None:
        """Remaining seconds: the mean time of each label's runs finished in this compare, over the slots."""
        all_times = [t for times in self.durations.values() for t in times]
        if not all_times:
            return None
        mean_all = sum(all_times) / len(all_times)
        work = 0.0
        for task in self.plan.tasks:
            status = self.status[task.key]
            if status in FINAL or status.startswith("skipped:") or status == "interrupted":
                continue
            times = self.durations.get(task.label)
            estimate = sum(times) / len(times) if times else mean_all
            if task.key in self.running:
                estimate = max(0.0, estimate - self.running[task.key].elapsed)
            work += estimate
        return work / max(1, self.slots)

    def cell(self, sequence: str, label: str) -> str:
        tasks = [t for t in self.plan.tasks if t.sequence == sequence and t.label == label]
        marks = []
        for t in tasks:
            s = self.status[t.key].removeprefix("skipped:")
            marks.append({"ok": "ok", "failed": "FAIL", "timeout": "TIME", "oom": "OOM", "killed": "KILL",
                          "running": "run", "queued": ".", "interrupted": "int"}.get(s, s))
        if len(set(marks)) == 1:
            return marks[0] if len(marks) == 1 else f"{len(marks)}x{marks[0]}"
        return "/".join(marks)

    def render(self) -> list[str]:
        """The matrix, the running jobs and a summary line."""
        labels = self.plan.labels
        names = [s.name for s in self.plan.sequences]
        width0 = max([len("sequence")] + [len(n) for n in names])
        widths = [max(len(label), *(len(self.cell(n, label)) for n in names)) for label in labels]
        lines = ["  ".join([f"{'sequence':<{width0}}"] + [f"{lab:<{w}}" for lab, w in zip(labels, widths)])]
        for name in names:
            lines.append("  ".join([f"{name:<{width0}}"] + [f"{self.cell(name, lab):<{w}}"
                                                          for lab, w in zip(labels, widths)]))
        for run in self.running.values():
            count = f"{run.done}" + (f"/{run.total}" if run.total is not None else "")
            rate = f" {run.rate:.1f} fr/s" if run.rate else ""
            lines.append(f"  running {run.task.name}: {run.stage} {count}{rate} ({run.elapsed:.0f} s)")
        c = self.counts()
        eta = self.eta_s()
        lines.append(f"{c['done']}/{len(self.plan.tasks)} done ({c['ok']} ok, {c['failed']} failed, "
                     f"{c['skipped']} from earlier), {c['running']} running, {c['queued']} queued, "
                     f"ETA {'?' if eta is None else f'{eta:.0f} s'}, {time.monotonic() - self.t0:.0f} s elapsed")
        return lines


class LiveView:
    """Draws a :class:`MatrixState`: in place on a terminal, else a line per event and a status line every so often."""

    def __init__(self, state: MatrixState, stream: TextIO | None = None, interval: float = 1.0,
                 status_every: float = 30.0):
        self.state = state
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.interval = interval
        self.status_every = status_every
        self._drawn = 0
        self._last = 0.0
        self._last_status = time.monotonic()

    def event(self, text: str) -> None:
        if self.tty:
            self._clear()
        print(text, file=self.stream, flush=True)
        if self.tty:
            self.draw(force=True)

    def _clear(self) -> None:
        if self._drawn:
            self.stream.write(f"\x1b[{self._drawn}F\x1b[J")
            self._drawn = 0

    def draw(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last < self.interval:
            return
        self._last = now
        if self.tty:
            self._clear()
            lines = self.state.render()
            self.stream.write("\n".join(lines) + "\n")
            self.stream.flush()
            self._drawn = len(lines)
        elif force or now - self._last_status >= self.status_every:
            self._last_status = now
            print(self.state.render()[-1], file=self.stream, flush=True)

    def close(self) -> None:
        """Leave the final matrix on screen."""
        if self.tty:
            self._clear()
        print("\n".join(self.state.render()), file=self.stream, flush=True)
