"""Embedded benchmark suites (TOML package data): ``default.toml`` is what ``wildbench compare`` runs with no arguments."""
