"""Online place recognition over keyframes (paper Sec. III-C).

Each new keyframe's global descriptor (unit L2 norm, e.g. VLAD from
:mod:`reconstructors.retrieval`, or a learned NetVLAD behind the same
:class:`~reconstructors.retrieval.descriptors.GlobalDescriptor` interface) is
compared by cosine similarity with every keyframe at least ``skip`` frames
older (paper code: 50).  The top-1 match counts if its score is at least
``min_score``.  A loop is *proposed* when ``consecutive`` (3) successive
query keyframes each have a match **and their matched keyframes are
consistent** with each other (consecutive matches at most
``match_window`` frames apart; the paper's code checks only the query side).
After a proposal, no other loop is proposed for queries within
``suppress`` frames of it whose match lies within ``suppress`` frames of the
accepted match (non-maximum suppression of nearby loops); the caller marks
whether geometric verification accepted it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(kw_only=True)
class LoopDetectorConfig:
    skip: int = field(default=50, metadata={"help": "only match keyframes at least this many frames older (paper code: 50)"})
    min_score: float = field(default=0.5, metadata={"help": "minimum cosine similarity of the top-1 match"})
    consecutive: int = field(default=3, metadata={"help": "successive matching queries needed (paper: 3)"})
    match_window: int = field(default=15, metadata={"help": "max frame distance between consecutive matches"})
    suppress: int = field(default=30, metadata={"help": "suppress other loops within this many frames (NMS)"})


@dataclass(kw_only=True, frozen=True)
class LoopCandidate:
    query_frame: int
    match_frame: int
    score: float
    #: The supporting (query, match) frame pairs, oldest first.
    support: tuple[tuple[int, int], ...]


class LoopDetector:
    """Keeps keyframe descriptors and proposes loops as keyframes arrive (frame indices increase)."""

    def __init__(self, config: LoopDetectorConfig | None = None):
        self.config = config or LoopDetectorConfig()
        self._frames: list[int] = []
        self._descriptors: list[np.ndarray] = []
        self._streak: list[tuple[int, int, float]] = []
        self._accepted: list[tuple[int, int]] = []

    def __len__(self) -> int:
        return len(self._frames)

    @property
    def frames(self) -> list[int]:
        """Frame indices of the keyframes described so far, in order."""
        return list(self._frames)

    def query(self, frame: int, descriptor: np.ndarray) -> tuple[int, float] | None:
        """Top-1 older keyframe ``(frame, score)`` for a descriptor, or None."""
        if not self._frames:
            return None
        frames = np.asarray(self._frames)
        older = frames <= frame - self.config.skip
        if not older.any():
            return None
        scores = np.stack(self._descriptors)[older] @ np.asarray(descriptor, dtype=np.float32)
        best = int(np.argmax(scores))
        return int(frames[older][best]), float(scores[best])

    def _suppressed(self, query: int, match: int) -> bool:
        s = self.config.suppress
        return any(abs(query - q) <= s and abs(match - m) <= s for q, m in self._accepted)

    def add(self, frame: int, descriptor: np.ndarray) -> LoopCandidate | None:
        """Add a keyframe; return a loop candidate when the consecutive rule fires."""
        if self._frames and frame <= self._frames[-1]:
            raise ValueError(f"keyframes must arrive in frame order ({frame} after {self._frames[-1]})")
        found = self.query(frame, descriptor)
        self._frames.append(int(frame))
        self._descriptors.append(np.asarray(descriptor, dtype=np.float32))
        if found is None or found[1] < self.config.min_score or self._suppressed(frame, found[0]):
            self._streak = []
            return None
        match, score = found
        if self._streak and abs(match - self._streak[-1][1]) > self.config.match_window:
            self._streak = []  # the matched side jumped: not the same place
        self._streak.append((int(frame), match, score))
        if len(self._streak) < self.config.consecutive:
            return None
        support = tuple((q, m) for q, m, _ in self._streak[-self.config.consecutive:])
        best_q, best_m, best_s = max(self._streak[-self.config.consecutive:], key=lambda x: x[2])
        self._streak = []
        return LoopCandidate(query_frame=best_q, match_frame=best_m, score=best_s, support=support)

    def mark_accepted(self, candidate: LoopCandidate) -> None:
        """Record a geometrically verified loop, for non-maximum suppression."""
        self._accepted.append((candidate.query_frame, candidate.match_frame))
