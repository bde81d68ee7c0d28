"""Discovery of reconstructors through the ``wildbench.reconstructors`` entry-point group."""

from __future__ import annotations

from importlib.metadata import EntryPoint, entry_points
from typing import Any, Mapping

from wildbench.core.errors import ConfigError

GROUP = "wildbench.reconstructors"


def available() -> dict[str, EntryPoint]:
    """Registered reconstructor names and their entry points."""
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def get(name: str) -> type:
    """The reconstructor class registered as ``name``."""
    eps = available()
    if name not in eps:
        raise ConfigError(f"unknown method {name!r}; available: {', '.join(sorted(eps)) or '(none installed)'}")
    try:
        return eps[name].load()
    except Exception as exc:  # a broken plugin must not take the harness down
        raise ConfigError(f"method {name!r} could not be loaded from {eps[name].value}: {exc}") from exc


def build(name: str, overrides: Mapping[str, Any] | None = None):
    """Instantiate reconstructor ``name`` with config overrides (validated)."""
    cls = get(name)
    return cls(cls.Config.from_overrides(overrides))
