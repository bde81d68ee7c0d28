"""One pass of the patch VO over an ordered list of frames (forward through the video, or backward).

:func:`track_frames` offers the frames of ``order`` to a :class:`~reconstructors.wildslam.vo.PatchVO` in
that order.  When the current model loses tracking it first tries to relocalise the next frames against its
recent keyframes (:mod:`reconstructors.wildslam.relocalize`); when that fails for a run of frames the model
ends where tracking was lost, and a new one starts from that frame.  The VO numbers frames
by their position in ``order`` (it assumes increasing indices), so a backward pass is the same code on a
reversed list; :class:`PassModel` maps the positions back to sequence frames.  Every frame that ends in no
model gets a kind and a reason (:class:`FrameOutcome`).
"""

from __future__ import annotations

import time
from collections import deque
from itertools import islice
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Iterable

import numpy as np

from wildbench.core.progress import Progress

if TYPE_CHECKING:
    from reconstructors.wildslam.relocalize import Relocalizer
    from reconstructors.wildslam.vo import PatchVO, VOStats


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
    relocalizations: list[dict] = field(default_factory=list)  # {"frame", "lost_at", ...}: lost, then found
    attempts: list["VOStats"] = field(default_factory=list)
    outcomes: dict[int, FrameOutcome] = field(default_factory=dict)  # sequence frame -> outcome
    last_error: str = ""


@dataclass(kw_only=True)
class _LostRun:
    """Positions (in ``order``) offered since the current model lost tracking, none relocalised yet."""

    positions: list[int]
    reason: str


def track_frames(order: np.ndarray, read: Callable[[int], FrameInput], new_vo: Callable[[], "PatchVO"],
                 progress: Progress, stage: str = "wildslam",
                 offered: Callable[["PatchVO", int, FrameInput], None] | None = None,
                 relocalize: Callable[[], "Relocalizer"] | None = None, relocalize_frames: int = 0,
                 prefetch: Callable[[Iterable[int]], None] | None = None, ahead: int = 4) -> PassResult:
    """Run the VO over the sequence frames ``order`` (see module doc).

    ``read(frame)`` gives a frame's input, ``new_vo()`` a fresh model, ``offered(vo, position, frame_input)``
    (optional) is called after a frame entered a model (the loop closer's hook).  With ``relocalize`` (a
    factory of :class:`~reconstructors.wildslam.relocalize.Relocalizer`), a model that lost tracking first
    tries to relocalise each of the next ``relocalize_frames`` usable frames against its recent keyframes and
    goes on from the first that succeeds; only when all fail does a new model start, from the frame where
    tracking was lost (those frames are offered to it again).  ``prefetch(frames)`` (optional) is told the next
    ``ahead`` frames to be read before each frame is read (:class:`~reconstructors.wildslam.reader.Prefetcher`).
    """
    from reconstructors.wildslam.vo import TrackingLost

    order = np.asarray(order, dtype=np.int64)
    out = PassResult()
    seen: dict[int, list[int]] = {}  # id(vo) -> sequence frames it was offered
    vo: PatchVO | None = None
    lost: _LostRun | None = None
    relocalizer: Relocalizer | None = None
    n = len(order)
    queue = deque(range(n))
    t0 = time.perf_counter()

    def offer(v: PatchVO, i: int, fi: FrameInput, hint=None) -> None:
        seen.setdefault(id(v), []).append(int(order[i]))
        if v.step(i, fi.image, fi.mask, fi.depth, pose_hint=hint) and offered is not None:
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

    def give_up() -> None:
        """Relocalisation failed for the whole run: the model ends where it lost tracking, and the run's
        frames are offered to a new model."""
        nonlocal vo, lost
        assert vo is not None and lost is not None
        first = int(order[lost.positions[0]])
        out.breaks.append({"frame": first, "reason": lost.reason})
        for p in lost.positions:
            out.outcomes.pop(int(order[p]), None)
        close(vo, lost.reason)
        queue.extendleft(reversed(lost.positions))
        vo, lost = None, None

    def withdraw(v: PatchVO, i: int) -> None:
        """Position ``i`` raised TrackingLost while ``v`` took it: it leaves the model again."""
        v.graph.forget(i)
        seen[id(v)].remove(int(order[i]))

    def relocalize_or_give_up(i: int, fi: FrameInput) -> None:
        """One relocalisation attempt of the lost run; the run ends on success or after ``relocalize_frames``."""
        nonlocal lost
        if try_relocalize(i, fi):
            lost = None
        elif len(lost.positions) >= relocalize_frames:
            give_up()

    def try_relocalize(i: int, fi: FrameInput) -> bool:
        """Relocalise position ``i`` into the lost model and track it from there; whether it entered."""
        assert vo is not None and lost is not None and relocalizer is not None
        f = int(order[i])
        found, why = relocalizer(vo.graph, fi.image, fi.mask)
        if found is not None:
            try:
                offer(vo, i, fi, hint=(found.R, found.t))
            except TrackingLost as again:
                withdraw(vo, i)
                found, why = None, f"relocalised by PnP, then {again.reason}"
        if found is None:
            lost.positions.append(i)
            out.outcomes[f] = FrameOutcome(kind="tracking_lost", reason=(
                f"{lost.reason}; not relocalised: {why}"))
            return False
        skipped = [int(order[p]) for p in lost.positions]
        out.relocalizations.append({"frame": f, "lost_at": int(order[lost.positions[0]]) if lost.positions else f,
                                    "reason": lost.reason, "frames_not_relocalised": skipped, **found.to_dict()})
        return True

    while queue:
        i = queue.popleft()
        f = int(order[i])
        if prefetch is not None:
            prefetch([int(order[p]) for p in islice(queue, ahead)])
        fi = read(f)
        if fi.skip:
            out.outcomes[f] = FrameOutcome(kind="unusable", reason=fi.skip)
        elif lost is not None:
            relocalize_or_give_up(i, fi)
        else:
            if vo is None:
                vo = new_vo()
            try:
                offer(vo, i, fi)
            except TrackingLost as lost_now:
                out.last_error = lost_now.reason
                if vo.initialized:  # relocalise, or the model ends before this frame and a new one starts with it
                    withdraw(vo, i)
                    lost = _LostRun(positions=[], reason=lost_now.reason)
                    if relocalize is not None and relocalize_frames > 0:
                        relocalizer = relocalize()
                        relocalize_or_give_up(i, fi)
                    else:
                        lost.positions.append(i)
                        give_up()
                else:
                    seen[id(vo)].remove(f)
                    out.outcomes[f] = FrameOutcome(kind="tracking_lost", reason=lost_now.reason)
                    close(vo, lost_now.reason)
                    vo = None
        elapsed = time.perf_counter() - t0
        progress(stage, i + 1, n, fps=round((i + 1) / max(elapsed, 1e-9), 1))
        if not queue and lost is not None:
            give_up()
    if vo is not None:
        close(vo, "")
    registered = {int(f) for m in out.models for f in m.poses()[0]}
    out.outcomes = {f: o for f, o in out.outcomes.items() if f not in registered}
    return out
