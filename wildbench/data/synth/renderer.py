"""Robust mitsuba set-up for the whole project: :func:`load_mitsuba`.

mitsuba's ``llvm_ad_rgb`` variant needs an LLVM that drjit can drive; the
system default (LLVM 15 on Debian 12) aborts inside drjit, so we point
``DRJIT_LIBLLVM_PATH`` at Debian's ``libllvm19`` before drjit is imported.
When no usable LLVM is found the slower ``scalar_rgb`` variant is used and a
warning is logged.
"""

from __future__ import annotations

import logging
import os
import subprocess
from functools import lru_cache
from pathlib import Path
from types import ModuleType

log = logging.getLogger(__name__)

#: Preferred variant first.
VARIANTS = ("llvm_ad_rgb", "scalar_rgb")
_KNOWN_LLVM = (
    "/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1",
    "/usr/lib/aarch64-linux-gnu/libLLVM.so.19.1",
    "/usr/lib/llvm-19/lib/libLLVM.so.19.1",
    "/usr/lib/llvm-19/lib/libLLVM-19.so",
)


def find_libllvm() -> Path | None:
    """Path of libLLVM.so.19.1: ``$DRJIT_LIBLLVM_PATH`` if it exists, then ``dpkg -L libllvm19``, then known paths."""
    env = os.environ.get("DRJIT_LIBLLVM_PATH")
    if env and Path(env).is_file():
        return Path(env)
    candidates: list[str] = []
    try:
        out = subprocess.run(["dpkg", "-L", "libllvm19"], capture_output=True, text=True, timeout=10).stdout
        candidates += [line.strip() for line in out.splitlines() if "libLLVM" in line and ".so" in line]
    except (OSError, subprocess.SubprocessError):
        pass
    candidates.sort(key=lambda p: (not p.endswith(".so.19.1"), p))
    for path in [*candidates, *_KNOWN_LLVM]:
        if Path(path).is_file():
            return Path(path)
    return None


@lru_cache(maxsize=None)
def load_mitsuba(variant: str | None = None) -> ModuleType:
    """Import mitsuba with a working variant and return the module.

    ``variant=None`` tries ``llvm_ad_rgb`` (setting ``DRJIT_LIBLLVM_PATH``)
    and falls back to ``scalar_rgb`` with a logged warning.  ``$WILDBENCH_MI_VARIANT``
    forces a variant.  Calling it again returns the same module and variant.
    """
    variant = variant or os.environ.get("WILDBENCH_MI_VARIANT") or None
    if variant in (None, "llvm_ad_rgb"):
        lib = find_libllvm()
        if lib is not None:
            os.environ["DRJIT_LIBLLVM_PATH"] = str(lib)
    import mitsuba as mi

    wanted = [variant] if variant else list(VARIANTS)
    errors = []
    for name in wanted:
        try:
            mi.set_variant(name)
            if name.startswith("llvm"):
                mi.Float([1.0]) + 1.0  # forces drjit to initialise its LLVM backend now
            if variant is None and name != VARIANTS[0]:
                log.warning("mitsuba: llvm_ad_rgb unavailable (%s); using the slower %s variant "
                            "(install Debian's libllvm19)", "; ".join(errors), name)
            return mi
        except Exception as exc:  # noqa: BLE001 - any failure means "try the next variant"
            errors.append(f"{name}: {exc}")
    raise RuntimeError("no usable mitsuba variant: " + "; ".join(errors))


def is_jit(mi: ModuleType) -> bool:
    """Whether the active variant is a JIT (vectorised) one."""
    return not mi.variant().startswith("scalar")
