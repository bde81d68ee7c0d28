"""Why frames are not in the largest model: one reason kind and one sentence per frame, counts per kind.

Every sequence frame outside the largest model (most registered frames, the first on ties, as in
:mod:`metrics.evaluate`) gets a kind, the first that applies:

* ``in_other_model``: another model registered it;
* the kind of its entry in the reconstructor's ``details["unregistered_frames"]`` (a list of
  ``{"frame": int, "kind": str, "reason": str}``, e.g. wildslam's ``masked``, ``before_start``,
  ``tracking_lost``, ``refine_lost``, ``gap``);
* ``not_registered``: in no model and no per-frame reason given (colmap, glomap, command, oracle); a
  model-level ``details["unregistered_reason"]`` is kept as its sentence when there is one.

A run whose status is not ``ok`` gives every frame the kind ``run_failed``.  Kinds are reduced to
``[A-Za-z0-9_]`` so that the ``kind=count;...`` column (:func:`counts_column`) parses back.
Pure python/numpy; reads plain ``result.json`` contents (a mapping or a ``RunResult``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import numpy as np

from metrics import robustness

IN_OTHER_MODEL = "in_other_model"
NOT_REGISTERED = "not_registered"
RUN_FAILED = "run_failed"
DETAILS_KEY = "unregistered_frames"
MODEL_REASON_KEY = "unregistered_reason"


@dataclass(frozen=True)
class Unregistered:
    """Frames outside the largest model (ascending), with a kind and a sentence each."""

    frames: np.ndarray  # int64 frame indices
    kinds: np.ndarray  # object array of str, one per frame
    reasons: np.ndarray  # object array of str, one per frame

    def __len__(self) -> int:
        return int(len(self.frames))

    def counts(self) -> dict[str, int]:
        """Frames per kind, kinds sorted."""
        kinds, counts = np.unique(self.kinds.astype(str), return_counts=True)
        return {str(k): int(c) for k, c in zip(kinds, counts)}

    def to_list(self) -> list[dict[str, Any]]:
        """``[{"frame", "kind", "reason"}, ...]`` in frame order, as in ``details["unregistered_frames"]``."""
        return [{"frame": int(f), "kind": str(k), "reason": str(r)}
                for f, k, r in zip(self.frames, self.kinds, self.reasons)]


def clean_kind(kind: Any) -> str:
    """A reason kind reduced to ``[A-Za-z0-9_]`` (``not_registered`` when empty)."""
    return re.sub(r"[^A-Za-z0-9_]+", "_", str(kind or "")).strip("_") or NOT_REGISTERED


def _is_entry(entry: Any) -> bool:
    """A ``{"frame": int, ...}`` mapping (a bool is not a frame)."""
    frame = entry.get("frame") if isinstance(entry, Mapping) else None
    return isinstance(frame, (int, np.integer)) and not isinstance(frame, bool)


def reported(details: Mapping[str, Any] | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames, kinds and sentences of ``details["unregistered_frames"]`` (malformed entries skipped)."""
    entries = (details or {}).get(DETAILS_KEY) or []
    rows = []
    for entry in entries if isinstance(entries, list) else []:
        if _is_entry(entry):
            kind = clean_kind(entry.get("kind"))
            rows.append((int(entry["frame"]), kind, str(entry.get("reason") or kind.replace("_", " "))))
    frames = np.array([r[0] for r in rows], dtype=np.int64)
    return frames, np.array([r[1] for r in rows], dtype=object), np.array([r[2] for r in rows], dtype=object)


def _field(result: Any, key: str, default: Any = None) -> Any:
    """``result[key]`` of a mapping or ``result.key`` of a ``RunResult``."""
    if isinstance(result, Mapping):
        return result.get(key, default)
    return getattr(result, key, default)


def _frame_count(n_frames: int | None, frame_sets: list[np.ndarray], reported_frames: np.ndarray) -> int:
    """``n_frames``, or without it one past the largest frame index known (a lower bound)."""
    if n_frames is not None:
        return int(n_frames)
    known = [np.asarray(f, dtype=np.int64) for f in frame_sets] + [reported_frames]
    known = np.concatenate(known) if known else np.zeros(0, np.int64)
    return int(known.max()) + 1 if len(known) else 0


