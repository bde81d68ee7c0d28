"""Exceptions that the CLI turns into one clear line and exit code 2."""

from __future__ import annotations

from pathlib import Path


class WildbenchError(Exception):
    """Base class for errors caused by the user's input or configuration."""


class InputError(WildbenchError):
    """Bad input data; the message names the offending file or value."""

    def __init__(self, path: str | Path | None, message: str):
        self.path = None if path is None else Path(path)
        super().__init__(f"{self.path}: {message}" if self.path is not None else message)


class ConfigError(WildbenchError):
    """Unknown or malformed configuration key or value."""
