"""Captured program output: repeated lines collapsed into one with a count.

Libraries such as Ceres and COLMAP (glog) print the same warning hundreds of
times ("Linear solver failure ... dense Cholesky"); :func:`collapse_repeats`
keeps the first occurrence of a run of identical lines (or of a short block
of lines repeated back to back) and says how many times it was repeated.
glog lines compare without their date, time and thread id prefix.
:func:`collapsed_stderr` captures file descriptor 2 (what C++ libraries
write) into a file and shows it meanwhile with runs of repeated lines
collapsed.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import threading
from pathlib import Path
from typing import Iterator

#: Longest block of lines (repeated back to back) that is collapsed as one.
MAX_BLOCK = 4
#: Length of the one-line form of a failure reason (:func:`brief`).
BRIEF_CHARS = 300
#: How much of the end of a log file is read to collapse and keep its tail.
READ_END_BYTES = 4 << 20
#: How often captured output is shown while it is being captured (seconds).
RELAY_INTERVAL_S = 0.5
#: The part of a glog line that changes between identical messages: severity, date, time, thread id.
_GLOG_PREFIX = re.compile(r"^[IWEF](?:\d{4}){1,2} \d\d:\d\d:\d\d\.\d+\s+\d+\s+")


def _key(line: str) -> str:
    return _GLOG_PREFIX.sub(line[:1], line.rstrip())


def _repeats(keys: list[str], start: int, size: int) -> int:
    """How many times the block ``keys[start:start+size]`` occurs back to back from ``start``."""
    count = 1
    block = keys[start:start + size]
    while keys[start + count * size:start + (count + 1) * size] == block:
        count += 1
    return count


def collapse_repeats(text: str, max_block: int = MAX_BLOCK) -> str:
    """``text`` with every run of identical lines (or of a block of up to ``max_block`` lines) written once.

    One line repeated: ``<line> (repeated N times)``; a block of k lines: the
    block, then ``(the k lines above repeated N times)``.  Lines compare
    without trailing spaces and, for glog lines, without their timestamp.
    """
    lines = text.splitlines()
    keys = [_key(line) for line in lines]
    out: list[str] = []
    i = 0
    while i < len(lines):
        best_size, best_count = 1, 1
        for size in range(1, max_block + 1):
            if i + 2 * size > len(lines):
                break
            count = _repeats(keys, i, size)
            if count > 1 and count * size > best_count * best_size:
                best_size, best_count = size, count
        if best_count == 1:
            out.append(lines[i])
            i += 1
        elif best_size == 1:
            out.append(f"{lines[i].rstrip()} (repeated {best_count} times)")
            i += best_count
        else:
            out += lines[i:i + best_size]
            out.append(f"(the {best_size} lines above repeated {best_count} times)")
            i += best_size * best_count
    ending = "\n" if text.endswith(("\n", "\r")) and out else ""
    return "\n".join(out) + ending


def brief(text: str | None, limit: int = BRIEF_CHARS) -> str:
    """One line for a table: the first line of a multi-line reason and its last one (often what went wrong:
    ``command not found``, ``MemoryError``), joined by `` … ``, at most about ``limit`` characters."""
    lines = [line.strip() for line in (text or "").strip().splitlines() if line.strip()]
    if not lines:
        return ""
    first, last = lines[0], lines[-1]
    if len(lines) == 1:
        return first if len(first) <= limit else first[:limit - 1] + "…"
    half = max(20, (limit - 3) // 2)
    first = first if len(first) <= half else first[:half - 1] + "…"
    last = last if len(last) <= half else "…" + last[-(half - 1):]
    return f"{first} … {last}"


def read_end(path: str | Path, size: int = READ_END_BYTES) -> str:
    """The last ``size`` bytes of a log file as text, from a line start ("" when unreadable)."""
    try:
        with open(path, "rb") as handle:
            handle.seek(0, os.SEEK_END)
            length = handle.tell()
            handle.seek(max(0, length - size))
            data = handle.read()
    except OSError:
        return ""
    if length > size and b"\n" in data:
        data = data[data.index(b"\n") + 1:]
    return data.decode("utf-8", errors="replace")


def collapse_file(path: str | Path, max_bytes: int = READ_END_BYTES) -> bool:
    """Rewrite a finished log file with its repeated lines collapsed (files over ``max_bytes`` stay as they are).

    Returns whether the file was rewritten.
    """
    path = Path(path)
    try:
        if path.stat().st_size > max_bytes:
            return False
        text = path.read_text(errors="replace")
    except OSError:
        return False
    collapsed = collapse_repeats(text)
    if len(collapsed) >= len(text):
        return False
    try:
        path.write_text(collapsed)
    except OSError:
        return False
    return True


class RunCollapser:
    """Streaming form of :func:`collapse_repeats` for runs of one line: feed lines, get the lines to show."""

    def __init__(self) -> None:
        self._line: str | None = None
        self._key: str | None = None
        self._count = 0

    def feed(self, line: str) -> list[str]:
        key = _key(line)
        if key == self._key:
            self._count += 1
            return []
        out = self.flush()
        self._line, self._key, self._count = line.rstrip("\r\n"), key, 1
        return out

    def flush(self) -> list[str]:
        """The held line (with its count), if any; the next line starts a new run."""
        if self._line is None:
            return []
        line = self._line if self._count == 1 else f"{self._line.rstrip()} (repeated {self._count} times)"
        self._line, self._key, self._count = None, None, 0
        return [line]


class _Relay(threading.Thread):
    """Follows a capture file and writes its new lines, repeated ones collapsed, to a file descriptor."""

    def __init__(self, path: Path, fd: int, interval: float = RELAY_INTERVAL_S):
        super().__init__(daemon=True, name="stderr-relay")
        self.path, self.fd, self.interval = path, fd, interval
        self.done = threading.Event()
        self.collapser = RunCollapser()

    def _write(self, lines: list[str]) -> None:
        data = ("\n".join(lines) + "\n").encode() if lines else b""
        while data:
            try:
                data = data[os.write(self.fd, data):]
            except OSError:
                return

    def run(self) -> None:
        partial = b""
        with open(self.path, "rb") as handle:
            while True:
                stopping = self.done.wait(self.interval)
                data = handle.read()
                if data:
                    *lines, partial = (partial + data).split(b"\n")
                    for line in lines:
                        self._write(self.collapser.feed(line.decode("utf-8", errors="replace")))
                if stopping:
                    if partial:
                        self._write(self.collapser.feed(partial.decode("utf-8", errors="replace")))
                    self._write(self.collapser.flush())
                    return
                if not data:  # quiet for a while: show the held line
                    self._write(self.collapser.flush())


@contextlib.contextmanager
def collapsed_stderr(path: str | Path) -> Iterator[Path]:
    """Send file descriptor 2 (C++ libraries, Python, child programs) to ``path`` while the block runs, and
    show it on the real stderr as it comes, runs of repeated lines collapsed into one with a count.

    ``path`` keeps the full output.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(path, "wb") as capture:
            relay = _Relay(path, saved)
            os.dup2(capture.fileno(), 2)
            relay.start()
            try:
                yield path
            finally:
                sys.stderr.flush()
                os.dup2(saved, 2)
                relay.done.set()
                relay.join(timeout=10)
    finally:
        os.close(saved)
