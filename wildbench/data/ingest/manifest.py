"""The datasets manifest: the paper's real-video sequences and their published numbers.

``datasets_manifest/sequences/<name>.toml`` holds one sequence of the paper's
Table II each (source URL and start offset, extraction settings, expected
frame count, and the paper's COLMAP / GLOMAP / own-method numbers);
``datasets_manifest/paper.toml`` holds what the paper says about all of them;
``datasets_manifest/schema.json`` (JSON Schema) validates each entry.
Values the paper does not give are the string ``"unknown"``.

An entry may name a GPS track of its video (``[gps]``: ``source``, a ``.gpx``/``.csv`` file path, relative
to the entry's file, or an ``http(s)://`` URL; optional ``format``, ``offset_s``, ``accuracy_m``,
``max_gap_s``, ``note``: :class:`ManifestGps`).  ``wildbench datasets fetch`` applies it as
``datasets ingest --gps`` does (:func:`wildbench.data.ingest.gps.attach_gps`).

Manifest names are also dataset names (:func:`dataset_source`): they resolve
to ``<cache>/sequences/<name>`` once ``wildbench datasets fetch NAME`` has
ingested the video.
"""

from __future__ import annotations

import json
import math
import os
import re
import tomllib
from urllib.parse import urlparse
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from wildbench.core.errors import InputError

UNKNOWN = "unknown"
#: The paper's method key, and which wildbench reconstructor stands for each published method.
PUBLISHED_METHOD_OF = {"colmap": "colmap", "glomap": "glomap", "wildslam": "ours", "ours": "ours"}


def manifest_dir() -> Path:
    """The manifest folder: ``$WILDBENCH_MANIFEST`` or ``datasets_manifest/`` of this checkout."""
    env = os.environ.get("WILDBENCH_MANIFEST")
    return Path(env) if env else Path(__file__).resolve().parents[3] / "datasets_manifest"


# -- a small JSON Schema validator (the subset schema.json uses) --------------
_TYPES = {"object": dict, "array": list, "string": str, "boolean": bool}


def _type_ok(value: Any, kind: str) -> bool:
    if kind == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return isinstance(value, _TYPES[kind])


def validate(value: Any, schema: dict[str, Any], root: dict[str, Any] | None = None, where: str = "") -> list[str]:
    """Errors of ``value`` against a JSON Schema (type, enum, const, required, properties,
    additionalProperties, items, min/maxItems, minLength, pattern, minimum, maximum,
    exclusiveMinimum, anyOf, local ``$ref``); an empty list means valid."""
    root = schema if root is None else root
    here = where or "<entry>"
    if "$ref" in schema:
        target: Any = root
        for part in schema["$ref"].lstrip("#/").split("/"):
            target = target[part]
        return validate(value, target, root, where)
    if "anyOf" in schema:
        if not any(not validate(value, option, root, where) for option in schema["anyOf"]):
            return [f"{here}: {value!r} matches none of {schema['anyOf']}"]
        return []
    if "const" in schema and (value != schema["const"] or type(value) is not type(schema["const"])):
        return [f"{here}: must be {schema['const']!r}, got {value!r}"]
    if "enum" in schema and not any(value == e and type(value) is type(e) for e in schema["enum"]):
        return [f"{here}: must be one of {schema['enum']}, got {value!r}"]
    if "type" in schema and not _type_ok(value, schema["type"]):
        return [f"{here}: must be of type {schema['type']}, got {type(value).__name__} {value!r}"]
    errors: list[str] = []
    if isinstance(value, dict):
        for key in schema.get("required", []):
            if key not in value:
                errors.append(f"{here}: missing key {key!r}")
        props = schema.get("properties", {})
        for key, item in value.items():
            path = f"{where}.{key}" if where else key
            if key in props:
                errors += validate(item, props[key], root, path)
            elif schema.get("additionalProperties") is False:
                errors.append(f"{here}: unknown key {key!r}")
    if isinstance(value, list):
        if len(value) < schema.get("minItems", 0) or len(value) > schema.get("maxItems", len(value)):
            errors.append(f"{here}: wrong number of items ({len(value)})")
        if "items" in schema:
            for i, item in enumerate(value):
                errors += validate(item, schema["items"], root, f"{where}[{i}]")
    if isinstance(value, str):
        if len(value) < schema.get("minLength", 0):
            errors.append(f"{here}: too short")
        if "pattern" in schema and not re.search(schema["pattern"], value):
            errors.append(f"{here}: {value!r} does not match {schema['pattern']!r}")
    if _type_ok(value, "number"):
        if "minimum" in schema and value < schema["minimum"]:
            errors.append(f"{here}: {value} < minimum {schema['minimum']}")
        if "maximum" in schema and value > schema["maximum"]:
            errors.append(f"{here}: {value} > maximum {schema['maximum']}")
        if "exclusiveMinimum" in schema and value <= schema["exclusiveMinimum"]:
            errors.append(f"{here}: {value} <= exclusive minimum {schema['exclusiveMinimum']}")
    return errors


