"""``wildbench compare`` input handling: suites, validation before any run, run keys, the table helpers."""

from __future__ import annotations

import json
import shutil
import textwrap

import pandas as pd
import pytest

from tests.conftest import run_cli
from wildbench.app.runner.plan import make_plan
from wildbench.app.runner.results import aggregate, input_condition
from wildbench.app.runner.suite import default_suite, load_suite, methods_from_names, parse_suite
from wildbench.app.runner.view import MatrixState
from wildbench.core.errors import InputError, WildbenchError


def _suite(tmp_path, body: str):
    path = tmp_path / "suite.toml"
    path.write_text(textwrap.dedent(body))
    return path


@pytest.fixture
def seq(tiny_sequence_dir, tmp_path):
    target = tmp_path / "seqs" / "seq-a"
    shutil.copytree(tiny_sequence_dir, target)
    return target


def test_suite_parses_with_relative_sequences_and_method_tables(seq, tmp_path):
    path = _suite(tmp_path, """
        sequences = ["seqs/seq-a"]
        seeds = 3
        timeout = 12.5
        memory_limit = 2

        [methods.clean]
        method = "oracle"

        [methods.noisy]
        method = "oracle"
        pose_noise = 2.0
        split = 2
    """)
    suite = load_suite(path)
    assert suite.seeds == [0, 1, 2] and suite.timeout == 12.5 and suite.memory_limit == 2.0
    assert [(m.label, m.method, m.config) for m in suite.methods] == [
        ("clean", "oracle", {}), ("noisy", "oracle", {"pose_noise": 2.0, "split": 2})]
    plan = make_plan(suite, tmp_path / "out")
    assert len(plan.tasks) == 1 * 2 * 3
    assert plan.sequences[0].path == str(seq.resolve())
    assert {t.timeout_s for t in plan.tasks} == {12.5} and {t.memory_limit_gb for t in plan.tasks} == {2.0}
    noisy = [t for t in plan.tasks if t.label == "noisy"][0]
    assert noisy.config["pose_noise"] == 2.0 and noisy.config["drift"] == 0.0  # full config, defaults included
    assert plan.tasks[0].run_dir == (tmp_path / "out").resolve() / "runs" / "tiny" / "clean" / "seed-0"
    # explicit seed lists
    assert parse_suite('sequences=["x"]\nseeds=[3, 7]\n[methods.a]\nmethod="oracle"\n', "s").seeds == [3, 7]


def test_run_keys_follow_sequence_method_config_seed(seq, tmp_path):
    suite = parse_suite(textwrap.dedent(f"""
        sequences = ["{seq}"]
        seeds = 2
        [methods.a]
        method = "oracle"
        [methods.b]
        method = "oracle"
        [methods.c]
        method = "oracle"
        pose_noise = 0.1
    """), "s")
    plan = make_plan(suite, tmp_path / "out")
    keys = {(t.label, t.seed): t.key for t in plan.tasks}
    assert keys[("a", 0)] == keys[("b", 0)]  # same method and config: same result, whatever the label
    assert keys[("a", 0)] != keys[("a", 1)] != keys[("c", 1)]
    assert len({keys[("a", 0)], keys[("c", 0)], keys[("a", 1)]}) == 3
    assert make_plan(suite, tmp_path / "elsewhere").tasks[0].key == plan.tasks[0].key  # not the folder
    other = tmp_path / "seq-changed"
    shutil.copytree(seq, other)
    (other / "groundtruth.txt").write_text((other / "groundtruth.txt").read_text() + "\n")
    suite.sequences = [str(other)]
    assert make_plan(suite, tmp_path / "out").tasks[0].key != plan.tasks[0].key


BAD_SUITES = {
    "syntax": ('sequences = ["a"\n', "not valid TOML"),
    "top_key": ('sequences = ["{seq}"]\nseed = 3\n[methods.a]\nmethod = "oracle"\n', "unknown top-level key(s) seed"),
    "no_sequences": ('[methods.a]\nmethod = "oracle"\n', "sequences: expected a non-empty list"),
    "no_methods": ('sequences = ["{seq}"]\n', "no methods"),
    "no_method_key": ('sequences = ["{seq}"]\n[methods.a]\npose_noise = 1\n', "[methods.a]: missing method"),
    "unknown_method": ('sequences = ["{seq}"]\n[methods.a]\nmethod = "nosuch"\n', "unknown method 'nosuch'"),
    "unknown_key": ('sequences = ["{seq}"]\n[methods.a]\nmethod = "oracle"\npose_nois = 1\n',
                    "[methods.a]: unknown config key(s) pose_nois"),
    "bad_value": ('sequences = ["{seq}"]\n[methods.a]\nmethod = "oracle"\ndrop = 2.0\n', "drop=2.0 must be in [0, 1)"),
    "bad_type": ('sequences = ["{seq}"]\n[methods.a]\nmethod = "oracle"\njumps = "many"\n', "is not an integer"),
    "bad_seeds": ('sequences = ["{seq}"]\nseeds = 0\n[methods.a]\nmethod = "oracle"\n', "need at least one seed"),
    "bad_timeout": ('sequences = ["{seq}"]\ntimeout = -1\n[methods.a]\nmethod = "oracle"\n', "timeout = -1"),
    "bad_label": ('sequences = ["{seq}"]\n[methods."a b"]\nmethod = "oracle"\n', "label 'a b'"),
    "twice": ('sequences = ["{seq}", "{seq}"]\n[methods.a]\nmethod = "oracle"\n', "is listed twice"),
    "twin": ('sequences = ["{seq}", "{seq}/."]\n[methods.a]\nmethod = "oracle"\n', "is the same sequence as"),
    "missing_seq": ('sequences = ["/nonexistent/seq"]\n[methods.a]\nmethod = "oracle"\n',
                    "no such sequence folder or dataset name"),
}


