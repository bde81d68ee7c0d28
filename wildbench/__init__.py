"""wildbench: benchmark harness and robust reference SLAM for long in-the-wild videos."""

from importlib.metadata import PackageNotFoundError, version as _version

# OpenCV must be loaded before pycolmap: in the other order a later cv2.imwrite of a PNG aborts the process
# ("free(): invalid pointer", pycolmap 4.2.1 + opencv-python-headless 4.14). Every module that may import
# pycolmap imports wildbench first, so this one line orders them for the whole project.
import cv2 as _cv2  # noqa: F401,E402

try:
    __version__ = _version("wildbench")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"
