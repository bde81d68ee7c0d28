"""Benchmark suites: which sequences, which methods (with configs), how many seeds, which limits.

A suite is one TOML file, so that a benchmark is one versioned file::

    sequences = ["tiny", "path/to/sequence_folder", "synth:forward?frames=100"]
    seeds = 3              # optional: K seeds 0..K-1, or an explicit list [0, 5, 7]
    timeout = 600          # optional: wall-time limit of one run, seconds
    memory_limit = 8       # optional: memory limit of one run, GB (GiB)

    [methods.oracle]       # one table per method label
    method = "oracle"      # the reconstructor name ...

    [methods.noisy]
    method = "oracle"
    pose_noise = 2.0       # ... and its config keys

Relative sequence paths are relative to the suite file's folder.  Every
problem (syntax, unknown keys, unknown methods, bad config values,
unreadable sequences) raises :class:`~wildbench.core.errors.InputError` before
any run starts.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from wildbench.core.errors import ConfigError, InputError

#: Defaults of the harness limits when neither the suite nor the command line sets them.
DEFAULT_TIMEOUT_S = 7200.0
#: Most seeds of one method on one sequence (a larger count is a typo, not a benchmark).
MAX_SEEDS = 10000
TOP_LEVEL_KEYS = ("sequences", "seeds", "timeout", "memory_limit", "psnr", "methods")
LABEL_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")
DEFAULT_SUITE = "default.toml"
#: Built-in reconstructors that the default suite does not add on its own: they need a program to run.
NOT_IN_DEFAULT = ("command",)


@dataclass(kw_only=True)
class MethodEntry:
    """One method of a suite: a label, a reconstructor name and config overrides."""

    label: str
    method: str
    config: dict[str, Any] = field(default_factory=dict)


@dataclass(kw_only=True)
class Suite:
    """A parsed (not yet validated against the registry or the disk) suite."""

    sequences: list[str]
    methods: list[MethodEntry]
    seeds: list[int] = field(default_factory=lambda: [0])
    timeout: float | None = None
    memory_limit: float | None = None
    #: Also compute the CPU radiance-field PSNR proxy (metrics.psnr) of every run.
    psnr: bool = False
    #: Folder that relative sequence paths are relative to (the suite file's folder).
    base_dir: Path | None = None
    source: str = "<command line>"
    #: Absolute path and SHA-256 of the suite file's bytes, when the suite was read from a file.
    source_path: str | None = None
    source_sha256: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"source": self.source, "source_path": self.source_path, "source_sha256": self.source_sha256,
                "sequences": list(self.sequences), "seeds": list(self.seeds),
                "timeout": self.timeout, "memory_limit": self.memory_limit, "psnr": self.psnr,
                "methods": {m.label: {"method": m.method, **m.config} for m in self.methods}}


def _seeds(value: Any, where: str) -> list[int]:
    if isinstance(value, bool):
        raise InputError(where, f"seeds: {value!r} is not a number of seeds or a list of seeds")
    if isinstance(value, int):
        if value < 1:
            raise InputError(where, f"seeds = {value}: need at least one seed")
        if value > MAX_SEEDS:
            raise InputError(where, f"seeds = {value}: at most {MAX_SEEDS} seeds")
        return list(range(value))
    if isinstance(value, list) and value and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                                                 for s in value):
        if len(value) > MAX_SEEDS:
            raise InputError(where, f"seeds: {len(value)} seeds, at most {MAX_SEEDS}")
        if len(set(value)) != len(value):
            raise InputError(where, f"seeds = {value}: repeated seed")
        return list(value)
    raise InputError(where, f"seeds = {value!r}: expected a count K >= 1 or a non-empty list of seeds >= 0")


def _positive(value: Any, key: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 < value < float("inf"):
        raise InputError(where, f"{key} = {value!r}: expected a positive number")
    return float(value)


def parse_suite(text: str, source: str, base_dir: Path | None = None) -> Suite:
    """Parse suite TOML ``text``; ``source`` names it in error messages."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(source, f"not valid TOML: {exc}") from None
    unknown = sorted(set(data) - set(TOP_LEVEL_KEYS))
    if unknown:
        raise InputError(source, f"unknown top-level key(s) {', '.join(unknown)}; known: {', '.join(TOP_LEVEL_KEYS)}"
                         " (method settings go in [methods.LABEL] tables)")
    sequences = data.get("sequences")
    if not isinstance(sequences, list) or not sequences or not all(isinstance(s, str) and s for s in sequences):
        raise InputError(source, "sequences: expected a non-empty list of sequence folders or dataset names")
    methods_raw = data.get("methods")
    if not isinstance(methods_raw, dict) or not methods_raw:
        raise InputError(source, "no methods: add at least one [methods.LABEL] table with method = \"NAME\"")
    methods = []
    for label, table in methods_raw.items():
        if not isinstance(table, dict):
            raise InputError(source, f"methods.{label}: expected a table [methods.{label}] with method = \"NAME\"")
        check_label(label, f"{source}: [methods.{label}]")
        table = dict(table)
        name = table.pop("method", None)
        if not isinstance(name, str) or not name:
            raise InputError(source, f"[methods.{label}]: missing method = \"<reconstructor name>\"")
        methods.append(MethodEntry(label=label, method=name, config=table))
    suite = Suite(sequences=list(sequences), methods=methods, base_dir=base_dir, source=source)
    if "seeds" in data:
        suite.seeds = _seeds(data["seeds"], source)
    if "timeout" in data:
        suite.timeout = _positive(data["timeout"], "timeout", source)
    if "memory_limit" in data:
        suite.memory_limit = _positive(data["memory_limit"], "memory_limit", source)
    if "psnr" in data:
        if not isinstance(data["psnr"], bool):
            raise InputError(source, f"psnr: {data['psnr']!r} is not true or false")
        suite.psnr = data["psnr"]
    return suite