@pytest.mark.parametrize("case", sorted(BAD_SUITES))
def test_malformed_suites_are_rejected_before_any_run(case, seq, tmp_path):
    body, message = BAD_SUITES[case]
    path = tmp_path / "suite.toml"
    path.write_text(body.replace("{seq}", str(seq)))
    with pytest.raises(InputError) as info:
        make_plan(load_suite(path), tmp_path / "out")
    assert message in str(info.value)
    if case != "syntax":
        return
    out = tmp_path / "out"  # through the CLI: one error line, exit 2, nothing written
    proc = run_cli("compare", "--suite", str(path), "--out", str(out))
    assert proc.returncode == 2 and message in proc.stderr and not out.exists()


def test_bad_command_lines_are_rejected_before_running(seq, tmp_path):
    from wildbench.app.runner.suite import Suite, methods_from_names

    corrupt = tmp_path / "seqs" / "corrupt"
    shutil.copytree(seq, corrupt)
    bad_image = sorted((corrupt / "images").iterdir())[3]
    bad_image.write_bytes(b"not an image")
    cases = [
        ([str(seq), str(corrupt)], ["oracle"], {}, f"{bad_image}: unreadable or corrupt image"),
        ([str(seq)], ["oracle", "nosuch"], {}, "unknown method 'nosuch'"),
        ([str(tmp_path / "missing")], ["oracle"], {}, "no such sequence folder"),
        ([str(seq)], ["oracle"], {"timeout": 0.0}, "--timeout 0"),
        ([str(seq)], ["oracle"], {"memory_limit": -1.0}, "--memory-limit -1"),
    ]
    for sequences, methods, limits, message in cases:
        with pytest.raises(WildbenchError) as info:
            make_plan(Suite(sequences=sequences, methods=methods_from_names(methods)), tmp_path / "out", **limits)
        assert message in str(info.value)
    with pytest.raises(WildbenchError, match="oracle given twice"):
        methods_from_names(["oracle", "oracle"])
    out = tmp_path / "out"  # the command line: one error line, exit 2, nothing written
    proc = run_cli("compare", "--sequences", str(seq), str(corrupt), "--methods", "oracle", "--out", str(out))
    assert proc.returncode == 2 and proc.stderr.startswith("error:") and "unreadable or corrupt image" in proc.stderr
    assert not out.exists()
    (tmp_path / "notcompare").mkdir()
    (tmp_path / "notcompare" / "precious.txt").write_text("keep")
    proc = run_cli("compare", "--sequences", str(seq), "--methods", "oracle", "--out", str(tmp_path / "notcompare"))
    assert proc.returncode == 2 and "is not a compare folder" in proc.stderr
    assert sorted(p.name for p in (tmp_path / "notcompare").iterdir()) == ["precious.txt"]


def test_multi_value_options(seq, tmp_path):
    from click.testing import CliRunner

    from wildbench.app.cli import main

    result = CliRunner().invoke(main, ["compare", "--sequences", str(seq), str(tmp_path / "nope"), "--methods",
                                       "oracle", "--out", str(tmp_path / "o")])
    assert result.exit_code == 2 and "nope: no such sequence folder" in result.output
    result = CliRunner().invoke(main, ["compare", "--sequences", "--methods", "oracle"])
    assert result.exit_code == 2 and "--sequences needs at least one value" in result.output


def test_default_suite_holds_every_builtin_but_command():
    from wildbench.app import registry

    suite = default_suite()
    methods = {m.method for m in suite.methods}
    builtins = {n for n, ep in registry.available().items() if ep.value.startswith("reconstructors.")}
    assert methods == builtins - {"command"} and "oracle" in methods
    assert suite.sequences and all(isinstance(s, str) for s in suite.sequences)
    # wildslam as on real video (defaults) and, labelled, with the simulated priors from ground truth
    by_label = {m.label: m for m in suite.methods}
    assert by_label["wildslam"].method == "wildslam" and by_label["wildslam"].config == {}
    simulated = by_label["wildslam+simulated-depth"]
    assert simulated.method == "wildslam" and simulated.config == {"depth": "oracle"}
    registry.build(simulated.method, simulated.config)
    # --methods without --suite picks the default suite's labels, other names are reconstructors
    picked = methods_from_names(["wildslam+simulated-depth", "colmap"], suite)
    assert [(m.label, m.method, m.config) for m in picked] == [
        ("wildslam+simulated-depth", "wildslam", {"depth": "oracle"}), ("colmap", "colmap", {})]