def check_consistency(data: dict[str, Any]) -> list[str]:
    """Cross-field checks the schema cannot express (transcription guards)."""
    errors = []
    ex = data["extraction"]
    if abs(ex["duration_s"] * ex["fps"] - ex["expected_frames"]) > 1.0:
        errors.append(f"duration_s {ex['duration_s']} x fps {ex['fps']} != expected_frames {ex['expected_frames']}")
    for method, row in data["published"]["overall"].items():
        if row["registered"] > ex["expected_frames"]:
            errors.append(f"published.overall.{method}: registered {row['registered']} "
                          f"> frames {ex['expected_frames']}")
    for method, row in data["published"].get("psnr", {}).items():
        if not row["min"] <= row["avg"] <= row["max"]:
            errors.append(f"published.psnr.{method}: not min <= avg <= max ({row})")
    start = data["source"]["start_s"]
    match = re.search(r"[?&]t=(\d+)", data["source"]["url"])
    if (match is None) != (start == UNKNOWN) or (match and int(match.group(1)) != start):
        errors.append(f"source.start_s {start!r} disagrees with the URL {data['source']['url']}")
    if "gps" in data:
        errors += _check_gps(data["gps"])
    return errors


def is_url(source: str) -> bool:
    return urlparse(source).scheme in ("http", "https")


def gps_format(gps: dict[str, Any]) -> str | None:
    """``gpx`` or ``csv``: a ``[gps]`` table's ``format``, else its source's suffix (None when neither says)."""
    source = str(gps["source"])
    suffix = Path(urlparse(source).path if is_url(source) else source).suffix.lower().lstrip(".")
    return gps.get("format") or (suffix if suffix in GPS_FORMATS else None)


def _check_gps(gps: dict[str, Any]) -> list[str]:
    """What the schema cannot say of a ``[gps]`` table: finite numbers (TOML has nan and inf), a format."""
    errors = []
    for key in ("offset_s", "accuracy_m", "max_gap_s"):
        if key in gps and not math.isfinite(gps[key]):
            errors.append(f"gps.{key}: {gps[key]!r} is not a finite number")
    source = str(gps["source"])
    if urlparse(source).scheme and not is_url(source):
        errors.append(f"gps.source: {source!r} is neither a file path nor an http(s):// URL")
    elif is_url(source):
        if gps_format(gps) is None:
            errors.append(f"gps.source: the URL {source} does not end in .gpx or .csv; say which with "
                          "gps.format = \"gpx\" or \"csv\"")
    else:
        suffix = Path(source).suffix.lower().lstrip(".")
        if suffix not in GPS_FORMATS:
            errors.append(f"gps.source: {source!r} is not a .gpx or .csv file")
        elif gps.get("format", suffix) != suffix:
            errors.append(f"gps.format {gps['format']!r} disagrees with the file {source!r}")
    return errors


# -- entries ------------------------------------------------------------------
#: Track formats a ``[gps]`` table may name (those :func:`wildbench.data.ingest.gps.read_track` reads).
GPS_FORMATS = ("gpx", "csv")


