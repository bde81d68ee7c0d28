"""The synthetic ground-truth world rendered with mitsuba 3.

* :mod:`~wildbench.synth.renderer` — :func:`load_mitsuba`, robust variant set-up for the whole project;
* :mod:`~wildbench.synth.textures` — seeded procedural textures (cached);
* :mod:`~wildbench.synth.paths` — camera path segments and the presets;
* :mod:`~wildbench.synth.world` — the procedural world built around a path;
* :mod:`~wildbench.synth.scene` — mitsuba scene, rendering and exact per-pixel ground truth;
* :mod:`~wildbench.synth.generate` — :class:`RenderConfig`, :func:`render_sequence`, the cache;
* :mod:`~wildbench.synth.sources` — dataset names ``synth:PRESET?frames=...``.
"""

from wildbench.synth.generate import GENERATOR_VERSION, RenderConfig, render_cached, render_sequence
from wildbench.synth.renderer import load_mitsuba

__all__ = ["GENERATOR_VERSION", "RenderConfig", "load_mitsuba", "render_cached", "render_sequence"]
