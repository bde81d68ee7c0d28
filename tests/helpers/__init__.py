"""Helpers the tests and benchmarks share: fixtures written on the fly, accuracy checks."""
