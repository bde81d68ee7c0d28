"""Synthetic presets as dataset names: ``synth:PRESET[?key=value&...]``.

Keys (all optional; defaults in brackets): ``frames`` [300], ``size`` WxH
[512x288], ``fps`` [10], ``seed`` [0], ``spp`` [4], ``fov`` degrees [70],
``gps`` none|gpx|csv [none]: a noisy GPS track of the path, ``gps_noise`` metres RMS [3].
Examples: ``synth:forward``, ``synth:tour?frames=1000``,
``synth:crowd?frames=100&size=320x180&seed=3``.  A name renders into the
cache on first use (``$WILDBENCH_CACHE/sequences/synth``) and resolves to
that folder afterwards.
"""

from __future__ import annotations

import json
from pathlib import Path
from urllib.parse import parse_qsl

from wildbench.core.errors import InputError
from wildbench.data.datasets import DatasetSource

PREFIX = "synth:"
KEYS = ("frames", "size", "fps", "seed", "spp", "fov", "gps", "gps_noise")


def parse_spec(spec: str):
    """``synth:...`` to a validated :class:`RenderConfig`; InputError names the bad part."""
    from wildbench.core.config import parse_number, parse_size
    from wildbench.data.synth.generate import RenderConfig

    if not spec.startswith(PREFIX):
        raise InputError(None, f"{spec!r} is not a synthetic dataset name (synth:PRESET?key=value&...)")
    body = spec[len(PREFIX):]
    preset, _, query = body.partition("?")
    fields: dict = {"preset": preset}
    try:
        pairs = parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query))
    except ValueError:
        raise InputError(None, f"{spec!r}: malformed query {query!r} (expected key=value&key=value)") from None
    for key, value in pairs:
        if key not in KEYS:
            raise InputError(None, f"{spec!r}: unknown key {key!r}; known: {', '.join(KEYS)}")
        if key == "size":
            fields["width"], fields["height"] = parse_size(value, "--size", positive=True)
        elif key in ("frames", "seed", "spp"):
            fields[key] = parse_number(value, int, key)
        elif key == "gps":
            fields["gps"] = value
        elif key == "gps_noise":
            fields["gps_noise_m"] = parse_number(value, float, key)
        else:
            fields[key] = parse_number(value, float, key)
    return RenderConfig(**fields).validate()


def _resolve(spec: str) -> Path | None:
    if not spec.startswith(PREFIX):
        return None
    from wildbench.core.progress import PrintProgress
    from wildbench.data.synth.generate import render_cached

    config = parse_spec(spec)
    return render_cached(config, progress=PrintProgress(prefix=f"{config.preset}: "))


def _describe() -> list[tuple[str, str]]:
    from wildbench.data.synth.generate import synth_cache_dir
    from wildbench.data.synth.paths import PRESETS

    rows = [(f"{PREFIX}{name}", f"{p.description} (mitsuba; ?frames=300&size=512x288&fps=10&seed=0&spp=4)")
            for name, p in PRESETS.items()]
    root = synth_cache_dir()
    if root.is_dir():
        for folder in sorted(root.iterdir()):
            try:
                info = json.loads((folder / "sequence.json").read_text())
            except (OSError, ValueError):
                continue
            spec = info.get("extra", {}).get("spec")
            if spec:
                rows.append((spec, f"cached: {len(info.get('frames', []))} frames at {folder}"))
    return rows


def dataset_source() -> DatasetSource:
    return DatasetSource(kind="synthetic", describe=_describe, resolve=_resolve)
