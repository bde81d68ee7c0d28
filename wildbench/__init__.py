"""wildbench: benchmark harness and robust reference SLAM for long in-the-wild videos."""

from importlib.metadata import PackageNotFoundError, version as _version

try:
    __version__ = _version("wildbench")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
