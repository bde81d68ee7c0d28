"""Run the VO with single-threaded OpenBLAS (numpy's and scipy's), restoring the setting afterwards.

The VO's BLAS calls are small (a 6m x P by P x 6m Schur product, m <= 10,
and 12-column frame-pair blocks).  OpenBLAS threads only add overhead there,
and on a loaded 2-core machine a lot of it: the Schur product took 24 ms with
threads against 0.9 ms without.  OpenCV keeps its own threads for LK.
Best effort: when a library or symbol is not found nothing changes.
"""

from __future__ import annotations

import ctypes
import glob
import os
from contextlib import contextmanager
from typing import Iterator

_SYMBOLS = (("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
            ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
            ("openblas_get_num_threads", "openblas_set_num_threads"))


def _controls() -> list[tuple]:
    import numpy
    import scipy

    found = []
    for module in (numpy, scipy):
        folder = os.path.join(os.path.dirname(module.__file__), "..", f"{module.__name__}.libs")
        for path in glob.glob(os.path.join(folder, "*openblas*.so*")):
            try:
                lib = ctypes.CDLL(path)
            except OSError:
                continue
            for get_name, set_name in _SYMBOLS:
                if hasattr(lib, get_name) and hasattr(lib, set_name):
                    getter, setter = getattr(lib, get_name), getattr(lib, set_name)
                    getter.restype = ctypes.c_int
                    found.append((getter, setter))
                    break
    return found


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Within the block OpenBLAS uses one thread."""
    try:
        controls = _controls()
        saved = [int(get()) for get, _ in controls]
        for _, setter in controls:
            setter(1)
    except Exception:  # noqa: BLE001 - a missing library must never stop a run
        controls, saved = [], []
    try:
        yield
    finally:
        for (_, setter), n in zip(controls, saved):
            try:
                setter(n)
            except Exception:  # noqa: BLE001
                pass
