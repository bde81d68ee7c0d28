"""The synthetic ground-truth world rendered with mitsuba 3.

* :mod:`~wildbench.data.synth.renderer` — :func:`load_mitsuba`, robust variant set-up for the whole project;
* :mod:`~wildbench.data.synth.textures` — seeded procedural textures (cached);
* :mod:`~wildbench.data.synth.paths` — camera path segments and the presets;
* :mod:`~wildbench.data.synth.world` — the procedural world built around a path;
* :mod:`~wildbench.data.synth.scene` — mitsuba scene, rendering and exact per-pixel ground truth;
* :mod:`~wildbench.data.synth.generate` — :class:`RenderConfig`, :func:`render_sequence`, the cache;
* :mod:`~wildbench.data.synth.sources` — dataset names ``synth:PRESET?frames=...``.
"""

from wildbench.data.synth.generate import GENERATOR_VERSION, RenderConfig, render_cached, render_sequence
from wildbench.data.synth.renderer import load_mitsuba

__all__ = ["GENERATOR_VERSION", "RenderConfig", "load_mitsuba", "render_cached", "render_sequence"]
