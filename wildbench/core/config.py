"""Config values from the command line and suite files: ``--set key=value`` parsing, conversion of a
string (or TOML value) to a dataclass field's annotated type, and a dataclass built from overrides.

A config may nest others: a field whose type is a dataclass is a *section*, reached by dotted keys
(``--set refine.overlap=10``, ``--set loop.verify.min_inliers=30``).  A section is named by its field's
metadata ``section`` (see :func:`section`) or else by the field's name, so a section can share its name with a
plain key (``refine=triangulate`` and ``refine.overlap=10``).  Keys of a section that its parent sets itself are
listed in the metadata's ``set_by`` and refused."""

from __future__ import annotations

import dataclasses
import re
import types
import typing
from typing import Any, Literal, Mapping, TypeVar

from wildbench.core.errors import ConfigError, InputError

T = TypeVar("T")


def help_text(text: str, aliases: tuple[str, ...] = ()) -> dict[str, Any]:
    """Field metadata with a config key's help: ``field(default=..., metadata=help_text("..."))``; ``aliases``
    are other keys that set the same field (e.g. a dotted spelling)."""
    return {"help": text, "aliases": tuple(aliases)} if aliases else {"help": text}


def section(name: str, text: str, set_by: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Metadata of a nested config field: ``field(default_factory=Sub, metadata=section("calib", "..."))``.

    ``set_by`` maps a key of the section to the parent key that sets it (a dotted override of it is refused).
    """
    return {"help": text, "section": name, "set_by": dict(set_by or {})}


def sections(cls: type) -> dict[str, dataclasses.Field]:
    """The nested config fields of dataclass ``cls`` by their dotted name."""
    hints = typing.get_type_hints(cls)
    return {f.metadata.get("section", f.name): f for f in dataclasses.fields(cls)
            if isinstance(hints[f.name], type) and dataclasses.is_dataclass(hints[f.name])}


def _settable(cls: type, prefix: str = "", path: tuple[str, ...] = ()
              ) -> list[tuple[str, tuple[str, ...], dataclasses.Field]]:
    """``(dotted key, attribute path, field)`` of every settable key of dataclass ``cls``, in field order; a
    section's keys that its parent sets (``set_by``) are left out."""
    hints = typing.get_type_hints(cls)
    nested = {f.name: name for name, f in sections(cls).items()}
    out: list[tuple[str, tuple[str, ...], dataclasses.Field]] = []
    for f in dataclasses.fields(cls):
        if f.name not in nested:
            out.append((prefix + f.name, path + (f.name,), f))
            continue
        head, set_by = f"{prefix}{nested[f.name]}.", f.metadata.get("set_by", {})
        out += [row for row in _settable(hints[f.name], head, path + (f.name,)) if row[0][len(head):] not in set_by]
    return out


def describe_keys(cls: type) -> list[tuple[str, Any, str]]:
    """``(key, default, help)`` of every settable key of dataclass ``cls``, sections' keys dotted, in field order."""
    def default(f: dataclasses.Field) -> Any:
        if f.default is not dataclasses.MISSING:
            return f.default
        return f.default_factory() if f.default_factory is not dataclasses.MISSING else None

    return [(key, default(f), f.metadata.get("help", "")) for key, _, f in _settable(cls)]


def config_values(config: Any) -> dict[str, Any]:
    """The value of every settable key of a config instance, by the dotted keys of :func:`describe_keys`."""
    def value(path: tuple[str, ...]) -> Any:
        obj = config
        for name in path:
            obj = getattr(obj, name)
        return obj

    return {key: value(path) for key, path, _ in _settable(type(config))}


def _flatten(overrides: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """TOML tables (nested dicts) as dotted keys."""
    out: dict[str, Any] = {}
    for key, value in overrides.items():
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def parse_set_options(items: list[str] | tuple[str, ...]) -> dict[str, str]:
    """Parse ``--set key=value`` strings into a dict."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item!r}: expected key=value")
        out[key.strip()] = value.strip()
    return out


def parse_size(text: str, flag: str = "size", positive: bool = False) -> tuple[int, int]:
    """``"512x288"`` -> ``(512, 288)``; anything else raises :class:`InputError` naming ``flag`` (the option or key
    it came from), and so does a zero width or height when ``positive``."""
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", str(text))
    if not match:
        raise InputError(None, f"{flag} must look like WIDTHxHEIGHT (e.g. 512x288), got {text!r}")
    width, height = int(match.group(1)), int(match.group(2))
    if positive and (width <= 0 or height <= 0):
        raise InputError(None, f"{flag} {text}: width and height must be positive")
    return width, height


def parse_number(text: str, kind: type, flag: str):
    """``text`` as ``kind`` (``int`` or ``float``); :class:`InputError` naming ``flag`` otherwise."""
    try:
        return kind(text)
    except (TypeError, ValueError):
        raise InputError(None, f"{flag} must be {'an integer' if kind is int else 'a number'}, got {text!r}") from None


def coerce(value: Any, annotation: Any, key: str) -> Any:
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
                return coerce(value, arg, key)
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
        return origin(coerce(v, inner, key) for v in items)
    return value


def _resolve_aliases(cls: type, overrides: dict[str, Any], prefix: str) -> dict[str, Any]:
    """``overrides`` with every alias of a field of ``cls`` (:func:`help_text`) replaced by the field's name; a
    field set under two names raises ConfigError."""
    aliases = {a: f.name for f in dataclasses.fields(cls) for a in f.metadata.get("aliases", ())}
    out: dict[str, Any] = {}
    given_as: dict[str, str] = {}
    for key, value in overrides.items():
        name = aliases.get(key, key)
        if name in out:
            raise ConfigError(f"{prefix}{given_as[name]} and {prefix}{key} set the same key: give one of them")
        out[name], given_as[name] = value, key
    return out


def from_overrides(cls: type[T], overrides: Mapping[str, Any] | None, *, what: str, _prefix: str = "") -> T:
    """An instance of dataclass ``cls`` from ``key=value`` overrides (strings or TOML values), the other fields
    at their defaults; dotted keys set the nested sections (module doc).  An unknown key or a bad value
    raises ConfigError naming it (``what`` names the config in the messages)."""
    overrides = _resolve_aliases(cls, _flatten(overrides or {}), _prefix)
    hints = typing.get_type_hints(cls)
    nested = sections(cls)
    plain = {f.name for f in dataclasses.fields(cls)} - {f.name for f in nested.values()}
    flat: dict[str, Any] = {}
    inner: dict[str, dict[str, Any]] = {}
    unknown: list[str] = []
    for key, value in overrides.items():
        name = max((n for n in nested if key.startswith(n + ".")), key=len, default=None)
        if key in plain:
            flat[key] = value
        elif name is None:
            unknown.append(_prefix + key)
        elif key[len(name) + 1:] in nested[name].metadata.get("set_by", {}):
            raise ConfigError(f"{_prefix}{key}: set by {nested[name].metadata['set_by'][key[len(name) + 1:]]} "
                              f"for {what}; set that instead")
        else:
            inner.setdefault(name, {})[key[len(name) + 1:]] = value
    if unknown:
        known = [_prefix + k for k in sorted(plain)] + [f"{_prefix}{n}.*" for n in sorted(nested)]
        raise ConfigError(f"unknown config key(s) {', '.join(unknown)} for {what}; "
                          f"known: {', '.join(known) or '(none)'}")
    values = {k: coerce(v, hints[k], _prefix + k) for k, v in flat.items()}
    for name, sub in inner.items():
        values[nested[name].name] = from_overrides(hints[nested[name].name], sub, what=what,
                                                   _prefix=f"{_prefix}{name}.")
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{what}{' section ' + _prefix[:-1] if _prefix else ''}: {exc}") from None
