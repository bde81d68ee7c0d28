"""The scalar_rgb fallback renders the same world with the same ground truth as llvm_ad_rgb."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from wildbench.core.sequence import Sequence

pytestmark = pytest.mark.slow

SCRIPT = """
import sys
from wildbench.data.synth.generate import RenderConfig, render_sequence
from wildbench.data.synth.renderer import load_mitsuba
seq = render_sequence(RenderConfig(preset="forward", frames=2, width=32, height=18, spp=2), sys.argv[1])
print(load_mitsuba().variant())
"""


def test_scalar_fallback_matches_llvm(tmp_path):
    out = {}
    for variant in ("scalar_rgb", "llvm_ad_rgb"):
        env = {**__import__("os").environ, "WILDBENCH_MI_VARIANT": variant}
        proc = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path / variant)], capture_output=True,
                              text=True, env=env, timeout=600)
        assert proc.returncode == 0, proc.stderr
        assert proc.stdout.strip().splitlines()[-1] == variant
        out[variant] = Sequence.load(tmp_path / variant)
    a, b = out["scalar_rgb"], out["llvm_ad_rgb"]
    for i in range(2):
        da, db = a.read_depth(i), b.read_depth(i)
        assert np.array_equal(np.isinf(da), np.isinf(db))
        finite = np.isfinite(da)
        np.testing.assert_allclose(da[finite], db[finite], rtol=1e-4)
        assert (a.read_semantics(i) == b.read_semantics(i)).mean() > 0.995
        assert (a.read_instances(i) == b.read_instances(i)).mean() > 0.995
        # different sample sequences at 2 spp: compare typical pixels, not every edge
        assert np.median(np.abs(a.read_image(i).astype(int) - b.read_image(i).astype(int))) < 8


def test_llvm_is_found_and_used():
    import shutil

    from wildbench.data.synth.renderer import find_libllvm, load_mitsuba

    if shutil.which("dpkg") is None or subprocess.run(["dpkg", "-s", "libllvm19"], capture_output=True).returncode:
        pytest.skip("Debian's libllvm19 is not installed here")
    lib = find_libllvm()
    assert lib is not None and lib.is_file() and "libLLVM" in lib.name
    assert load_mitsuba().variant() == "llvm_ad_rgb"
