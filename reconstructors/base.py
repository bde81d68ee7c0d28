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
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Mapping

from wildbench.core.config import from_overrides, parse_set_options
from wildbench.core.errors import ConfigError
from wildbench.core.progress import Progress
from wildbench.core.sequence import Sequence
from wildbench.core.timing import StageTiming

__all__ = ["ConfigError", "Reconstructor", "ReconstructorConfig", "ReconstructionFailed", "ReconstructionOutOfMemory",
           "ReconstructionOutput", "ReconstructionTimeout", "out_of_memory_line", "parse_set_options"]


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


@dataclass(kw_only=True)
class ReconstructorConfig:
    """Base of every reconstructor's config. Subclasses add fields with defaults;
    a field's ``metadata["help"]`` documents it."""

    def to_dict(self) -> dict[str, Any]:
        from wildbench.core.fsutil import to_jsonable

        return to_jsonable(self)

    @classmethod
    def field_help(cls) -> dict[str, tuple[Any, str]]:
        """``{key: (default, help)}`` for every field."""
        return {f.name: (f.default if f.default is not dataclasses.MISSING else None, f.metadata.get("help", ""))
                for f in dataclasses.fields(cls)}

    @classmethod
    def from_overrides(cls, overrides: Mapping[str, Any] | None = None) -> "ReconstructorConfig":
        """Build a config from ``key=value`` overrides; unknown keys and bad values raise ConfigError."""
        return from_overrides(cls, overrides, what=cls.__name__)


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
