"""How far back the KLT front end tracks each edge from, and how often that succeeds, on one sequence.

Runs wildslam's trajectory (real-video condition, one thread, loops off) with the estimator's ``estimate``
wrapped: every edge asked for after initialisation is counted by how many frames before its target its chain's
reference lies (its last measured position, or its host) and whether it came out tracked.

    .venv/bin/python tools/klt_edge_ages.py SEQUENCE_FOLDER [KEY=VALUE ...]

KEY=VALUE pairs are wildslam ``--set`` options on top of the defaults used here.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.frontend import klt
from reconstructors.wildslam.slam import WildSlamReconstructor
from wildbench.core.progress import null_progress
from wildbench.core.sequence import Sequence

BINS = [(-10**9, 0, "backward (the new frame's patches into older frames)"), (1, 2, "1 (the frame before)"),
        (2, 3, "2"), (3, 6, "3-5"), (6, 10**9, "6 or more")]


def main(argv: list[str]) -> None:
    if not argv:
        sys.exit(__doc__)
    sequence = Sequence.load(argv[0])
    overrides = {"calib": "images", "depth": "off", "mask": "classical", "refine": "off", "threads": 1,
                 "loop": "off", **dict(kv.split("=", 1) for kv in argv[1:])}
    rows: list[np.ndarray] = []
    pairs: list[np.ndarray] = []
    original = klt.KLTEstimator.estimate

    def estimate(self, graph, edges):
        targets, weights = original(self, graph, edges)
        if len(edges) and graph.poses_valid:
            ref, _ = graph.observations(edges.patch, edges.frame)
            rows.append(np.c_[edges.frame - ref, ref == graph.host(edges.patch), weights > 0])
            pairs.append(np.unique(np.c_[ref, edges.frame], axis=0))
        return targets, weights

    klt.KLTEstimator.estimate = estimate
    try:
        with tempfile.TemporaryDirectory() as work:
            WildSlamReconstructor(WildSlamConfig.from_overrides(overrides)).reconstruct(
                sequence, Path(work), 0, null_progress)
    finally:
        klt.KLTEstimator.estimate = original
    table = np.concatenate(rows)
    age, from_host, tracked = table[:, 0], table[:, 1].astype(bool), table[:, 2].astype(bool)
    pair_age = np.concatenate(pairs) @ np.array([-1, 1])
    print(f"{sequence.root.name}: {len(table)} edges after initialisation, {len(pair_age)} frame pairs")
    print("| reference, frames before the target | edges | frame pairs | tracked (chained / from the host) |")
    print("|---|---|---|---|")
    for lo, hi, label in BINS:
        sel = (age >= lo) & (age < hi)
        share = [f"{tracked[sel & (from_host == h)].mean():.2f}" if (sel & (from_host == h)).any() else "-"
                 for h in (False, True)]
        n_pairs = int(((pair_age >= lo) & (pair_age < hi)).sum())
        print(f"| {label} | {int(sel.sum()):,} | {n_pairs:,} | {share[0]} / {share[1]} |")


if __name__ == "__main__":
    main(sys.argv[1:])
