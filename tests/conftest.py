"""Shared fixtures: small sequences made by the tests, and the shared real clips."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("WILDBENCH_SHARED", REPO.parent / "shared"))


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory, monkeypatch):
    """Each test session uses its own dataset cache and an empty Hugging Face cache, never the user's, and no
    test calls the model hub (HF_HUB_OFFLINE=1: nothing waits on the network)."""
    monkeypatch.setenv("WILDBENCH_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path_factory.getbasetemp() / "hf_hub"))


@pytest.fixture(scope="session")
def tiny_sequence_dir(tmp_path_factory) -> Path:
    """The embedded tiny sequence, made once per session (read-only: copy before changing)."""
    from wildbench.data.tiny import make_tiny_sequence

    folder = tmp_path_factory.mktemp("tiny") / "tiny"
    make_tiny_sequence(folder)
    return folder


@pytest.fixture
def tiny_copy(tiny_sequence_dir, tmp_path) -> Path:
    """A private, writable copy of the tiny sequence."""
    target = tmp_path / "seq"
    shutil.copytree(tiny_sequence_dir, target)
    return target


@pytest.fixture(scope="session")
def shared_real() -> Path:
    """``../shared/data/real`` (the real clips); skips when the checkout has no shared folder beside it."""
    folder = SHARED / "data" / "real"
    if not folder.is_dir():
        pytest.skip(f"real clips not found at {folder} (a fresh clone has no ../shared; set WILDBENCH_SHARED)")
    return folder


@pytest.fixture(scope="session")
def synth_sequence(tmp_path_factory):
    """Factory ``synth_sequence(preset, frames=40, size=(160, 90), seed=0, spp=4, fps=10.0) -> Path``.

    Renders a synthetic mitsuba sequence (:mod:`wildbench.data.synth`) once per test session and
    returns its folder (read-only: copy before changing). Keep sizes small: about 0.05-0.3 s per frame.
    Every preset path is >= 20 m, so few frames mean big steps (40 frames: about 0.5 m per frame).
    """
    from wildbench.data.synth.generate import RenderConfig, render_cached

    root = tmp_path_factory.getbasetemp() / "synth"
    made: dict[RenderConfig, Path] = {}

    def make(preset: str, frames: int = 40, size: tuple[int, int] = (160, 90), seed: int = 0, spp: int = 4,
             fps: float = 10.0) -> Path:
        config = RenderConfig(preset=preset, frames=frames, width=size[0], height=size[1], seed=seed, spp=spp,
                              fps=fps)
        if config not in made:
            made[config] = render_cached(config, root=root)
        return made[config]

    return make


@pytest.fixture(scope="session")
def synth_loaded(request):
    """Factory ``synth_loaded(preset, frames, size) -> Sequence`` over :func:`synth_sequence`, skipping the test
    when the synthetic world or mitsuba (its LLVM back-end) is unavailable."""
    from wildbench.core.sequence import Sequence

    try:
        factory = request.getfixturevalue("synth_sequence")
    except pytest.FixtureLookupError:
        pytest.skip("the synth_sequence fixture (synthetic world) is not available")

    def make(preset: str, frames: int, size: tuple[int, int]) -> Sequence:
        try:
            return Sequence.load(factory(preset, frames=frames, size=size))
        except (ImportError, RuntimeError) as exc:  # mitsuba or its LLVM back-end missing
            pytest.skip(f"cannot render the synthetic world: {exc}")

    return make


def run_cli(*args: str) -> "subprocess.CompletedProcess[str]":
    """Run the installed ``wildbench`` console script."""
    import subprocess
    import sys

    exe = Path(sys.executable).with_name("wildbench")
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=600)
