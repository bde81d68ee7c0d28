"""Errors and warnings shared by the mask and depth providers.

Two kinds of bad input, handled differently:

- :class:`PriorFileError` (an :class:`~wildbench.core.errors.InputError`): a prior
  file is missing, unreadable or of the wrong size.  The message names the
  file; the run stops (CLI exit 2) because the input is broken.
- :class:`FrameUnusable`: the frame is fine but has no usable pixel (every
  pixel masked, no valid depth).  Callers skip the frame and go on, either by
  catching it or by calling a provider's ``*_or_none`` method, which emits a
  :class:`FrameSkippedWarning` and returns ``None``.
"""

from __future__ import annotations

from pathlib import Path

from wildbench.core.errors import InputError


class PriorFileError(InputError):
    """A mask or depth file for a frame is missing, unreadable or of the wrong size."""

    def __init__(self, path: str | Path | None, message: str, *, frame: int | None = None):
        super().__init__(path, message if frame is None else f"frame {frame}: {message}")
        self.frame = frame


class FrameUnusable(Exception):
    """Frame ``index`` has no usable pixel; skip it (with a warning) and go on."""

    def __init__(self, index: int, reason: str):
        super().__init__(f"frame {index}: {reason}")
        self.index = index
        self.reason = reason


class FrameSkippedWarning(UserWarning):
    """Emitted by the ``*_or_none`` methods when a frame is skipped."""
