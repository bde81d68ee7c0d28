"""One pass of the patch VO over an ordered list of frames (forward through the video, or backward).

:func:`track_frames` offers the frames of ``order`` to a :class:`~reconstructors.wildslam.slam.PatchVO` in
that order; tracking loss ends the current model and the next frame starts a new one.  The VO numbers frames
by their position in ``order`` (it assumes increasing indices), so a backward pass is the same code on a
reversed list; :class:`PassModel` maps the positions back to sequence frames.  Every frame that ends in no
model gets a kind and a reason (:class:`FrameOutcome`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np

from wildbench.progress import Progress

if TYPE_CHECKING:
    from reconstructors.wildslam.slam import PatchVO, VOStats


@dataclass(frozen=True, kw_only=True)
class FrameInput:
    """A frame as the VO sees it (working size), or why it cannot be used (``skip``)."""

    image: np.ndarray | None
    mask: np.ndarray | None
    depth: np.ndarray | None
    skip: str = ""  # non-empty: the frame is unusable (e.g. its mask keeps no pixel)


@dataclass(frozen=True, kw_only=True)
class FrameOutcome:
    """Why a frame is in no model: ``kind`` is a short category, ``reason`` a sentence."""

    kind: str
    reason: str

    def to_dict(self, frame: int) -> dict:
        return {"frame": int(frame), "kind": self.kind, "reason": self.reason}


@dataclass(kw_only=True, eq=False)
class PassModel:
    """One model of a pass: its VO and the sequence frame of each VO frame number."""

    vo: "PatchVO"
    order: np.ndarray  # VO frame number -> sequence frame

    def poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(sequence frames, R, t) of every frame the model accepted, sorted by sequence frame."""
        frames, R, t = self.vo.poses()
        seq = self.order[frames]
        perm = np.argsort(seq)
        return seq[perm], R[perm], t[perm]


@dataclass(kw_only=True)
class PassResult:
    """The models of one pass (in the order they started), their breaks and every unused frame's outcome."""

    models: list[PassModel] = field(default_factory=list)
    breaks: list[dict] = field(default_factory=list)  # {"frame": sequence frame, "reason"}
    attempts: list["VOStats"] = field(default_factory=list)
    outcomes: dict[int, FrameOutcome] = field(default_factory=dict)  # sequence frame -> outcome
    last_error: str = ""


def track_frames(order: np.ndarray, read: Callable[[int], FrameInput], new_vo: Callable[[], "PatchVO"],
                 progress: Progress, stage: str = "wildslam",
                 offered: Callable[["PatchVO", int, FrameInput], None] | None = None) -> PassResult:
    """Run the VO over the sequence frames ``order`` (see module doc).

    ``read(frame)`` gives a frame's input, ``new_vo()`` a fresh model, ``offered(vo, position, frame_input)``
    (optional) is called after a frame entered a model (the loop closer's hook).
    """
    from reconstructors.wildslam.slam import TrackingLost

    order = np.asarray(order, dtype=np.int64)
    out = PassResult()
    seen: dict[int, list[int]] = {}  # id(vo) -> sequence frames it was offered
    vo: PatchVO | None = None
    n = len(order)
    t0 = time.perf_counter()

    def offer(v: PatchVO, i: int, fi: FrameInput) -> None:
        seen.setdefault(id(v), []).append(int(order[i]))
        if v.step(i, fi.image, fi.mask, fi.depth) and offered is not None:
            offered(v, i, fi)

    def close(v: PatchVO, reason: str) -> None:
        """The attempt ``v`` ends; its frames get ``reason`` when it never initialised."""
        out.attempts.append(v.stats)
        if v.initialized:
            v.finish()
            out.models.append(PassModel(vo=v, order=order))
            return
        why = v.stats.init_error or reason or "the model ended before it could initialise"
        for f in seen.get(id(v), []):
            out.outcomes.setdefault(f, FrameOutcome(kind="init_failed", reason=f"no model started: {why}"))

    for i in range(n):
        f = int(order[i])
        fi = read(f)
        if fi.skip:
            out.outcomes[f] = FrameOutcome(kind="unusable", reason=fi.skip)
            progress(stage, i + 1, n)
            continue
        if vo is None:
            vo = new_vo()
        try:
            offer(vo, i, fi)
        except TrackingLost as lost:
            out.last_error = lost.reason
            if vo.initialized:  # the model ends before this frame; a new one starts with it
                vo.graph.forget(i)
                seen[id(vo)].remove(f)
                out.breaks.append({"frame": f, "reason": lost.reason})
                close(vo, lost.reason)
                vo = new_vo()
                try:
                    offer(vo, i, fi)
                except TrackingLost as again:
                    out.last_error = again.reason
                    seen[id(vo)].remove(f)
                    out.outcomes[f] = FrameOutcome(kind="tracking_lost", reason=again.reason)
                    close(vo, again.reason)
                    vo = None
            else:
                seen[id(vo)].remove(f)
                out.outcomes[f] = FrameOutcome(kind="tracking_lost", reason=lost.reason)
                close(vo, lost.reason)
                vo = None
        elapsed = time.perf_counter() - t0
        progress(stage, i + 1, n, fps=round((i + 1) / max(elapsed, 1e-9), 1))
    if vo is not None:
        close(vo, "")
    registered = {int(f) for m in out.models for f in m.poses()[0]}
    out.outcomes = {f: o for f, o in out.outcomes.items() if f not in registered}
    return out