def test_matrix_state_counts_cells_and_eta(seq, tmp_path):
    suite = parse_suite(f'sequences = ["{seq}"]\nseeds = 2\n[methods.a]\nmethod = "oracle"\n'
                        '[methods.b]\nmethod = "oracle"\nsplit = 2\n', "s")
    plan = make_plan(suite, tmp_path / "out")
    state = MatrixState(plan=plan, slots=2)
    a0, a1, b0, b1 = plan.tasks
    state.skip(a0, "ok")
    state.finish(a1, "failed", 4.0)
    assert state.counts() == {"done": 2, "skipped": 1, "running": 0, "queued": 2, "ok": 1, "failed": 1}
    assert state.cell("tiny", "a") == "ok/FAIL" and state.cell("tiny", "b") == "2x."
    assert state.eta_s() == pytest.approx((4.0 + 4.0) / 2)  # label b has no time yet: the mean of all
    state.finish(b0, "ok", 2.0)
    assert state.eta_s() == pytest.approx(2.0 / 2)
    b1.state_dir.mkdir(parents=True)
    (b1.state_dir / "progress.json").write_text(json.dumps(
        {"pid": 1, "started": 0, "stage": "map", "done": 5, "total": 24, "rate": 2.5}))
    state.poll([b1])
    lines = state.render()
    assert "running tiny x b seed 1: map 5/24 2.5 fr/s" in "\n".join(lines)
    assert lines[-1].startswith("3/4 done (2 ok, 1 failed, 1 from earlier), 1 running, 0 queued")


def test_aggregate_over_seeds():
    runs = pd.DataFrame({"sequence": ["s"] * 3 + ["t"], "method": ["a"] * 4, "method_name": ["oracle"] * 4,
                         "seed": [0, 1, 2, 0], "status": ["ok", "ok", "failed", "ok"],
                         "n_registered": [10, 20, 0, 5], "ate_rmse": [0.1, 0.3, None, 0.2],
                         "machine_cores": [2, 2, 2, 2]})
    agg = aggregate(runs).set_index("sequence")
    assert agg.loc["s", "n_runs"] == 3 and agg.loc["s", "n_ok"] == 2 and agg.loc["s", "seeds"] == "0,1,2"
    assert agg.loc["s", "n_registered_mean"] == pytest.approx(10.0)
    assert agg.loc["s", "n_registered_std"] == pytest.approx(10.0)
    assert (agg.loc["s", "n_registered_min"], agg.loc["s", "n_registered_max"]) == (0, 20)
    assert agg.loc["s", "ate_rmse_mean"] == pytest.approx(0.2)  # failed runs have no ATE
    assert agg.loc["t", "n_registered_mean"] == 5 and pd.isna(agg.loc["t", "n_registered_std"])
    assert "machine_cores_mean" not in agg.columns and "seed_mean" not in agg.columns


def test_input_condition_column_and_its_aggregate():
    assert input_condition({"details": {"priors": {"input": "rgbd", "depth": {"depth": "file"}}}}) == "rgbd"
    # run folders written before priors recorded their input: taken from the depth prior used
    assert input_condition({"details": {"priors": {"depth": {"depth": "oracle"}}}}) == "simulated-depth"
    assert input_condition({"details": {"priors": {"depth": {"depth": "off"}}}}) == "monocular"
    assert input_condition({"details": {}}) is None and input_condition({}) is None  # no priors recorded
    runs = pd.DataFrame({"sequence": ["s", "s", "s"], "method": ["a", "a", "b"], "method_name": ["wildslam"] * 2
                         + ["oracle"], "seed": [0, 1, 0], "status": ["ok", "failed", "ok"],
                         "input": ["rgbd", None, None]})
    agg = aggregate(runs).set_index("method")
    assert agg.loc["a", "inputs"] == "rgbd" and pd.isna(agg.loc["b", "inputs"])


def test_code_version_follows_the_reconstructor_source(tmp_path, monkeypatch):
    import importlib
    import sys

    from wildbench.app.runner.plan import code_version

    pkg = tmp_path / "mymethods"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    body = ("from reconstructors.oracle import OracleReconstructor\n\n"
            "class Mine(OracleReconstructor):\n    name = 'mine'\n")
    (pkg / "mine.py").write_text(body)
    monkeypatch.syspath_prepend(str(tmp_path))
    first = code_version(importlib.import_module("mymethods.mine").Mine)
    (pkg / "mine.py").write_text(body + "# a change\n")
    del sys.modules["mymethods.mine"]
    second = code_version(importlib.import_module("mymethods.mine").Mine)
    assert first != second and first.startswith("wildbench-") and "+mine-src" in first
    (pkg / "mine.py").write_text(body + "    version = '2.1'\n")
    del sys.modules["mymethods.mine"]
    assert code_version(importlib.import_module("mymethods.mine").Mine).endswith("+mine-2.1")
    del sys.modules["mymethods.mine"], sys.modules["mymethods"]
