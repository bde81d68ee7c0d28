"""wildbench: benchmark harness and robust reference SLAM for long in-the-wild videos."""

# OpenCV must be loaded before pycolmap: in the other order a later cv2.imwrite of a PNG aborts the process
# ("free(): invalid pointer", pycolmap 4.2.1 + opencv-python-headless 4.14). Every module that may import
# pycolmap imports wildbench first, so this one line orders them for the whole project.
import cv2 as _cv2  # noqa: F401


def __getattr__(name: str) -> str:
    """``wildbench.__version__``, read from the installed metadata on first use (importlib.metadata is slow
    to import, and most commands never ask)."""
    if name != "__version__":
        raise AttributeError(f"module 'wildbench' has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        value = version("wildbench")
    except PackageNotFoundError:  # running from a source tree that is not installed
        value = "0.0.0+unknown"
    globals()["__version__"] = value
    return value
