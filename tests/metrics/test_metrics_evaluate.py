"""evaluate_run on oracle run folders, failure-aware scoring, the metrics CLI and the pure helpers."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from metrics import accuracy
from metrics.align import AlignmentError, align, umeyama
from metrics.evaluate import MetricsConfig, RunMetrics, auc_key, evaluate_run, read_metrics, write_metrics
from reconstructors.oracle import OracleConfig, OracleReconstructor
from wildbench.app.execute import execute
from wildbench.core.errors import ConfigError, InputError
from wildbench.core.run import RunResult, write_run
from wildbench.core.sequence import Sequence


def oracle(seq_dir, out, seed: int = 0, **config):
    seq = Sequence.load(seq_dir, check="none")
    execute(OracleReconstructor(OracleConfig(**config)), seq, out, seed=seed)
    return json.loads((out / "result.json").read_text())


@pytest.fixture(scope="module")
def runs(tiny_sequence_dir, tmp_path_factory):
    root = tmp_path_factory.mktemp("runs")
    specs = {"clean": {}, "transformed": {"transform": True, "focal_error": 0.1},
             "jump": {"jumps": 1, "jump_size": 40.0, "transform": True},
             "split": {"split": 2, "pose_noise": 0.1}, "noisy": {"pose_noise": 0.5},
             "dropped": {"drop": 0.5}}
    return {name: (root / name, oracle(tiny_sequence_dir, root / name, **cfg)) for name, cfg in specs.items()}


def test_clean_oracle_is_perfect(runs, tiny_sequence_dir):
    m = evaluate_run(runs["clean"][0], Sequence.load(tiny_sequence_dir, check="none"))
    n = len(Sequence.load(tiny_sequence_dir, check="none"))
    assert (m.status, m.n_registered, m.n_frames, m.n_models, m.n_breaks, m.n_rotation_jumps) == ("ok", n, n, 1, 0, 0)
    assert m.ate_rmse < 1e-9 and m.rpe_trans < 1e-9 and m.completeness == 1.0
    assert m.ate_penalised == pytest.approx(m.ate_rmse, abs=1e-12)
    assert m.focal_error_pct == pytest.approx(0.0, abs=1e-9)
    assert all(v > 99.9 for v in m.auc.values())
    assert m.path_length == pytest.approx(m.est_path_length, rel=1e-9)


def test_similarity_transform_and_focal_error(runs):
    m = evaluate_run(runs["transformed"][0])  # sequence from result.json
    assert m.ate_rmse < 1e-6 and m.rpe_rot_deg < 1e-6 and m.sim3_scale != pytest.approx(1.0)
    assert m.focal_error_pct == pytest.approx(10.0, rel=1e-9)
    assert all(v > 99.9 for v in m.auc.values())  # relative poses are gauge-free
    se3 = evaluate_run(runs["transformed"][0], config=MetricsConfig(alignment="se3"))
    assert se3.ate_rmse > 1e-3


def test_injected_jump_is_reported(runs):
    run_dir, result = runs["jump"]
    m = evaluate_run(run_dir)
    assert m.break_frames == result["details"]["injected"]["jump_frames"] and m.n_breaks == 1
    assert m.to_flat()["break_frames"] == ";".join(map(str, m.break_frames))
    assert m.ate_rmse > 0.05


def test_split_models(runs):
    m = evaluate_run(runs["split"][0])
    assert m.n_models == 2 and len(m.models) == 2 and sum(m.model_sizes) == m.n_registered_all == m.n_frames
    assert m.completeness == pytest.approx(m.model_sizes[0] / m.n_frames)
    assert all(mm.ate is not None and mm.rpe_trans is not None for mm in m.models)
    assert m.ate_rmse_all_models is not None and m.rpe_trans == m.models[0].rpe_trans
    assert m.to_flat()["model_sizes"] == ";".join(map(str, m.model_sizes))
    clean = evaluate_run(runs["clean"][0])
    assert m.auc[5.0] < clean.auc[5.0]  # pairs across the models score 180 deg


def test_incomplete_does_not_score_better(runs):
    noisy, dropped = evaluate_run(runs["noisy"][0]), evaluate_run(runs["dropped"][0])
    assert dropped.ate_rmse < noisy.ate_rmse  # plain ATE prefers the incomplete run ...
    assert dropped.ate_penalised > noisy.ate_penalised  # ... the penalised ATE does not
    assert dropped.completeness == pytest.approx(0.5) and noisy.completeness == 1.0
    assert dropped.auc[10.0] < noisy.auc[10.0]


def test_failed_run_gets_failed_metrics(runs, tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir, check="none")
    result = RunResult(status="timeout", method="slow", config={}, seed=0, error="ran past 600 s\ntrace",
                       sequence={"name": seq.name, "path": str(seq.root), "n_frames": len(seq)})
    write_run(tmp_path / "failed", result)
    m = evaluate_run(tmp_path / "failed")
    assert m.failed and m.status == "timeout" and m.error == "ran past 600 s"
    assert (m.n_registered, m.n_models, m.completeness) == (0, 0, 0.0)
    assert m.ate_rmse is None and m.ate_penalised > 0 and set(m.auc.values()) == {0.0}
    ok_flat = evaluate_run(runs["clean"][0]).to_flat()
    flat = m.to_flat()
    stage_keys = {k for k in ok_flat if k.startswith(("time_", "cpu_")) and k != "cpu_s"}
    assert set(flat) == set(ok_flat) - stage_keys  # the same stable columns
    assert all(isinstance(v, (int, float, str)) or v is None for v in flat.values())


def test_documented_columns_are_the_flat_columns(runs):
    import re

    import metrics.evaluate as ev

    documented = set(re.findall(r"^\* (.*?):", ev.__doc__, flags=re.M))
    names = {n for line in documented for n in re.findall(r"``([a-z0-9_<>]+)``", line)}
    flat = evaluate_run(runs["clean"][0]).to_flat()
    templated = {k for k in flat if re.fullmatch(r"(time|cpu)_.+_s|auc_.+deg", k) and k != "cpu_s"}
    assert names - {"time_<stage>_s", "cpu_<stage>_s", "auc_<T>deg"} == set(flat) - templated


def test_without_sequence_counts_images(runs, tmp_path):
    run_dir = tmp_path / "moved"
    shutil.copytree(runs["jump"][0], run_dir)
    data = json.loads((run_dir / "result.json").read_text())
    data["sequence"]["path"] = str(tmp_path / "gone")
    (run_dir / "result.json").write_text(json.dumps(data))
    m = evaluate_run(run_dir)
    assert not m.has_gt and m.ate_rmse is None and m.n_registered == 24 and m.notes
    assert m.break_frames == runs["jump"][1]["details"]["injected"]["jump_frames"]


def test_metrics_cli_writes_json(runs, tmp_path):
    from wildbench.app.cli import main

    run_dir = tmp_path / "cli"
    shutil.copytree(runs["jump"][0], run_dir)
    out = CliRunner().invoke(main, ["metrics", str(run_dir), "--json", "--set", "break_k=5"])
    assert out.exit_code == 0, out.output
    flat = json.loads(out.output)
    assert flat == read_metrics(run_dir) and flat["n_breaks"] == 1
    data = json.loads((run_dir / "metrics.json").read_text())
    assert data["config"]["break_k"] == 5 and "d_i-5..d_i+5" in data["definitions"]
    out = CliRunner().invoke(main, ["metrics", str(run_dir), "--set", "nope=1"])
    assert out.exit_code == 2 and "unknown config key(s) nope for the metrics config" in out.output
    out = CliRunner().invoke(main, ["metrics", str(tmp_path / "none")])
    assert out.exit_code == 2 and "no result.json" in out.output


def test_config_overrides_and_description():
    cfg = MetricsConfig.from_overrides({"break_tau": "7.5", "alignment": "se3", "auc_thresholds_deg": "2,20"})
    assert (cfg.break_tau, cfg.alignment, cfg.auc_thresholds_deg) == (7.5, "se3", (2.0, 20.0))
    text = cfg.describe()
    assert "> 7.5" in text and "se3" in text and "2°, 20°" in text
    for bad in ({"alignment": "affine"}, {"break_k": "0"}, {"break_k": "1.5"}, {"x": "1"}):
        with pytest.raises(ConfigError):
            MetricsConfig.from_overrides(bad)
    assert auc_key(5.0) == "auc_5deg" and auc_key(2.5) == "auc_2.5deg"


def test_write_and_read_metrics(tmp_path):
    m = RunMetrics(status="failed", error="boom", n_frames=10, completeness=0.0, auc_thresholds_deg=(1.0,),
                   auc={1.0: 0.0})
    write_metrics(tmp_path, m)
    assert read_metrics(tmp_path)["auc_1deg"] == 0.0
    (tmp_path / "metrics.json").write_text("{")
    with pytest.raises(InputError, match="metrics.json"):
        read_metrics(tmp_path)


# -- pure helpers ------------------------------------------------------------------------------------------------


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(50, 3))
    R = Rotation.random(random_state=1).as_matrix()
    y = 3.5 * x @ R.T + [1.0, -2.0, 0.5]
    sim = umeyama(x, y, with_scale=True)
    np.testing.assert_allclose(sim.R, R, atol=1e-12)
    assert sim.s == pytest.approx(3.5) and np.allclose(sim.apply_points(x), y)
    assert umeyama(x, y).s == 1.0 and align(x, y, "scale").R.tolist() == np.eye(3).tolist()
    with pytest.raises(AlignmentError):
        umeyama(np.zeros((5, 3)), y[:5])
    with pytest.raises(AlignmentError):
        umeyama(x[:1], y[:1])


def test_pose_auc_matches_the_recall_curve():
    np.testing.assert_allclose(accuracy.pose_auc([1.0, 2.0, 3.0, 4.0], [5.0, 2.0]), [60.0, 25.0])
    assert accuracy.pose_auc([180.0] * 3, [10.0])[0] == 0.0
    assert accuracy.pose_auc([0.0] * 3, [10.0])[0] == 100.0


def test_relative_pose_errors_are_gauge_free_and_fail_across_models():
    rng = np.random.default_rng(2)
    R_c2w = Rotation.random(6, random_state=3).as_matrix()
    C = rng.normal(size=(6, 3))
    from wildbench.core.geometry import invert

    R, t = invert(R_c2w, C)
    Q = Rotation.random(random_state=4).as_matrix()
    Re, te = invert(Q @ R_c2w, 2.0 * C @ Q.T + 1.0)
    i, j = accuracy.sample_pairs(6, 1000)
    assert len(i) == 30
    err = accuracy.relative_pose_errors(R, t, Re, te, np.zeros(6, int), i, j)
    assert err.max() < 1e-6
    model = np.array([0, 0, 0, 1, 1, -1])
    err = accuracy.relative_pose_errors(R, t, Re, te, model, i, j)
    assert np.all(err[(model[i] != model[j]) | (model[i] < 0)] == 180.0)
    assert len(accuracy.sample_pairs(1000, 500, seed=1)[0]) == 500


def test_scale_drift_and_penalty():
    C = np.column_stack([np.arange(101) * 0.1, np.zeros(101), np.zeros(101)])
    assert accuracy.scale_drift_pct(C, 3.0 * C, window=10) == pytest.approx(0.0, abs=1e-9)
    growing = C * (1.0 + 0.005 * np.arange(101))[:, None]
    assert accuracy.scale_drift_pct(C, growing, window=10) > 20.0
    assert accuracy.penalised_ate(np.array([0.1, 0.1]), 2, 5.0) == pytest.approx(0.1)
    assert accuracy.penalised_ate(np.array([0.1, 0.1]), 4, 1.0) == pytest.approx(np.sqrt(2.02 / 4))
    assert accuracy.focal_error_pct(110.0, 100, 200.0, 200) == pytest.approx(10.0)
    assert accuracy.rms_radius(np.array([[1.0, 0, 0], [-1.0, 0, 0]])) == pytest.approx(1.0)
