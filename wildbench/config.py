"""Config values from the command line and suite files: ``--set key=value`` parsing, conversion of a
string (or TOML value) to a dataclass field's annotated type, and a dataclass built from overrides."""

from __future__ import annotations

import dataclasses
import types
import typing
from typing import Any, Literal, Mapping, TypeVar

from wildbench.errors import ConfigError

T = TypeVar("T")


def help_text(text: str) -> dict[str, str]:
    """Field metadata with a config key's help: ``field(default=..., metadata=help_text("..."))``."""
    return {"help": text}


def parse_set_options(items: list[str] | tuple[str, ...]) -> dict[str, str]:
    """Parse ``--set key=value`` strings into a dict."""
    out: dict[str, str] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item!r}: expected key=value")
        out[key.strip()] = value.strip()
    return out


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


def from_overrides(cls: type[T], overrides: Mapping[str, Any] | None, *, what: str) -> T:
    """An instance of dataclass ``cls`` from ``key=value`` overrides (strings or TOML values), the other fields
    at their defaults; an unknown key or a bad value raises ConfigError naming it (``what`` names the
    config in the messages)."""
    overrides = dict(overrides or {})
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise ConfigError(f"unknown config key(s) {', '.join(unknown)} for {what}; "
                          f"known: {', '.join(sorted(names)) or '(none)'}")
    values = {k: coerce(v, hints[k], k) for k, v in overrides.items()}
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{what}: {exc}") from None