@dataclass(kw_only=True, frozen=True)
class ManifestGps:
    """An entry's ``[gps]`` table: where its video's GPS track is, and how to match it to the frames."""

    #: As written in the entry: a file path (relative to the entry's file) or an http(s) URL.
    source: str
    format: str  # gpx or csv
    #: ``--gps-offset``: track time of frame 0, seconds after the track's first fix.
    offset_s: float = 0.0
    #: ``--gps-accuracy``: the track's stated accuracy (metres), None when not stated.
    accuracy_m: float | None = None
    #: ``--gps-max-gap`` (None: the ingest default).
    max_gap_s: float | None = None
    note: str = ""
    #: The entry's file, which a relative ``source`` is relative to.
    entry_path: Path | None = None

    @property
    def is_url(self) -> bool:
        return is_url(self.source)

    def local_path(self) -> Path | None:
        """The track file of a path ``source`` (None for a URL)."""
        if self.is_url:
            return None
        path = Path(self.source).expanduser()
        return path if path.is_absolute() or self.entry_path is None else self.entry_path.parent / path

    def describe(self) -> str:
        parts = [f"offset {self.offset_s:g} s"]
        if self.accuracy_m is not None:
            parts.append(f"accuracy {self.accuracy_m:g} m")
        if self.max_gap_s is not None:
            parts.append(f"max gap {self.max_gap_s:g} s")
        return f"{self.source} ({self.format}; {', '.join(parts)})"


@dataclass(kw_only=True, frozen=True)
class ManifestEntry:
    """One real-video sequence of the manifest."""

    name: str
    title: str
    location: str
    url: str
    youtube_id: str
    start_s: float | None  # None: unknown
    fps: float
    fps_basis: str
    drone: bool | None  # None: unknown
    width: int
    height: int
    expected_frames: int
    duration_s: float
    published: dict[str, Any]
    path: Path
    raw: dict[str, Any]
    #: The ``[gps]`` table, None when the entry names no GPS track.
    gps: ManifestGps | None = None

    @property
    def start_known(self) -> bool:
        return self.start_s is not None

    def describe(self) -> str:
        start = f"from {self.start_s:g} s" if self.start_known else "start unknown"
        return (f"{self.title}: {self.expected_frames} frames at {self.fps:g} fps, {self.width}x{self.height}, "
                f"{start} ({self.url})")


def _entry(path: Path, schema: dict[str, Any]) -> ManifestEntry:
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise InputError(path, f"cannot parse manifest entry: {exc}") from None
    errors = validate(data, schema)
    if not errors:
        errors = check_consistency(data)
    if errors:
        raise InputError(path, "invalid manifest entry: " + "; ".join(errors))
    if data["name"] != path.stem:
        raise InputError(path, f"name {data['name']!r} differs from the file name {path.stem!r}")
    src, ex = data["source"], data["extraction"]
    return ManifestEntry(name=data["name"], title=data["title"], location=data["location"], url=src["url"],
                         youtube_id=src["youtube_id"],
                         start_s=None if src["start_s"] == UNKNOWN else float(src["start_s"]),
                         fps=float(ex["fps"]), fps_basis=ex["fps_basis"],
                         drone=None if ex["drone"] == UNKNOWN else bool(ex["drone"]),
                         width=int(ex["width"]), height=int(ex["height"]),
                         expected_frames=int(ex["expected_frames"]), duration_s=float(ex["duration_s"]),
                         published=data["published"], path=path, raw=data, gps=_gps(data.get("gps"), path))


def _gps(table: dict[str, Any] | None, path: Path) -> ManifestGps | None:
    if table is None:
        return None
    return ManifestGps(source=str(table["source"]), format=str(gps_format(table)),
                       offset_s=float(table.get("offset_s", 0.0)),
                       accuracy_m=None if table.get("accuracy_m") is None else float(table["accuracy_m"]),
                       max_gap_s=None if table.get("max_gap_s") is None else float(table["max_gap_s"]),
                       note=str(table.get("note", "")), entry_path=path)


def load_schema(folder: Path | None = None) -> dict[str, Any]:
    path = (folder or manifest_dir()) / "schema.json"
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(path, f"cannot read manifest schema: {exc}") from None


