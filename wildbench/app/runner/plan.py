"""From a suite to a list of runs: validation, run keys and run folder paths.

A run is keyed by (sequence hash, method, config hash, seed, code version)
(:func:`run_key`; the code version is wildbench's version plus the
reconstructor's ``version`` attribute or, without one, a hash of its source
files, :func:`code_version`); a run folder whose ``result.json`` carries the same key
under ``details.compare.key`` is complete and is never redone.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from wildbench.app.runner.suite import DEFAULT_TIMEOUT_S, Suite
from wildbench.core.errors import ConfigError, InputError


@dataclass(kw_only=True)
class SequenceRef:
    """A validated sequence of the plan."""

    spec: str  # as written in the suite or on the command line
    name: str  # unique within the plan; names the run folders
    path: str  # absolute sequence folder
    hash: str  # Sequence.content_hash()
    n_frames: int


@dataclass(kw_only=True)
class RunTask:
    """Everything one isolated run needs; plain data so it pickles to Dask workers and JSON."""

    key: str
    sequence: str  # SequenceRef.name
    sequence_spec: str
    sequence_path: str
    sequence_hash: str
    n_frames: int
    label: str
    method: str
    overrides: dict[str, Any]
    config: dict[str, Any]  # full config, defaults included
    config_hash: str
    seed: int
    code_version: str
    out_dir: str  # the compare folder (absolute)
    timeout_s: float
    memory_limit_gb: float | None = None  # None: 80 % of the executing machine's memory
    #: Evaluate the PSNR proxy too (an evaluation option: not part of the run key).
    psnr: bool = False

    @property
    def rel_dir(self) -> str:
        """Run folder relative to the compare folder."""
        return f"runs/{self.sequence}/{self.label}/seed-{self.seed}"

    @property
    def run_dir(self) -> Path:
        return Path(self.out_dir) / self.rel_dir

    @property
    def state_dir(self) -> Path:
        """Transient files of a running run: task.json, progress.json."""
        return Path(self.out_dir) / ".state" / self.key

    @property
    def log_path(self) -> Path:
        return Path(self.out_dir) / "logs" / self.sequence / self.label / f"seed-{self.seed}.log"

    @property
    def name(self) -> str:
        return f"{self.sequence} x {self.label} seed {self.seed}"

    def identity(self) -> dict[str, Any]:
        """What the run key hashes, plus the label; stored in ``result.json`` under ``details.compare``."""
        return {"key": self.key, "sequence_hash": self.sequence_hash, "method": self.method,
                "config_hash": self.config_hash, "seed": self.seed, "code_version": self.code_version,
                "label": self.label, "sequence": self.sequence, "sequence_spec": self.sequence_spec}

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "RunTask":
        return cls(**data)


@dataclass(kw_only=True)
class Plan:
    """The validated matrix of a compare."""

    out_dir: Path
    sequences: list[SequenceRef]
    labels: list[str]
    seeds: list[int]
    tasks: list[RunTask] = field(default_factory=list)
    suite: dict[str, Any] = field(default_factory=dict)


def _hash(obj: Any, n: int = 16) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:n]


def config_hash(method: str, config: dict[str, Any]) -> str:
    """Hash of a reconstructor name and its full config (defaults included)."""
    return _hash({"method": method, "config": config}, 12)


def source_hash(reconstructor_cls: type) -> str:
    """Hash of the reconstructor's source: its package folder below the top level (``reconstructors/colmap/``),
    or its module file when it sits at the top (``reconstructors/oracle.py``)."""
    import sys

    module = sys.modules.get(reconstructor_cls.__module__)
    path = Path(getattr(module, "__file__", "") or "")
    if not path.is_file():
        return "unknown"
    parts = reconstructor_cls.__module__.split(".")
    files = sorted(path.parent.rglob("*.py")) if len(parts) > 2 or path.name == "__init__.py" else [path]
    h = hashlib.sha256()
    for file in files:
        h.update(file.relative_to(path.parent).as_posix().encode())
        h.update(file.read_bytes())
    return h.hexdigest()[:12]


def code_version(reconstructor_cls: type) -> str:
    """wildbench's version plus the reconstructor's own ``version`` attribute, or without one its source hash."""
    from wildbench import __version__

    own = getattr(reconstructor_cls, "version", None)
    tag = str(own) if own else f"src{source_hash(reconstructor_cls)}"
    return f"wildbench-{__version__}+{reconstructor_cls.name}-{tag}"


def run_key(sequence_hash: str, method: str, cfg_hash: str, seed: int, version: str) -> str:
    return _hash([sequence_hash, method, cfg_hash, seed, version])


def _resolve_sequence(spec: str, base_dir: Path | None) -> Path:
    from wildbench.data.datasets import resolve_sequence

    if base_dir is not None and not Path(spec).expanduser().is_absolute() and (base_dir / spec).exists():
        return (base_dir / spec).resolve()
    return resolve_sequence(spec).resolve()


def validate_sequences(specs: list[str], base_dir: Path | None) -> list[SequenceRef]:
    """Resolve and load every sequence (headers of all images checked); raise InputError on the first bad one."""
    from wildbench.core.sequence import Sequence

    refs: list[SequenceRef] = []
    seen: dict[str, str] = {}
    for spec in specs:
        if spec in seen:
            raise InputError(None, f"sequence {spec!r} is listed twice")
        seen[spec] = spec
        path = _resolve_sequence(spec, base_dir)
        seq = Sequence.load(path, check="header")
        digest = seq.content_hash()
        twin = next((r for r in refs if r.hash == digest), None)
        if twin is not None:
            raise InputError(path, f"sequence {spec!r} is the same sequence as {twin.spec!r} (same content hash)")
        refs.append(SequenceRef(spec=spec, name=seq.name, path=str(path), hash=digest, n_frames=len(seq)))
    names = [r.name for r in refs]
    for ref in refs:  # two folders with the same sequence name: tell their run folders apart by hash
        if names.count(ref.name) > 1:
            ref.name = f"{ref.name}-{ref.hash[:8]}"
    for ref in refs:
        if not ref.name or "/" in ref.name or ref.name.startswith("."):
            raise InputError(ref.path, f"sequence name {ref.name!r} cannot name a folder")
    return refs


def make_plan(suite: Suite, out_dir: Path, *, timeout: float | None = None, memory_limit: float | None = None,
              seeds: list[int] | None = None, psnr: bool | None = None) -> Plan:
    """Validate ``suite`` (methods, config keys and values, sequences) and list its runs.

    Nothing is run or written; every problem raises InputError/ConfigError.
    """
    from wildbench.app import registry

    if timeout is not None and not 0 < timeout < float("inf"):
        raise ConfigError(f"--timeout {timeout}: expected a positive number of seconds")
    if memory_limit is not None and not 0 < memory_limit < float("inf"):
        raise ConfigError(f"--memory-limit {memory_limit}: expected a positive number of GB")
    methods = []
    for entry in suite.methods:
        try:
            cls = registry.get(entry.method)
            config = cls.Config.from_overrides(entry.config)
        except ConfigError as exc:
            raise InputError(suite.source, f"[methods.{entry.label}]: {exc}") from None
        methods.append((entry, cls, config.to_dict()))
    refs = validate_sequences(suite.sequences, suite.base_dir)
    seeds = list(seeds if seeds is not None else suite.seeds)
    out_dir = Path(out_dir).resolve()
    limit_s = timeout or suite.timeout or DEFAULT_TIMEOUT_S
    limit_gb = memory_limit or suite.memory_limit
    plan = Plan(out_dir=out_dir, sequences=refs, labels=[m[0].label for m in methods], seeds=seeds,
                suite=suite.to_dict() | {"seeds": seeds, "timeout": limit_s, "memory_limit": limit_gb})
    for ref in refs:
        for entry, cls, config in methods:
            chash = config_hash(entry.method, config)
            version = code_version(cls)
            for seed in seeds:
                plan.tasks.append(RunTask(
                    key=run_key(ref.hash, entry.method, chash, seed, version), sequence=ref.name,
                    sequence_spec=ref.spec, sequence_path=ref.path, sequence_hash=ref.hash, n_frames=ref.n_frames,
                    label=entry.label, method=entry.method, overrides=dict(entry.config), config=config,
                    config_hash=chash, seed=seed, code_version=version, out_dir=str(out_dir), timeout_s=limit_s,
                    memory_limit_gb=limit_gb, psnr=suite.psnr if psnr is None else psnr))
    return plan


def completed_key(run_dir: Path) -> str | None:
    """The run key recorded in a complete run folder, or None (missing, incomplete or unreadable)."""
    try:
        data = json.loads((Path(run_dir) / "result.json").read_text())
        return data["details"]["compare"]["key"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def is_done(task: RunTask) -> bool:
    """Whether ``task``'s run folder is complete and was made by this very run (same key)."""
    return completed_key(task.run_dir) == task.key
