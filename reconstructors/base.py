"""The one interface every reconstructor implements.

A reconstructor is a class with a ``name``, a keyword-only config dataclass
(``Config``) and ``reconstruct(sequence, workdir, seed, progress)``, which
returns COLMAP reconstructions (largest first is not required: the harness
sorts them).  Expected failures raise :class:`ReconstructionFailed` with a
reason (:class:`ReconstructionOutOfMemory` when memory ran out); the harness
turns every exception into a failed run folder.
"""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal, Mapping

from wildbench.errors import ConfigError
from wildbench.progress import Progress
from wildbench.sequence import Sequence
from wildbench.timing import StageTiming


class ReconstructionFailed(Exception):
    """The method ran but could not reconstruct; ``reason`` says why."""

    def __init__(self, reason: str, details: dict[str, Any] | None = None, stages: list[StageTiming] | None = None):
        super().__init__(reason)
        self.reason = reason
        self.details = details or {}
        self.stages = stages or []


class ReconstructionTimeout(ReconstructionFailed):
    """The method exceeded its time limit."""


class ReconstructionOutOfMemory(ReconstructionFailed):
    """The method (or a program it ran) could not get the memory it asked for; the run's status is ``oom``."""


#: What programs print when an allocation of host memory fails (Python, C++, C's ENOMEM).  A GPU's
#: "CUDA out of memory" is not among them: a larger memory limit does not help it, the run is ``failed``.
OUT_OF_MEMORY_PATTERN = re.compile(r"\bMemoryError\b|std::bad_alloc|Cannot allocate memory")


def out_of_memory_line(text: str) -> str | None:
    """The last line of ``text`` saying that an allocation failed, or None."""
    for line in reversed(text.splitlines()):
        if OUT_OF_MEMORY_PATTERN.search(line):
            return line.strip()
    return None


@dataclass(kw_only=True)
class ReconstructionOutput:
    """What ``reconstruct`` returns."""

    reconstructions: list  # pycolmap.Reconstruction objects
    stages: list[StageTiming] = field(default_factory=list)
    details: dict[str, Any] = field(default_factory=dict)
    log: str | None = None


def _coerce(value: Any, annotation: Any, key: str) -> Any:
    """Convert a ``--set`` string (or a TOML value) to the field's annotated type."""
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        is_none = value is None or (isinstance(value, str) and value.lower() in ("none", "null"))
        if is_none and type(None) in args:
            return None
        errors = []
        for arg in (a for a in args if a is not type(None)):
            try:
                return _coerce(value, arg, key)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{key}: cannot parse {value!r}")
    if origin is Literal:
        for option in args:
            if value == option or (isinstance(value, str) and str(option) == value):
                return option
        raise ConfigError(f"{key}: {value!r} is not one of {', '.join(map(str, args))}")
    if annotation is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("1", "true", "yes", "on"):
            return True
        if isinstance(value, str) and value.lower() in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"{key}: {value!r} is not a boolean (true/false)")
    if annotation in (int, float):
        try:
            number = annotation(value)
        except (TypeError, ValueError):
            raise ConfigError(f"{key}: {value!r} is not {'an integer' if annotation is int else 'a number'}") from None
        if annotation is int and isinstance(value, float) and number != value:
            raise ConfigError(f"{key}: {value!r} is not an integer")
        return number
    if annotation is str:
        if not isinstance(value, (str, int, float)):
            raise ConfigError(f"{key}: {value!r} is not a string")
        return str(value)
    if origin in (list, tuple):
        items = value if isinstance(value, (list, tuple)) else [v for v in str(value).split(",") if v]
        inner = args[0] if args else str
        return origin(_coerce(v, inner, key) for v in items)
    return value


@dataclass(kw_only=True)
class ReconstructorConfig:
    """Base of every reconstructor's config. Subclasses add fields with defaults;
    a field's ``metadata["help"]`` documents it."""

    def to_dict(self) -> dict[str, Any]:
        from wildbench.fsutil import to_jsonable

        return to_jsonable(self)

    @classmethod
    def field_help(cls) -> dict[str, tuple[Any, str]]:
        """``{key: (default, help)}`` for every field."""
        return {f.name: (f.default if f.default is not dataclasses.MISSING else None, f.metadata.get("help", ""))
                for f in dataclasses.fields(cls)}

    @classmethod
    def from_overrides(cls, overrides: Mapping[str, Any] | None = None) -> "ReconstructorConfig":
        """Build a config from ``key=value`` overrides; unknown keys and bad values raise ConfigError."""
        overrides = dict(overrides or {})
        hints = typing.get_type_hints(cls)
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(overrides) - names)
        if unknown:
            raise ConfigError(f"unknown config key(s) {', '.join(unknown)} for {cls.__name__}; "
                              f"known: {', '.join(sorted(names)) or '(none)'}")
        values = {k: _coerce(v, hints[k], k) for k, v in overrides.items()}
        try:
            config = cls(**values)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"{cls.__name__}: {exc}") from None
        return config


def parse_set_options(items: list[str] | tuple[str, ...]) -> dict[str, str]:
    """Parse ``--set key=value`` strings into a dict."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item!r}: expected key=value")
        out[key.strip()] = value.strip()
    return out


class Reconstructor(ABC):
    """Base class of all reconstructors."""

    #: Name under which the reconstructor is registered.
    name: ClassVar[str]
    #: Its config dataclass.
    Config: ClassVar[type[ReconstructorConfig]] = ReconstructorConfig
    #: True when the output is a reference (e.g. ground truth) rather than a reconstruction.
    reference: ClassVar[bool] = False

    def __init__(self, config: ReconstructorConfig | None = None):
        self.config = config if config is not None else self.Config()

    @abstractmethod
    def reconstruct(self, sequence: Sequence, workdir: Path, seed: int, progress: Progress) -> ReconstructionOutput:
        """Reconstruct ``sequence``; scratch files go in ``workdir``."""