@lru_cache(maxsize=8)
def _load(folder: Path) -> dict[str, ManifestEntry]:
    schema = load_schema(folder)
    files = sorted((folder / "sequences").glob("*.toml"))
    if not files:
        raise InputError(folder / "sequences", "no manifest entries (*.toml)")
    return {e.name: e for e in (_entry(f, schema) for f in files)}


def load_manifest(folder: str | Path | None = None) -> dict[str, ManifestEntry]:
    """Every validated manifest entry by name (in file-name order)."""
    return dict(_load(Path(folder) if folder else manifest_dir()))


def paper_info(folder: str | Path | None = None) -> dict[str, Any]:
    """``paper.toml``: extraction rules, method names, table captions, the Table II time-average row."""
    path = Path(folder or manifest_dir()) / "paper.toml"
    try:
        return tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise InputError(path, f"cannot parse: {exc}") from None


def get_entry(name: str) -> ManifestEntry:
    """The entry called ``name``; an error lists the known names."""
    entries = load_manifest()
    if name not in entries:
        raise InputError(None, f"{name!r} is not in the datasets manifest; known: {', '.join(entries)}")
    return entries[name]


def published_numbers(name: str, method: str | None = None) -> dict[str, Any]:
    """The paper's published numbers for sequence ``name``.

    Without ``method``: ``{"overall": {method: {registered, models, breaks, minutes}},
    "psnr": {method: {avg, min, max}}, "psnr_clipped": [...]}`` (tables the paper does
    not give for this sequence are absent). With ``method`` (``colmap``, ``glomap``,
    ``wildslam``/``ours``): ``{"overall": {...}, "psnr": {...}}`` of that method only.
    """
    published = get_entry(name).published
    if method is None:
        return json.loads(json.dumps(published))
    if method not in PUBLISHED_METHOD_OF:
        raise InputError(None, f"the paper publishes no numbers for method {method!r}; "
                               f"known: {', '.join(PUBLISHED_METHOD_OF)}")
    key = PUBLISHED_METHOD_OF[method]
    out: dict[str, Any] = {"overall": dict(published["overall"][key])}
    if "psnr" in published:
        out["psnr"] = dict(published["psnr"][key])
    if "psnr_clipped" in published:
        out["psnr_clipped"] = [{"frames": list(seg["frames"]), "psnr": seg[key]} for seg in published["psnr_clipped"]]
    return out


def published_of(sequences: list[str]) -> dict[str, dict[str, Any]]:
    """:func:`published_numbers` of each of ``sequences`` that is in the manifest, by name (what a report shows
    beside its own tables)."""
    known = load_manifest()
    return {name: published_numbers(name) for name in sequences if name in known}


# -- dataset names ------------------------------------------------------------
def sequence_folder(name: str) -> Path:
    """Where ``wildbench datasets fetch NAME`` puts the ingested sequence."""
    from wildbench.data.datasets import cache_dir

    return cache_dir() / "sequences" / name


def _describe() -> list[tuple[str, str]]:
    rows = []
    for name, entry in load_manifest().items():
        state = "ingested" if (sequence_folder(name) / "sequence.json").is_file() else \
            f"not fetched: 'wildbench datasets fetch {name}'"
        rows.append((name, f"{entry.describe()} [{state}]"))
    return rows


def _resolve(spec: str) -> Path | None:
    entries = load_manifest()
    if spec not in entries:
        return None
    folder = sequence_folder(spec)
    if (folder / "sequence.json").is_file():
        return folder
    raise InputError(folder, f"manifest sequence {spec!r} is not ingested yet: run 'wildbench datasets fetch {spec}' "
                             f"(downloads {entries[spec].url} with yt-dlp), or, with the video at hand, "
                             f"'wildbench datasets fetch {spec} --from-file VIDEO'")


def dataset_source():
    """The manifest's entries as dataset names (for :data:`wildbench.data.datasets.SOURCE_MODULES`)."""
    from wildbench.data.datasets import DatasetSource

    return DatasetSource(kind="manifest", describe=_describe, resolve=_resolve)
