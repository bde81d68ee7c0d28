"""A reason per frame outside the largest model: oracle runs, reconstructor-given reasons, failed runs, the CLI."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from metrics.evaluate import evaluate_run, read_metrics, write_metrics
from metrics.unregistered import (IN_OTHER_MODEL, NOT_REGISTERED, RUN_FAILED, counts_column, counts_line, explain,
                                  explain_run, parse_counts_column)
from reconstructors.oracle import OracleConfig, OracleReconstructor
from wildbench.app.execute import execute
from wildbench.core.run import RunResult, write_run
from wildbench.core.sequence import Sequence


def oracle(seq_dir, out, seed: int = 0, **config) -> dict:
    """Run the oracle into ``out`` and return its result.json."""
    seq = Sequence.load(seq_dir, check="none")
    execute(OracleReconstructor(OracleConfig(**config)), seq, out, seed=seed)
    return json.loads((out / "result.json").read_text())


@pytest.fixture(scope="module")
def runs(tiny_sequence_dir, tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("unregistered")
    specs = {"clean": {}, "split_drop": {"split": 2, "drop": 0.25}, "dropped": {"drop": 0.5}}
    return {name: (root / name, oracle(tiny_sequence_dir, root / name, **cfg)) for name, cfg in specs.items()}


def with_details(run_dir, target, **details) -> dict:
    """A copy of ``run_dir`` at ``target`` with ``details`` merged into its result.json."""
    shutil.copytree(run_dir, target)
    data = json.loads((target / "result.json").read_text())
    data["details"].update(details)
    (target / "result.json").write_text(json.dumps(data))
    return data


def test_everything_registered_has_no_reasons(runs):
    m = evaluate_run(runs["clean"][0])
    assert m.n_registered == m.n_frames and m.unregistered == {} and m.unregistered_frames == []
    assert m.to_flat()["unregistered_reasons"] is None


def test_split_and_dropped_frames(runs):
    run_dir, result = runs["split_drop"]
    m = evaluate_run(run_dir)
    assert m.n_models == 2
    in_other = m.model_sizes[1]
    missing = m.n_frames - m.n_registered_all
    assert m.unregistered == {IN_OTHER_MODEL: in_other, NOT_REGISTERED: missing}
    assert m.to_flat()["unregistered_reasons"] == f"in_other_model={in_other};not_registered={missing}"
    assert sum(m.unregistered.values()) == m.n_frames - m.n_registered
    dropped = set(result["details"]["injected"]["dropped_frames"])
    no_model = {e["frame"] for e in m.unregistered_frames if e["kind"] == NOT_REGISTERED}
    assert no_model == dropped  # every frame has ground truth, so only the dropped ones are in no model
    assert all(e["reason"] for e in m.unregistered_frames)


def test_reconstructor_reasons_per_frame(runs, tmp_path):
    run_dir, result = runs["dropped"]
    dropped = sorted(result["details"]["injected"]["dropped_frames"])
    given = [{"frame": f, "kind": "before_start" if k < 3 else "tracking_lost", "reason": f"frame {f} lost"}
             for k, f in enumerate(dropped[:-1])]  # the last dropped frame has no entry
    given.append({"frame": 1000, "kind": "gap", "reason": "outside the sequence"})  # ignored
    registered = next(f for f in range(100) if f not in dropped)
    given.append({"frame": registered, "kind": "masked", "reason": "but registered"})  # ignored: registered
    with_details(run_dir, tmp_path / "run", unregistered_frames=given, unregistered_reason="tracking was lost")
    m = evaluate_run(tmp_path / "run")
    assert m.unregistered == {"before_start": 3, "tracking_lost": len(dropped) - 4, NOT_REGISTERED: 1}
    assert m.to_flat()["unregistered_reasons"] == (f"before_start=3;not_registered=1;"
                                                   f"tracking_lost={len(dropped) - 4}")
    by_frame = {e["frame"]: e for e in m.unregistered_frames}
    assert sorted(by_frame) == dropped and by_frame[dropped[0]]["reason"] == f"frame {dropped[0]} lost"
    assert "tracking was lost" in by_frame[dropped[-1]]["reason"]
    write_metrics(tmp_path / "run", m)
    full = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert full["metrics"]["unregistered_frames"] == m.unregistered_frames and "unregistered_frames" not in full["flat"]
    assert parse_counts_column(read_metrics(tmp_path / "run")["unregistered_reasons"]) == m.unregistered


def test_other_model_wins_over_a_given_reason(runs, tmp_path):
    run_dir, _ = runs["split_drop"]
    m0 = evaluate_run(run_dir)
    other = next(e["frame"] for e in m0.unregistered_frames if e["kind"] == IN_OTHER_MODEL)
    with_details(run_dir, tmp_path / "run", unregistered_frames=[{"frame": other, "kind": "gap", "reason": "x"}])
    assert evaluate_run(tmp_path / "run").unregistered == m0.unregistered


def test_failed_run_every_frame_run_failed(tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir, check="none")
    result = RunResult(status="oom", method="big", config={}, seed=0, error="out of memory\ntrace",
                       sequence={"name": seq.name, "path": str(seq.root), "n_frames": len(seq)})
    write_run(tmp_path / "failed", result)
    m = evaluate_run(tmp_path / "failed")
    assert m.unregistered == {RUN_FAILED: len(seq)} and m.to_flat()["unregistered_reasons"] == f"run_failed={len(seq)}"
    assert m.unregistered_frames[0]["reason"] == "the run ended oom: out of memory"


def test_metrics_cli_prints_counts(runs, tmp_path):
    from wildbench.app.cli import main

    run_dir = tmp_path / "cli"
    shutil.copytree(runs["split_drop"][0], run_dir)
    m = evaluate_run(run_dir)
    out = CliRunner().invoke(main, ["metrics", str(run_dir)])
    assert out.exit_code == 0, out.output
    counts = m.unregistered
    line = f"unregistered: in_other_model {counts[IN_OTHER_MODEL]}, not_registered {counts[NOT_REGISTERED]}"
    assert line in out.output.splitlines()
    out = CliRunner().invoke(main, ["metrics", str(run_dir), "--json"])
    assert json.loads(out.output)["unregistered_reasons"] == counts_column(m.unregistered)
    clean = CliRunner().invoke(main, ["metrics", str(runs["clean"][0])])
    assert "unregistered: none" in clean.output.splitlines()


# -- the pure reader ---------------------------------------------------------------------------------------------


def test_explain_kinds_ties_and_malformed_entries():
    details = {"unregistered_frames": [{"frame": 0, "kind": "before start!", "reason": ""}, {"frame": "1"},
                                       {"kind": "gap"}, "junk", {"frame": True, "kind": "masked"},
                                       {"frame": 9, "kind": None}]}
    u = explain(10, [np.array([5, 6]), np.array([2, 3]), np.array([3, 4, 4])], details)
    assert u.counts() == {"before_start": 1, IN_OTHER_MODEL: 3, NOT_REGISTERED: 4}  # model 0 wins the tie
    assert u.frames.tolist() == [0, 1, 2, 3, 4, 7, 8, 9]
    kinds = dict(zip(u.frames.tolist(), u.kinds.tolist()))
    assert kinds[0] == "before_start" and kinds[3] == IN_OTHER_MODEL and kinds[9] == NOT_REGISTERED
    assert "model 1" in u.reasons[u.frames.tolist().index(3)]  # the larger of the other models holding it


def test_explain_edge_cases():
    assert len(explain(5, [np.arange(5)])) == 0 and explain(0, []).counts() == {}
    assert explain(4, []).counts() == {NOT_REGISTERED: 4}
    assert explain(None, [np.array([0, 3])]).counts() == {NOT_REGISTERED: 2}  # frames up to the last known one
    assert explain_run({"status": "timeout", "sequence": {"n_frames": 3}}, []).counts() == {RUN_FAILED: 3}
    result = RunResult(status="ok", method="m", config={}, seed=0, sequence={"n_frames": 4},
                       details={"unregistered_frames": [{"frame": 3, "kind": "gap", "reason": "r"}]})
    assert explain_run(result, [np.arange(3)]).to_list() == [{"frame": 3, "kind": "gap", "reason": "r"}]


def test_column_format():
    assert counts_column({"in_other_model": 3, "before_start": 12, "gap": 0}) == "before_start=12;in_other_model=3"
    assert counts_column({}) is None and parse_counts_column(None) == {}
    assert parse_counts_column("before_start=12;in_other_model=3") == {"before_start": 12, "in_other_model": 3}
    assert counts_line({"in_other_model": 3, "before_start": 12}) == "unregistered: before_start 12, in_other_model 3"


def test_results_table_keeps_the_column(runs, tiny_sequence_dir, tmp_path):
    import pandas as pd

    from wildbench.app.runner.results import aggregate, arrow_safe, metrics_columns

    seq = Sequence.load(tiny_sequence_dir, check="none")
    write_run(tmp_path / "failed", RunResult(status="failed", method="x", config={}, seed=0, error="boom",
                                             sequence={"n_frames": len(seq)}))
    dirs = {"clean": runs["clean"][0], "split_drop": runs["split_drop"][0], "failed": tmp_path / "failed"}
    rows = [{**metrics_columns(run_dir, seq if name != "failed" else None), "method": name, "method_name": name}
            for name, run_dir in dirs.items()]
    table = arrow_safe(pd.DataFrame(rows))
    table.to_parquet(tmp_path / "results.parquet", index=False)
    back = pd.read_parquet(tmp_path / "results.parquet").set_index("method")["unregistered_reasons"]
    assert pd.isna(back["clean"]) and back["failed"] == f"run_failed={len(seq)}"
    assert back["split_drop"].startswith("in_other_model=")
    assert not any(c.startswith("unregistered_reasons_") for c in aggregate(table).columns)  # text: not averaged
