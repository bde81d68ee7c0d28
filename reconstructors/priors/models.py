"""The models behind ``depth=learned`` and ``mask=learned``: a local folder or a Hugging Face hub id.

``depth_model=`` and ``mask_model=`` take either

- a local ``transformers`` model folder (a ``config.json`` in it), as before; or
- a model-hub id ``org/name``, optionally pinned to a revision: ``org/name@<commit>`` (a commit hash,
  7 to 40 hex digits, a prefix being looked up among the cached snapshots) or ``org/name@<branch or tag>``.
  A known preset (:data:`MODEL_PRESETS`, ``wildbench models list``) without ``@`` uses its pinned
  default revision; any other id uses ``main``.

A value names a folder when that folder exists or when it starts with ``/``, ``.`` or ``~``; otherwise a
value of the form ``org/name[@revision]`` is a hub id.

Resolution (:func:`resolve_model`) goes through :mod:`huggingface_hub` into its normal cache
(``HF_HUB_CACHE``, else ``HF_HOME/hub``, else ``~/.cache/huggingface/hub``, read when the call is made):
the cache first (``local_files_only``); only when the model is not there is the hub asked, and only when
it can be reached (not ``HF_HUB_OFFLINE=1``, and a ``model_info`` call answers within
:data:`HUB_TIMEOUT_S`).  A cached ``main`` is used as cached (``wildbench models pull`` updates it), so a
run never changes model behind the user's back.  When the model is neither cached nor reachable,
:class:`ModelUnavailable` (a :class:`~wildbench.core.errors.ConfigError`: the CLI exits 2) says so in one line,
with the command that fetches it on a connected machine (``wildbench models pull <id>``).  There is no
fallback to another model or prior.

What a run used is recorded (:meth:`ResolvedModel.record`): the id, the requested revision, the commit
hash of the snapshot and the SHA-256 of the files the model is loaded from (every ``*.json``, and the
``*.safetensors`` weights, or the ``*.bin`` weights when there are none).  ``wildbench models pull``
writes the same hashes beside the snapshot (``models--org--name/.wildbench/<commit>.json`` in the hub
cache, so they travel with a copied cache) and ``wildbench models verify`` compares the cache against them.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from wildbench.core.errors import ConfigError

#: Seconds a hub call may take before the hub counts as unreachable (offline detection).
HUB_TIMEOUT_S = 5.0
#: ``org/name`` as the hub spells repository ids.
HUB_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*/[A-Za-z0-9][A-Za-z0-9._-]*$")
HEX = re.compile(r"^[0-9a-f]{7,40}$")
#: Files that ``wildbench models pull`` fetches when a preset does not say otherwise.
DEFAULT_PATTERNS = ("*.json", "*.safetensors", "*.bin", "*.txt")
#: Folder, inside a cached repository's folder, of the pull records.
RECORD_FOLDER = ".wildbench"


@dataclass(frozen=True, kw_only=True)
class ModelPreset:
    """A model known by name: what it predicts, its licence, size and the revision it is pinned to."""

    id: str
    task: Literal["depth", "mask"]
    predicts: str
    licence: str
    size_mb: float
    revision: str
    allow_patterns: tuple[str, ...] = DEFAULT_PATTERNS


#: Known models.  Revisions are commits of the hub repositories; licences as their model cards state them
#: (SegFormer and Mask2Former weights are for non-commercial research).
MODEL_PRESETS: dict[str, ModelPreset] = {p.id: p for p in (
    ModelPreset(id="depth-anything/Depth-Anything-V2-Small-hf", task="depth",
                predicts="relative depth (affine-invariant disparity; needs the BA's scale alignment)",
                licence="Apache-2.0", size_mb=99, revision="5426e4f0f36572d16453bbda7a8389317b1bef99",
                allow_patterns=("*.json", "*.safetensors")),
    ModelPreset(id="depth-anything/Depth-Anything-V2-Metric-Outdoor-Small-hf", task="depth",
                predicts="metric depth in metres, outdoor (trained on Virtual KITTI)",
                licence="Apache-2.0", size_mb=99, revision="fd2c22027eaf20374204f14099b8341e1925ad39",
                allow_patterns=("*.json", "*.safetensors")),
    ModelPreset(id="depth-anything/Depth-Anything-V2-Metric-Indoor-Small-hf", task="depth",
                predicts="metric depth in metres, indoor (trained on Hypersim)",
                licence="Apache-2.0", size_mb=99, revision="8078d68a9c75a972131914f6afd0c1723be0da7f",
                allow_patterns=("*.json", "*.safetensors")),
    ModelPreset(id="nvidia/segformer-b0-finetuned-cityscapes-1024-1024", task="mask",
                predicts="Cityscapes classes (person, rider, car, ..., sky) per pixel",
                licence="NVIDIA SegFormer licence (non-commercial)", size_mb=15,
                revision="21b3847fae21ddee674abd31129307b6a1235bd9"),
    ModelPreset(id="nvidia/segformer-b0-finetuned-ade-512-512", task="mask",
                predicts="ADE20K classes (person, car, sky, animals, ...) per pixel",
                licence="NVIDIA SegFormer licence (non-commercial)", size_mb=15,
                revision="489d5cd81a0b59fab9b7ea758d3548ebe99677da"),
    ModelPreset(id="facebook/mask2former-swin-tiny-cityscapes-semantic", task="mask",
                predicts="Cityscapes classes per pixel (Mask2Former queries)",
                licence="see the model card (non-commercial)", size_mb=190,
                revision="01a04783d1e2981b13cf5aace8cd87774012de27"),
)}


class ModelUnavailable(ConfigError):
    """A hub model that is not in the cache and cannot be fetched (or does not exist)."""


# -- where ---------------------------------------------------------------------
def _truthy(value: str | None) -> bool:
    return (value or "").strip().lower() in ("1", "true", "yes", "on")


def hub_offline() -> bool:
    """Whether ``HF_HUB_OFFLINE`` (or ``TRANSFORMERS_OFFLINE``) forbids hub calls, read now."""
    return _truthy(os.environ.get("HF_HUB_OFFLINE")) or _truthy(os.environ.get("TRANSFORMERS_OFFLINE"))


def hub_cache_dir() -> Path:
    """The hub cache as :mod:`huggingface_hub` places it, from the environment as it is now."""
    for var in ("HF_HUB_CACHE", "HUGGINGFACE_HUB_CACHE"):
        if os.environ.get(var):
            return Path(os.environ[var]).expanduser()
    if os.environ.get("HF_HOME"):
        return Path(os.environ["HF_HOME"]).expanduser() / "hub"
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "huggingface" / "hub"


def repo_folder(repo_id: str, cache: Path | None = None) -> Path:
    """``<hub cache>/models--org--name``."""
    return (cache or hub_cache_dir()) / ("models--" + repo_id.replace("/", "--"))


# -- what ----------------------------------------------------------------------
@dataclass(frozen=True, kw_only=True)
class ModelSpec:
    """A parsed ``*_model=`` value: a local folder, or a hub id and the revision asked for."""

    value: str
    source: Literal["folder", "hub"]
    folder: Path | None = None
    repo_id: str | None = None
    revision: str | None = None

    @property
    def pull_id(self) -> str:
        """What ``wildbench models pull`` takes to fetch exactly this model (a preset's pinned revision
        needs no ``@``)."""
        preset = MODEL_PRESETS.get(self.repo_id or "")
        return self.repo_id if preset is not None and preset.revision == self.revision \
            else f"{self.repo_id}@{self.revision}"


def parse_model_spec(value: str | Path) -> ModelSpec:
    """``value`` as a folder or a hub id (module doc)."""
    text = str(value).strip()
    if not text:
        raise ConfigError("empty model: give a local model folder or a hub id org/name[@revision]")
    if isinstance(value, Path) or text[0] in "/.~" or Path(text).expanduser().exists():
        return ModelSpec(value=text, source="folder", folder=Path(text).expanduser())
    repo_id, _, revision = text.partition("@")
    if not HUB_ID.match(repo_id) or ("@" in text and not re.match(r"^[A-Za-z0-9._/-]+$", revision)):
        return ModelSpec(value=text, source="folder", folder=Path(text))
    preset = MODEL_PRESETS.get(repo_id)
    if revision:
        return ModelSpec(value=text, source="hub", repo_id=repo_id, revision=revision)
    return ModelSpec(value=text, source="hub", repo_id=repo_id, revision=preset.revision if preset else "main")


# -- hashes ----------------------------------------------------------------------
_HASHES: dict[tuple[str, int, int], str] = {}


def sha256_file(path: Path) -> str:
    """SHA-256 of a file (remembered per resolved path, size and modification time within a process)."""
    real = Path(path).resolve()
    st = real.stat()
    key = (str(real), st.st_size, st.st_mtime_ns)
    if key not in _HASHES:
        digest = hashlib.sha256()
        with open(real, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
        _HASHES[key] = digest.hexdigest()
    return _HASHES[key]


def model_files(folder: Path) -> list[Path]:
    """The files a model is loaded from: every ``*.json``, and the ``*.safetensors`` weights (else ``*.bin``)."""
    files = sorted(p for p in Path(folder).rglob("*") if p.is_file() and RECORD_FOLDER not in p.parts)
    weights = [p for p in files if p.suffix == ".safetensors"] or [p for p in files if p.suffix == ".bin"]
    return sorted([p for p in files if p.suffix == ".json"] + weights)


def file_hashes(folder: Path) -> dict[str, str]:
    """``{relative path: sha256}`` of :func:`model_files`."""
    folder = Path(folder)
    return {p.relative_to(folder).as_posix(): sha256_file(p) for p in model_files(folder)}


# -- resolution ------------------------------------------------------------------
@dataclass(kw_only=True)
class ResolvedModel:
    """A model folder on disk, where it came from and the hashes of its files."""

    spec: ModelSpec
    path: Path
    commit: str | None = None
    files: dict[str, str] = field(default_factory=dict)
    downloaded: bool = False

    @property
    def key(self) -> str:
        """A hash of the model's identity and the contents of its files (for prediction caches)."""
        text = json.dumps({"id": self.spec.repo_id, "commit": self.commit, "files": self.files}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()

    def record(self) -> dict[str, Any]:
        """For ``result.json``: source, id, requested revision, commit, folder and file hashes."""
        out: dict[str, Any] = {"source": self.spec.source, "value": self.spec.value, "path": str(self.path)}
        if self.spec.source == "hub":
            out.update({"id": self.spec.repo_id, "revision": self.spec.revision, "commit": self.commit,
                        "downloaded": self.downloaded})
        out["sha256"] = dict(self.files)
        return out


def _unavailable(spec: ModelSpec, key: str, why: str) -> ModelUnavailable:
    return ModelUnavailable(f"{key}={spec.value}: {spec.repo_id}@{spec.revision} is not in the Hugging Face cache "
                            f"({hub_cache_dir()}) and {why}; fetch it on a connected machine with: "
                            f"wildbench models pull {spec.pull_id}")


def cached_snapshot(spec: ModelSpec) -> Path | None:
    """The cached snapshot folder of a hub ``spec`` (with a ``config.json``), or None; never a network call."""
    cache = hub_cache_dir()
    revision = spec.revision or "main"
    if HEX.match(revision) and len(revision) < 40:
        snapshots = repo_folder(spec.repo_id, cache) / "snapshots"
        found = sorted(p.name for p in snapshots.glob(f"{revision}*") if p.is_dir()) if snapshots.is_dir() else []
        if len(found) != 1:
            return None
        revision = found[0]
    from huggingface_hub import snapshot_download
    from huggingface_hub.errors import LocalEntryNotFoundError

    try:
        path = Path(snapshot_download(spec.repo_id, revision=revision, cache_dir=cache, local_files_only=True))
    except (LocalEntryNotFoundError, OSError, ValueError):
        return None
    return path if (path / "config.json").is_file() else None


_REACHABLE: dict[tuple[str, str, str], float] = {}


def hub_reachable(spec: ModelSpec, key: str, timeout: float = HUB_TIMEOUT_S) -> str | None:
    """``None`` when the hub answers for ``spec`` (remembered for a minute), else why it cannot be asked.

    Raises :class:`ModelUnavailable` when the hub answers that the model or revision does not exist.
    """
    if hub_offline():
        return "HF_HUB_OFFLINE=1 forbids fetching it"
    memo = (spec.repo_id or "", spec.revision or "", str(hub_cache_dir()))
    if time.monotonic() - _REACHABLE.get(memo, -1e9) < 60:
        return None
    from huggingface_hub import HfApi
    from huggingface_hub.errors import RepositoryNotFoundError, RevisionNotFoundError

    try:
        HfApi().model_info(spec.repo_id, revision=spec.revision, timeout=timeout)
    except RevisionNotFoundError:
        raise ModelUnavailable(f"{key}={spec.value}: the hub has no revision {spec.revision!r} of "
                               f"{spec.repo_id}") from None
    except RepositoryNotFoundError:
        raise ModelUnavailable(f"{key}={spec.value}: the hub has no model {spec.repo_id} (or it is private "
                               "or gated)") from None
    except Exception as exc:  # no network, DNS, timeout, proxy, hub down
        return f"the hub cannot be reached ({type(exc).__name__})"
    _REACHABLE[memo] = time.monotonic()
    return None


def missing_model(value: str, key: str) -> tuple[ModelSpec, str] | None:
    """None when ``value`` can be loaded (a model folder, or a hub model that is cached or can be fetched
    now), else the hub spec and why it cannot be had.  Raises :class:`ConfigError` for a folder that is no
    model and :class:`ModelUnavailable` when the hub says there is no such model.  Cheap: no download, and
    no network call for a cached model."""
    spec = parse_model_spec(value)
    if spec.source == "folder":
        if not (spec.folder / "config.json").is_file():
            hint = " nor a hub id org/name[@revision]" if not HUB_ID.match(str(value).partition("@")[0]) else ""
            raise ConfigError(f"{key}={value}: not a local transformers model folder (no config.json){hint}")
        return None
    if cached_snapshot(spec) is None:
        why = hub_reachable(spec, key)
        if why is not None:
            return spec, why
    return None


def check_models(values: dict[str, str]) -> None:
    """Raise :class:`ModelUnavailable` (one line) when a model of ``{key: value}`` can be neither loaded nor
    fetched; several such models are named together, with one command that fetches them all."""
    missing = {key: m for key, value in values.items() if (m := missing_model(value, key)) is not None}
    if len(missing) == 1:
        key, (spec, why) = next(iter(missing.items()))
        raise _unavailable(spec, key, why)
    if missing:
        names = ", ".join(f"{key}={spec.value}" for key, (spec, _) in missing.items())
        why = next(iter(missing.values()))[1]
        raise ModelUnavailable(f"{names}: not in the Hugging Face cache ({hub_cache_dir()}) and {why}; fetch them "
                               "on a connected machine with: wildbench models pull "
                               + " ".join(spec.pull_id for spec, _ in missing.values()))


def check_model(value: str, key: str) -> ModelSpec:
    """Raise :class:`ConfigError` unless ``value`` can be loaded (:func:`missing_model`); the parsed spec."""
    check_models({key: value})
    return parse_model_spec(value)


def resolve_model(value: str | Path, key: str = "model", *, download: bool = True) -> ResolvedModel:
    """The folder to load ``value`` from (module doc), fetching a hub model into the cache only when it is
    not cached and the hub can be reached (and ``download``)."""
    spec = parse_model_spec(value)
    if spec.source == "folder":
        return ResolvedModel(spec=spec, path=spec.folder,
                             files=file_hashes(spec.folder) if spec.folder.is_dir() else {})
    path = cached_snapshot(spec)
    downloaded = False
    if path is None:
        why = "downloads are off here" if not download else hub_reachable(spec, key)
        if why is not None:
            raise _unavailable(spec, key, why)
        path = pull(spec)
        downloaded = True
    return ResolvedModel(spec=spec, path=path, commit=path.name, files=file_hashes(path), downloaded=downloaded)


def prediction_key(stored: str, source: ResolvedModel, model_path: Path, processor: Any, input_size: Any,
                   device: Any) -> dict[str, Any]:
    """What a learned model's stored predictions depend on (the prediction cache's key): what is ``stored``,
    the model and its files, its pre-processing and the libraries that run it."""
    import torch
    import transformers

    return {"stored": stored, "model": source.key, "model_id": source.spec.repo_id or str(model_path),
            "commit": source.commit, "input_size": None if processor is not None else input_size,
            "processor": type(processor).__name__ if processor is not None else None,
            "device": str(device), "transformers": transformers.__version__, "torch": torch.__version__}


# -- pull and verify -------------------------------------------------------------
def record_path(repo_id: str, commit: str, cache: Path | None = None) -> Path:
    """Where ``wildbench models pull`` records the hashes of a snapshot."""
    return repo_folder(repo_id, cache) / RECORD_FOLDER / f"{commit}.json"


def pull(spec: ModelSpec | str, *, force: bool = False) -> Path:
    """Download a hub model into the hub cache (``snapshot_download``), record its files' hashes, and return
    the snapshot folder."""
    if isinstance(spec, str):
        spec = parse_model_spec(spec)
    if spec.source != "hub":
        raise ConfigError(f"{spec.value}: not a hub id org/name[@revision]")
    from huggingface_hub import snapshot_download

    preset = MODEL_PRESETS.get(spec.repo_id)
    patterns = list(preset.allow_patterns if preset else DEFAULT_PATTERNS)
    path = Path(snapshot_download(spec.repo_id, revision=spec.revision, cache_dir=hub_cache_dir(),
                                  allow_patterns=patterns, force_download=force))
    write_record(spec, path)
    return path


def write_record(spec: ModelSpec, path: Path) -> Path:
    """Record a snapshot's file hashes (and sizes) beside it in the hub cache."""
    import huggingface_hub

    files = {name: {"sha256": digest, "bytes": (path / name).stat().st_size}
             for name, digest in file_hashes(path).items()}
    record = {"id": spec.repo_id, "revision": spec.revision, "commit": path.name, "files": files,
              "pulled_at": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "huggingface_hub": huggingface_hub.__version__}
    out = path.parents[1] / RECORD_FOLDER / f"{path.name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    os.replace(tmp, out)
    return out


def pull_records(cache: Path | None = None) -> list[Path]:
    """Every pull record in the hub cache."""
    cache = cache or hub_cache_dir()
    return sorted(cache.glob(f"models--*/{RECORD_FOLDER}/*.json")) if cache.is_dir() else []


@dataclass(kw_only=True)
class Verification:
    """The result of checking one cached snapshot against its pull record."""

    id: str
    commit: str | None
    ok: bool
    problems: list[str] = field(default_factory=list)
    files: int = 0


def verify_record(record_file: Path) -> Verification:
    """Check that a pulled snapshot still has every recorded file, with the recorded SHA-256."""
    try:
        record = json.loads(Path(record_file).read_text())
        repo_id, commit, files = record["id"], record["commit"], dict(record["files"])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return Verification(id=str(record_file), commit=None, ok=False, problems=[f"unreadable record ({exc})"])
    snapshot = Path(record_file).parents[1] / "snapshots" / commit
    problems = []
    if not snapshot.is_dir():
        problems.append(f"snapshot folder {snapshot} is missing")
    else:
        for name, entry in sorted(files.items()):
            path = snapshot / name
            if not path.is_file():
                problems.append(f"{name}: missing")
            elif sha256_file(path) != entry["sha256"]:
                problems.append(f"{name}: sha256 {sha256_file(path)[:12]}... differs from the recorded "
                                f"{entry['sha256'][:12]}...")
        extra = sorted(set(file_hashes(snapshot)) - set(files))
        problems += [f"{name}: not in the pull record" for name in extra]
    return Verification(id=repo_id, commit=commit, ok=not problems, problems=problems, files=len(files))


def local_commit(spec: ModelSpec) -> str | None:
    """The commit a hub ``spec``'s revision names in the local cache (snapshots, pull records, refs), or None."""
    repo = repo_folder(spec.repo_id)
    revision = spec.revision or "main"
    if HEX.match(revision):
        if len(revision) == 40:
            return revision
        names = {p.name for p in (repo / "snapshots").glob(f"{revision}*")}
        names |= {p.stem for p in (repo / RECORD_FOLDER).glob(f"{revision}*.json")}
        return names.pop() if len(names) == 1 else None
    ref = repo / "refs" / revision
    return ref.read_text().strip() if ref.is_file() else None


def verify(ids: list[str] | tuple[str, ...] = ()) -> list[Verification]:
    """Verify the pull records of ``ids`` (hub ids, ``@revision`` optional), or of every pulled model."""
    records = pull_records()
    if not ids:
        return [verify_record(r) for r in records]
    out = []
    for value in ids:
        spec = parse_model_spec(value)
        if spec.source != "hub":
            out.append(Verification(id=value, commit=None, ok=False, problems=["not a hub id org/name[@revision]"]))
            continue
        commit = local_commit(spec)
        record = record_path(spec.repo_id, commit) if commit else None
        if record is not None and record.is_file():
            out.append(verify_record(record))
        elif cached_snapshot(spec) is None:
            out.append(Verification(id=spec.repo_id, commit=commit, ok=False, problems=[
                f"not in the cache {hub_cache_dir()} at {spec.revision} (wildbench models pull {spec.pull_id})"]))
        else:
            out.append(Verification(id=spec.repo_id, commit=commit, ok=False, problems=[
                "cached, but with no pull record to check it against (wildbench models pull records one)"]))
    return out
