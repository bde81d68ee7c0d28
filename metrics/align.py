"""Trajectory alignment modes as evo's: ``-a`` (SE(3)), ``-as`` (Sim(3)) and ``-s`` (the Sim(3)'s scale alone),
on :func:`wildbench.core.alignment.umeyama`."""

from __future__ import annotations

from typing import Literal

import numpy as np

from wildbench.core.alignment import AlignmentError, Similarity, umeyama

__all__ = ["ALIGNMENTS", "Alignment", "AlignmentError", "Similarity", "align", "umeyama"]

Alignment = Literal["none", "se3", "sim3", "scale"]
ALIGNMENTS: tuple[str, ...] = ("none", "se3", "sim3", "scale")


def align(est: np.ndarray, ref: np.ndarray, mode: Alignment = "sim3") -> Similarity:
    """The transform to apply to ``est`` centres for alignment ``mode``.

    ``none`` is the identity, ``se3`` rigid Umeyama, ``sim3`` Umeyama with
    scale, ``scale`` the Sim(3) scale alone (evo's ``-s``).
    """
    if mode == "none":
        return Similarity()
    if mode not in ALIGNMENTS:
        raise ValueError(f"unknown alignment {mode!r}; known: {', '.join(ALIGNMENTS)}")
    sim = umeyama(est, ref, with_scale=mode in ("sim3", "scale"))
    if mode == "scale":
        return Similarity(s=sim.s)
    return sim
