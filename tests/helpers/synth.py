"""The synthetic world's presets at the tests' one render configuration."""

from __future__ import annotations

import pytest

from wildbench.core.sequence import Sequence

#: One render configuration for every prior and calibration test on the synthetic world, so the
#: session renders each preset once (the fixture caches by configuration).
SYNTH_CONFIG = {"frames": 24, "size": (256, 144), "fps": 5.0}


def synth_or_skip(request, preset: str, **config) -> Sequence:
    """The synthetic world's ``preset`` at :data:`SYNTH_CONFIG` (updated by ``config``), or a skip while
    its fixture is missing."""
    try:
        make = request.getfixturevalue("synth_sequence")
    except pytest.FixtureLookupError:
        pytest.skip("the synthetic world's synth_sequence fixture is not in tests/conftest.py yet")
    return Sequence.load(make(preset, **{**SYNTH_CONFIG, **config}))
