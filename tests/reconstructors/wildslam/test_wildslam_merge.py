"""wildslam: a model started after a tracking loss joins the earlier one when it sees the same places."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from metrics.evaluate import evaluate_run
from tests.conftest import run_cli
from wildbench.core.geometry import look_at_w2c
from wildbench.data.tiny import make_tiny_sequence

WALK, BLACK = 40, 10


@pytest.fixture(scope="module")
def loss_then_return(tmp_path_factory):
    """A 40-frame walk, 10 black frames (tracking is lost), then the same walk again 10 cm to the side."""
    u = np.linspace(0.0, 1.0, WALK)

    def walk(offset: float):
        eye = np.stack([0.6 * np.sin(2.0 * u) + offset, -2.0 + 3.0 * u, 1.5 + 0.15 * np.sin(5.0 * u)], axis=1)
        target = eye + np.stack([np.sin(0.6 * u - 0.3), np.ones_like(u), -0.1 * np.ones_like(u)], axis=1)
        return look_at_w2c(eye, target, up=(0.0, 0.0, 1.0))

    (R1, t1), (R2, t2) = walk(0.0), walk(0.1)
    R = np.concatenate([R1, np.repeat(R1[-1:], BLACK, 0), R2])
    t = np.concatenate([t1, np.repeat(t1[-1:], BLACK, 0), t2])
    seq = make_tiny_sequence(tmp_path_factory.mktemp("merge") / "return", width=160, height=120, poses=(R, t))
    for i in range(WALK, WALK + BLACK):
        path = seq.image_path(i)
        cv2.imwrite(str(path), np.zeros_like(cv2.imread(str(path))))
    return seq.root


def _run(seq, out, merge: str) -> dict:
    proc = run_cli("run", "wildslam", str(seq), "--out", str(out), "--set", "refine=off", "--set", f"merge={merge}")
    assert proc.returncode == 0, proc.stderr
    return json.loads((out / "result.json").read_text())["details"]


def test_a_return_after_a_tracking_loss_merges_the_two_models(loss_then_return, tmp_path):
    off = _run(loss_then_return, tmp_path / "off", "off")
    assert off["frames_per_model"] == [WALK, WALK] and off["merges"] == []

    on = _run(loss_then_return, tmp_path / "on", "on")
    assert on["frames_per_model"] == [2 * WALK]
    (merge,) = on["merges"]
    assert merge["via"] == "place recognition" and merge["into_start"] == 0 and merge["merged_start"] == WALK + BLACK
    assert merge["frames_added"] == WALK and merge["agreeing"] >= 2 and merge["inliers"] >= 25
    assert 0.8 < merge["scale"] < 1.25  # both models start with the same two-view geometry
    # one pose-graph optimisation over both: every agreeing pair a loop edge, odometry within each side
    pgo = merge["pgo"]
    assert pgo["converged"] and pgo["loop_edges"] == merge["agreeing"] and pgo["odometry_edges"] == 2 * WALK - 2
    assert pgo["final_cost"] < pgo["initial_cost"]
    # the black frames stay out, each with its reason
    lost = on["unregistered_frames"]
    assert [u["frame"] for u in lost] == list(range(WALK, WALK + BLACK))
    assert all(u["kind"] == "tracking_lost" and "trackable patches" in u["reason"] for u in lost)
    flat = evaluate_run(tmp_path / "on").to_flat()
    assert flat["n_models"] == 1 and flat["n_registered"] == 2 * WALK
    assert flat["unregistered_reasons"] == f"tracking_lost={BLACK}"
    # one consistent trajectory: both walks in one frame (0.17 % of the path measured)
    assert flat["ate_rmse_pct_path"] < 1.0
