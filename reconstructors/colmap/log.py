"""COLMAP's and GLOMAP's log, captured into the run folder, and the lines in it that say why a mapper failed."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Iterator

from wildbench.core.logs import collapse_repeats

#: Lines of the captured COLMAP log kept in the run folder.
LOG_TAIL_LINES = 400


class ColmapLog:
    """Collects what COLMAP writes to stderr (glog), stage by stage."""

    def __init__(self, path: Path):
        self.path = path
        self.path.write_text("")

    @contextlib.contextmanager
    def capture(self, stage: str) -> Iterator[None]:
        """Redirect file descriptor 2 into the log while pycolmap runs."""
        import sys

        sys.stderr.flush()
        with open(self.path, "ab") as log:
            log.write(f"==== {stage}\n".encode())
            log.flush()
            saved = os.dup(2)
            try:
                os.dup2(log.fileno(), 2)
                yield
            finally:
                os.dup2(saved, 2)
                os.close(saved)

    def text(self, since_stage: str | None = None) -> str:
        text = self.path.read_text(errors="replace")
        if since_stage is not None:
            marker = f"==== {since_stage}\n"
            if marker in text:
                text = text[text.rindex(marker):]
        return text

    def tail(self, lines: int = LOG_TAIL_LINES) -> str:
        """The last ``lines`` lines, repeated lines collapsed into one with a count."""
        return "\n".join(collapse_repeats(self.text()).splitlines()[-lines:])


#: Informational COLMAP log messages that say why mapping stopped or failed.
REASON_MARKERS = ("No good initial", "Discarding", "failed", "Failed", "Cannot", "not enough", "Not enough")


def log_reason_lines(text: str, limit: int = 6) -> list[str]:
    """Why COLMAP gave up, from a glog excerpt: warning/error lines and the informational lines
    with a :data:`REASON_MARKERS` phrase, message part only, de-duplicated, the last ``limit``."""
    out: list[str] = []
    for line in text.splitlines():
        if not (line[:1] in ("I", "W", "E", "F") and line[1:2].isdigit() and "]" in line):
            continue
        message = line.split("]", 1)[1].strip().lstrip("=> ").strip()
        if not message:
            continue
        if line[0] != "I" or any(marker in message for marker in REASON_MARKERS):
            if message in out:
                out.remove(message)
            out.append(message)
    return out[-limit:]
