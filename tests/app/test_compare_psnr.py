"""The PSNR proxy as a compare column: psnr.json is read into the row; the suite key is validated."""

import pytest

from metrics.psnr import PsnrConfig, psnr_for_run, write_psnr
from reconstructors.oracle import OracleReconstructor
from wildbench.app.execute import execute
from wildbench.app.runner.results import metrics_columns
from wildbench.app.runner.suite import parse_suite
from wildbench.core.errors import InputError
from wildbench.core.sequence import Sequence


def test_psnr_json_becomes_columns(tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir)
    run = tmp_path / "run"
    execute(OracleReconstructor(), seq, run)
    assert "psnr_proxy_avg" not in metrics_columns(run, seq)
    small = PsnrConfig(width=32, grid_size=24, samples_per_ray=16, iterations=30, rays_per_batch=256)
    write_psnr(run, psnr_for_run(run, seq, small))
    columns = metrics_columns(run, seq)
    assert columns["psnr_proxy_avg"] > 5 and columns["ssim_proxy_avg"] is not None


def test_suite_psnr_key(tmp_path):
    text = 'sequences = ["tiny"]\npsnr = true\n[methods.oracle]\nmethod = "oracle"\n'
    assert parse_suite(text, "suite.toml", base_dir=tmp_path).psnr is True
    with pytest.raises(InputError, match="psnr"):
        parse_suite(text.replace("true", "\"yes\""), "suite.toml", base_dir=tmp_path)
