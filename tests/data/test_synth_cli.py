"""``wildbench datasets render``, the render cache and ``synth:`` dataset names."""

from __future__ import annotations

import json
import time

import pytest

from tests.conftest import run_cli
from wildbench.core.errors import InputError

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("args, words", [
    (["nosuch"], "unknown preset"),
    (["forward", "--size", "0x5"], "--size"),
    (["forward", "--size", "big"], "--size"),
    (["forward", "--frames", "-3"], "frames"),
    (["forward", "--frames", "ten"], "--frames"),
    (["forward", "--fps", "0"], "fps"),
    (["forward", "--spp", "0"], "spp"),
])
def test_bad_arguments_give_one_error_line_and_exit_2(args, words):
    proc = run_cli("datasets", "render", *args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and words in lines[0], proc.stderr


def test_unwritable_out_is_an_input_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    proc = run_cli("datasets", "render", "forward", "--out", str(blocker / "seq"))
    assert proc.returncode == 2 and proc.stderr.startswith("error:") and "not writable" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    proc = run_cli("datasets", "render", "forward", "--out", str(blocker))
    assert proc.returncode == 2 and "not a folder" in proc.stderr
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("keep me")
    proc = run_cli("datasets", "render", "forward", "--out", str(tmp_path / "mine"))
    assert proc.returncode == 2 and "refusing" in proc.stderr and (tmp_path / "mine" / "notes.txt").is_file()


def test_render_then_cached_second_call(tmp_path):
    out = tmp_path / "seq"
    args = ["datasets", "render", "loop", "--frames", "3", "--size", "64x36", "--fps", "5", "--seed", "4",
            "--spp", "1", "--out", str(out)]
    first = run_cli(*args)
    assert first.returncode == 0, first.stderr
    assert "render: 3/3" in first.stderr  # progress
    info = json.loads((out / "sequence.json").read_text())
    assert info["extra"]["config"] == {"preset": "loop", "frames": 3, "width": 64, "height": 36, "fps": 5.0,
                                       "seed": 4, "spp": 1, "fov": 70.0}
    assert sorted(p.name for p in out.iterdir()) == ["depth", "groundtruth.txt", "images", "instances", "masks",
                                                       "semantics", "sequence.json"]
    stamp = (out / "sequence.json").stat().st_mtime_ns
    start = time.monotonic()
    second = run_cli(*args)
    assert second.returncode == 0 and "up to date" in second.stdout
    assert (out / "sequence.json").stat().st_mtime_ns == stamp and time.monotonic() - start < 30
    listing = run_cli("datasets", "list")
    assert "synth:tour" in listing.stdout and "synth:loop?frames=3&size=64x36&fps=5&seed=4&spp=1" in listing.stdout


def test_dataset_names_render_on_first_use(tmp_path, monkeypatch):
    from wildbench.core.sequence import Sequence
    from wildbench.data.datasets import resolve_sequence
    from wildbench.data.synth.sources import parse_spec

    config = parse_spec("synth:rotation?frames=4&size=48x32&seed=2&spp=1")
    assert (config.preset, config.frames, config.width, config.height, config.seed, config.spp, config.fps) == (
        "rotation", 4, 48, 32, 2, 1, 10.0)
    assert parse_spec("synth:far").frames == 300 and parse_spec("synth:far").width == 512
    for bad, words in (("synth:nosuch", "unknown preset"), ("synth:far?colour=red", "unknown key"),
                       ("synth:far?size=1x", "size"), ("synth:far?frames=-1", "frames")):
        with pytest.raises(InputError, match=words):
            parse_spec(bad)
    folder = resolve_sequence("synth:rotation?frames=4&size=48x32&seed=2&spp=1")
    seq = Sequence.load(folder, check="decode")
    assert len(seq) == 4 and seq.has_poses and seq.intrinsics.width == 48
    stamp = (folder / "sequence.json").stat().st_mtime_ns
    assert resolve_sequence(config.spec()) == folder and (folder / "sequence.json").stat().st_mtime_ns == stamp
