"""What produced a run, recorded beside its results: the git state of the code and the harness limits.

:func:`harness_details` is stored in a run's ``result.json`` under
``details.harness`` (by the worker, or by the runner when it writes the
result of a run it had to kill), so that a report can say which commit
produced each run even when one compare folder holds runs of several
commits.  Run folders written before this was recorded simply lack the key.
"""

from __future__ import annotations

import subprocess
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from wildbench.app.runner.plan import RunTask

#: The source tree this module was imported from (the repository root in a checkout).
REPO = Path(__file__).resolve().parents[3]


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True, timeout=5)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return out.stdout if out.returncode == 0 else None


def git_commit() -> str | None:
    """``HEAD`` of the source tree wildbench runs from, or None outside a git checkout."""
    out = _git("rev-parse", "HEAD")
    return out.strip() or None if out is not None else None


def git_dirty() -> bool | None:
    """Whether tracked files differ from ``HEAD`` (uncommitted edits), or None outside a git checkout."""
    out = _git("status", "--porcelain", "--untracked-files=no")
    return bool(out.strip()) if out is not None else None


def harness_details(task: "RunTask") -> dict[str, Any]:
    """``details.harness`` of a run's ``result.json``: git commit and state, and the run's limits."""
    return {"git_commit": git_commit(), "git_dirty": git_dirty(), "timeout_s": task.timeout_s,
            "memory_limit_gb": task.memory_limit_gb}

