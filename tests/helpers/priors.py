"""A reconstructor config with the prior switches, and a synthetic sequence made to look like a real import."""

from __future__ import annotations

import json
from dataclasses import dataclass

from reconstructors.base import ReconstructorConfig
from reconstructors.priors import PriorSettings
from wildbench.core.sequence import Sequence


@dataclass(kw_only=True)
class DemoConfig(ReconstructorConfig, PriorSettings):
    """A reconstructor config that mixes the prior switches in."""

    window: int = 10


def as_real_import(folder, depth: bool | None = None):
    """Make a copy of the tiny room look like a real import (no generator in sequence.json); ``depth``
    sets whether sequence.json declares a depth/ folder."""
    data = json.loads((folder / "sequence.json").read_text())
    data["extra"] = {}
    if depth is not None:
        data["ground_truth"]["depth"] = depth
    (folder / "sequence.json").write_text(json.dumps(data))
    return Sequence.load(folder)
