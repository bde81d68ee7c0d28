"""Depth maps from an external predictor into depth/ (``wildbench models import-depth``), read by depth=file and
recorded as learned depth; ground truth is never replaced and nothing is written on bad input."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from reconstructors.priors import make_depth_provider, resolve_priors
from reconstructors.priors.depth import DEPTH_SOURCE_FILE
from reconstructors.priors.external import import_depth
from tests.helpers.priors import DemoConfig, as_real_import
from wildbench.core.errors import InputError
from wildbench.core.sequence import Sequence


@pytest.fixture
def real(tiny_copy) -> Sequence:
    """The tiny room as a real import without a depth/ folder."""
    shutil.rmtree(tiny_copy / "depth")
    return as_real_import(tiny_copy, depth=False)


def _predictions(seq: Sequence, folder, *, size=None, name="{stem}.npy", inverse=False):
    """One synthetic prediction per frame (a ramp, frame-dependent), written as ``name``; returns the values."""
    folder.mkdir(parents=True, exist_ok=True)
    w, h = size or (seq.width, seq.height)
    values = {}
    for i, frame in enumerate(seq.frames):
        d = (1.0 + 0.1 * i + np.linspace(0, 2, w, dtype=np.float32)[None, :] * np.ones((h, 1), np.float32))
        values[i] = d
        path = folder / name.format(stem=frame.stem, index=i)
        if path.suffix == ".png":
            import cv2

            cv2.imwrite(str(path), np.round(d * 1000).astype(np.uint16))
        else:
            np.save(path, 1.0 / d if inverse else d)
    return values


def test_npy_predictions_become_depth_that_depth_file_reads_as_learned(real, tmp_path):
    values = _predictions(real, tmp_path / "pred")
    record = import_depth(real, tmp_path / "pred", predictor="some-model v1")
    assert record["frames"] == len(real) and record["missing"] == [] and record["kind"] == "learned"
    assert json.loads((real.root / "depth" / DEPTH_SOURCE_FILE).read_text())["predictor"] == "some-model v1"
    priors = resolve_priors(real, DemoConfig(depth="file"))
    assert priors.record["input"] == "learned-depth"
    assert priors.record["depth"]["source"]["predictor"] == "some-model v1"
    np.testing.assert_array_equal(priors.depth.depth(3), values[3])
    with pytest.raises(InputError, match="model's predictions"):  # not ground truth for the oracle
        make_depth_provider("oracle", Sequence.load(real.root))
    with pytest.raises(InputError, match="--overwrite"):
        import_depth(real, tmp_path / "pred")
    import_depth(real, tmp_path / "pred", overwrite=True, kind="sensor")
    assert resolve_priors(real, DemoConfig(depth="file")).record["input"] == "rgbd"


def test_png_millimetres_by_index_and_inverse_depth_at_another_size(real, tmp_path):
    values = _predictions(real, tmp_path / "png", size=(80, 60), name="{index:05d}.png")
    out = tmp_path / "depth_png"
    record = import_depth(real, tmp_path / "png", out=out, scale=0.001)
    assert record["source_sizes"] == ["80x60"] and record["pattern"] == "auto"
    d = np.load(out / f"{real.frames[2].stem}.npy")
    assert d.shape == (real.height, real.width) and d.dtype == np.float32
    np.testing.assert_allclose(d[::2, ::2], np.round(values[2] * 1000) / 1000, rtol=1e-6)  # nearest: 2x2 blocks
    provider = make_depth_provider("file", real, folder=out)
    np.testing.assert_array_equal(provider.depth(2), d)
    assert resolve_priors(real, DemoConfig(depth="file", depth_folder=str(out))).record["input"] == "learned-depth"
    inv = _predictions(real, tmp_path / "disp", name="disp_{index}.npy", inverse=True)
    import_depth(real, tmp_path / "disp", out=tmp_path / "depth_inv", pattern="disp_{index}.npy", scale=2.0,
                 inverse=True, resize="linear")
    np.testing.assert_allclose(np.load(tmp_path / "depth_inv" / f"{real.frames[4].stem}.npy"), 2.0 * inv[4], rtol=1e-5)


def test_bad_input_writes_nothing(real, tmp_path):
    _predictions(real, tmp_path / "for_real")
    (tmp_path / "for_real" / f"{real.frames[7].stem}.npy").unlink()
    with pytest.raises(InputError, match="no depth file for 1 of 24 frames"):
        import_depth(real, tmp_path / "for_real")
    assert not (real.root / "depth").exists()
    record = import_depth(real, tmp_path / "for_real", allow_missing=True)
    assert record["missing"] == [7] and np.isnan(np.load(real.root / "depth" / f"{real.frames[7].stem}.npy")).all()
    _predictions(real, tmp_path / "wide", size=(160, 90))
    with pytest.raises(InputError, match="another aspect ratio"):
        import_depth(real, tmp_path / "wide", out=tmp_path / "wide_out")
    assert not (tmp_path / "wide_out").exists() and not list(tmp_path.glob(".wide_out*"))
    with pytest.raises(InputError, match="no such folder"):
        import_depth(real, tmp_path / "absent")


def test_ground_truth_depth_folder_is_refused(tiny_sequence_dir, tmp_path):
    seq = Sequence.load(tiny_sequence_dir)  # a synthetic sequence: depth/ is its ground truth
    before = {p.name: p.stat().st_mtime_ns for p in (seq.root / "depth").iterdir()}
    _predictions(seq, tmp_path / "pred")
    with pytest.raises(InputError, match="never replaced"):
        import_depth(seq, tmp_path / "pred", overwrite=True)
    assert before == {p.name: p.stat().st_mtime_ns for p in (seq.root / "depth").iterdir()}
    import_depth(seq, tmp_path / "pred", out=tmp_path / "elsewhere")  # another folder is fine
    assert resolve_priors(seq, DemoConfig(depth="file", depth_folder=str(tmp_path / "elsewhere"))
                          ).record["input"] == "learned-depth"


def test_import_depth_command(real, tmp_path):
    from click.testing import CliRunner

    from wildbench.app.cli import main

    _predictions(real, tmp_path / "pred", name="{stem}.png")
    result = CliRunner().invoke(main, ["models", "import-depth", str(real.root), str(tmp_path / "pred"),
                                       "--scale", "0.001", "--predictor", "external"])
    assert result.exit_code == 0, result.output
    assert f"{len(real)} depth maps" in result.output and "--set depth=file" in result.output
    again = CliRunner().invoke(main, ["models", "import-depth", str(real.root), str(tmp_path / "pred")])
    assert again.exit_code == 2 and "--overwrite" in again.output