def _model_of(n: int, frame_sets: list[np.ndarray], largest: int | None) -> np.ndarray:
    """Per frame, the model holding it (-1: none): the largest model first, then larger models before smaller."""
    model_of = np.full(n, -1, dtype=np.int64)
    sizes = robustness.model_sizes(frame_sets, n)
    order = np.argsort(-sizes, kind="stable")
    if largest is not None:
        order = np.concatenate([[largest], order[order != largest]])
    for k in order[::-1]:  # the first in order is written last and wins
        frames = np.asarray(frame_sets[k], dtype=np.int64)
        model_of[frames[(frames >= 0) & (frames < n)]] = k
    return model_of


def _failed(n: int, status: str, error: str | None) -> Unregistered:
    """Every frame ``run_failed``, the sentence naming the status and the error's first line."""
    why = f"the run ended {status}" + (f": {error.strip().splitlines()[0]}" if error and error.strip() else "")
    return Unregistered(frames=np.arange(n, dtype=np.int64), kinds=np.full(n, RUN_FAILED, dtype=object),
                        reasons=np.full(n, why, dtype=object))


def _no_model_reason(details: Mapping[str, Any] | None) -> str:
    """The sentence of a frame in no model without a per-frame reason."""
    said = str((details or {}).get(MODEL_REASON_KEY) or "").strip()
    return "in no model; " + (f"the reconstructor says: {said}" if said else "the reconstructor gave no reason")


def explain(n_frames: int | None, frame_sets: Iterable[np.ndarray], details: Mapping[str, Any] | None = None,
            *, status: str = "ok", error: str | None = None) -> Unregistered:
    """Reasons for every frame in ``[0, n_frames)`` not in the largest of ``frame_sets`` (models in folder order)."""
    frame_sets = [np.asarray(f, dtype=np.int64).ravel() for f in frame_sets]
    rep_frames, rep_kinds, rep_reasons = reported(details)
    n = _frame_count(n_frames, frame_sets, rep_frames)
    if status != "ok":
        return _failed(n, status, error)
    sizes = robustness.model_sizes(frame_sets, n)
    largest = robustness.largest_model(sizes)
    model_of = _model_of(n, frame_sets, largest)
    kinds = np.full(n, NOT_REGISTERED, dtype=object)
    reasons = np.full(n, _no_model_reason(details), dtype=object)
    inside = (rep_frames >= 0) & (rep_frames < n)
    kinds[rep_frames[inside]], reasons[rep_frames[inside]] = rep_kinds[inside], rep_reasons[inside]
    in_largest = model_of == largest if largest is not None else np.zeros(n, dtype=bool)
    other = (model_of >= 0) & ~in_largest
    kinds[other] = IN_OTHER_MODEL
    reasons[other] = [f"registered in model {k} ({sizes[k]} frames), not in the largest model {largest} "
                      f"({sizes[largest]} frames)" for k in model_of[other]]
    out = np.flatnonzero(~in_largest)
    return Unregistered(frames=out.astype(np.int64), kinds=kinds[out], reasons=reasons[out])


def explain_run(result: Any, frame_sets: Iterable[np.ndarray], n_frames: int | None = None) -> Unregistered:
    """:func:`explain` from a run's ``result.json`` contents (mapping or ``RunResult``) and its models' frames."""
    if n_frames is None:
        n_frames = (_field(result, "sequence") or {}).get("n_frames")
    return explain(n_frames, frame_sets, _field(result, "details") or {}, status=str(_field(result, "status", "ok")),
                   error=_field(result, "error"))


def counts_column(counts: Mapping[str, int]) -> str | None:
    """``before_start=12;in_other_model=3`` (kinds sorted, zero counts left out), None when there is none."""
    items = sorted((str(k), int(v)) for k, v in counts.items() if int(v) > 0)
    return ";".join(f"{k}={v}" for k, v in items) or None


def parse_counts_column(text: str | None) -> dict[str, int]:
    """The counts of a :func:`counts_column` string (``{}`` for None or empty)."""
    if not text or not isinstance(text, str):
        return {}
    pairs = (item.split("=", 1) for item in text.split(";") if "=" in item)
    return {k: int(v) for k, v in pairs}


def counts_line(counts: Mapping[str, int]) -> str:
    """``unregistered: before_start 12, in_other_model 3`` (``unregistered: none`` when empty)."""
    items = sorted((str(k), int(v)) for k, v in counts.items() if int(v) > 0)
    return "unregistered: " + (", ".join(f"{k} {v}" for k, v in items) or "none")
