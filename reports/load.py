"""Read a compare folder's results table (the only input of a report)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pandas as pd

from wildbench.core.errors import InputError

REQUIRED = ("sequence", "method", "seed", "status")
TABLE_NAMES = ("results.parquet", "results.csv")
#: From a run's sequence spec (``sequence_spec`` of the results table) to the sequence folder.  The application
#: passes the dataset registry's (:func:`wildbench.data.datasets.resolve_sequence`, which knows dataset names too).
Resolve = Callable[[str], Path]


def as_folder(spec: str) -> Path:
    """The :data:`Resolve` of a report that is given none: a spec is the path of a sequence folder."""
    return Path(spec).expanduser()


@dataclass(kw_only=True)
class CompareResults:
    root: Path
    runs: pd.DataFrame  # one row per run

    @property
    def methods(self) -> list[str]:
        return list(dict.fromkeys(self.runs["method"]))

    @property
    def sequences(self) -> list[str]:
        return list(dict.fromkeys(self.runs["sequence"]))

    def run_dir(self, row: pd.Series) -> Path | None:
        value = row.get("run_dir")
        if value is None or pd.isna(value):
            return None
        path = Path(str(value))
        return path if path.is_absolute() else self.root / path


def load_compare(root: str | Path) -> CompareResults:
    """The results table of a compare folder (``results.parquet``, else ``results.csv``)."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(root, "compare folder does not exist")
    for name in TABLE_NAMES:
        path = root / name
        if path.is_file():
            try:
                runs = pd.read_parquet(path) if name.endswith(".parquet") else pd.read_csv(path)
            except Exception as exc:  # pyarrow/pandas raise many types for corrupt files
                raise InputError(path, f"cannot read results table ({exc})") from None
            break
    else:
        raise InputError(root, f"no results table ({' or '.join(TABLE_NAMES)}); run 'wildbench compare' first")
    missing = [c for c in REQUIRED if c not in runs.columns]
    if missing:
        raise InputError(path, f"results table lacks column(s) {', '.join(missing)}")
    if runs.empty:
        raise InputError(path, "results table has no runs")
    return CompareResults(root=root, runs=runs)