def check_label(label: str, where: str) -> None:
    """Labels name folders: letters, digits and ``_ . + -``."""
    if not LABEL_PATTERN.match(label):
        raise InputError(None, f"{where}: label {label!r} must start with a letter or digit and contain only "
                         "letters, digits and _ . + -")


def load_suite(path: str | Path) -> Suite:
    """Read and parse a suite file."""
    import hashlib

    path = Path(path)
    try:
        data = path.read_bytes()
        text = data.decode()
    except FileNotFoundError:
        raise InputError(path, "no such suite file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot read suite file: {exc}") from None
    suite = parse_suite(text, str(path), base_dir=path.resolve().parent)
    suite.source_path, suite.source_sha256 = str(path.resolve()), hashlib.sha256(data).hexdigest()
    return suite


def default_suite() -> Suite:
    """The embedded default suite, plus every other built-in reconstructor with its default config.

    Built-ins are the registered reconstructors implemented in the
    ``reconstructors`` package, except those in :data:`NOT_IN_DEFAULT`.
    """
    from wildbench.app import registry

    import hashlib

    data = resources.files("wildbench.data").joinpath("suites", DEFAULT_SUITE).read_bytes()
    suite = parse_suite(data.decode(), f"<embedded {DEFAULT_SUITE}>")
    suite.source_sha256 = hashlib.sha256(data).hexdigest()  # of the file; the built-ins added below are not in it
    present = {m.method for m in suite.methods} | {m.label for m in suite.methods}
    for name, ep in sorted(registry.available().items()):
        if ep.value.startswith("reconstructors.") and name not in present and name not in NOT_IN_DEFAULT:
            suite.methods.append(MethodEntry(label=name, method=name))
    return suite


def methods_from_names(names: list[str] | tuple[str, ...], base: Suite | None = None) -> list[MethodEntry]:
    """``--methods NAME ...``: labels of ``base`` keep their configs; other names are reconstructors with defaults."""
    by_label = {m.label: m for m in (base.methods if base else [])}
    out: list[MethodEntry] = []
    for name in names:
        if name in by_label:
            out.append(by_label[name])
        else:
            check_label(name, "--methods")
            out.append(MethodEntry(label=name, method=name))
    labels = [m.label for m in out]
    repeated = sorted({x for x in labels if labels.count(x) > 1})
    if repeated:
        raise ConfigError(f"--methods: {', '.join(repeated)} given twice")
    return out
