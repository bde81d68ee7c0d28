"""The project's own CI regression gate: a small synthetic compare against the stored baseline.

A planted regression must fail the gate (tests/reports/test_reports.py); this test fails when a change makes any
built-in reconstructor register fewer frames, produce more models or breaks, a worse ATE beyond 10 %, or
run more than 4x slower than the baseline in ``tests/gate/baseline.json`` on the suite
``tests/gate/ci_suite.toml`` (see that file for how to rewrite the baseline after an intended change).
"""

from pathlib import Path

import pytest

from tests.conftest import run_cli

GATE = Path(__file__).parent / "gate"


@pytest.mark.slow
def test_ci_regression_gate(tmp_path):
    out = tmp_path / "gate"
    proc = run_cli("compare", "--suite", str(GATE / "ci_suite.toml"), "--out", str(out), "--jobs", "2",
                   "--no-report")
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    proc = run_cli("regress", str(out), "--baseline", str(GATE / "baseline.json"), "--tolerance", "wall_s=3")
    assert proc.returncode == 0, "regression gate failed:\n" + proc.stdout + proc.stderr
