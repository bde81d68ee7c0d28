"""Cost and focal accuracy of the self-calibration (``calib=images``) against its settings.

Run with ``.venv/bin/python -m pytest tests/benchmarks/bench_calib.py --benchmark-enable -s -n 0``.  For each
sequence (``WILDBENCH_BENCH_CALIB_SEQUENCES``: sequence specs or folders, ``;``-separated; default the
300-frame 512x288 rotation, forward and crowd, rendered into the dataset cache when missing) and each
variant of :class:`~reconstructors.calib.config.CalibConfig` (``WILDBENCH_BENCH_CALIB_VARIANTS``: ``;``-separated,
each ``default`` or ``key=value,key=value``), it prints the answer's mapper, its focal (and its error against
the sequence's camera, when the sequence has one), the frames registered, the CPU seconds per stage and a
digest of the database's matches and verified pairs.  ``WILDBENCH_BENCH_CALIB_REPEAT`` (default 1) runs each
variant that many times, to see whether it repeats.  The people masks are the classical ones, as in a
``mask=classical`` run.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import sqlite3
import time
from pathlib import Path

import pytest

DEFAULT_SEQUENCES = ";".join(f"synth:{p}?frames=300&size=512x288&seed=0" for p in ("rotation", "forward", "crowd"))
DEFAULT_VARIANTS = "default;n_init=35;cross_check=false"


def _variant(text: str) -> dict:
    """``key=value,...`` (or ``default``) as CalibConfig keyword arguments of the right types."""
    from reconstructors.calib.config import CalibConfig

    if text.strip() == "default":
        return {}
    types = {f.name: type(getattr(CalibConfig(), f.name)) for f in dataclasses.fields(CalibConfig)}
    out = {}
    for item in text.split(","):
        key, value = (part.strip() for part in item.split("=", 1))
        out[key] = value.lower() in ("1", "true", "on") if types[key] is bool else types[key](value)
    return out


def _matches_digest(database: Path) -> str:
    """A short digest of the database's ``matches`` and ``two_view_geometries`` tables."""
    with sqlite3.connect(database) as con:
        rows = [con.execute(f"SELECT * FROM {table} ORDER BY pair_id").fetchall()
                for table in ("matches", "two_view_geometries")]
    return hashlib.sha1(repr(rows).encode()).hexdigest()[:12]


@pytest.mark.benchmark(group="calib")
def test_bench_calibration_settings(benchmark, tmp_path):
    from reconstructors.calib import CalibConfig, initialise_intrinsics
    from reconstructors.priors.masks import ClassicalMasks
    from wildbench.core.sequence import Sequence
    from wildbench.data.datasets import resolve_sequence

    specs = os.environ.get("WILDBENCH_BENCH_CALIB_SEQUENCES", DEFAULT_SEQUENCES).split(";")
    variants = os.environ.get("WILDBENCH_BENCH_CALIB_VARIANTS", DEFAULT_VARIANTS).split(";")
    repeat = int(os.environ.get("WILDBENCH_BENCH_CALIB_REPEAT", "1"))

    def sweep() -> list[dict]:
        rows = []
        for spec in specs:
            seq = Sequence.load(resolve_sequence(spec.strip()))
            for k, variant in [(k, v) for k, v in enumerate(variants) for _ in range(repeat)]:
                start, wall = time.process_time(), time.perf_counter()
                result = initialise_intrinsics(seq, tmp_path / f"{seq.name}-{k}", CalibConfig(**_variant(variant)),
                                               mask_provider=ClassicalMasks(seq))
                database = tmp_path / f"{seq.name}-{k}" / "calib" / "database.db"
                truth = seq.intrinsics.focal if seq.intrinsics is not None else None
                rows.append({"sequence": seq.name, "variant": variant, "path": result.path,
                             "focal_px": result.intrinsics.focal,
                             "focal_error_pct": 100 * (result.intrinsics.focal / truth - 1) if truth else None,
                             "registered": f"{result.n_registered}/{len(result.frames)}",
                             "cpu_s": time.process_time() - start, "wall_s": time.perf_counter() - wall,
                             "stages": {s.name: (round(s.wall_s, 1), round(s.cpu_s, 1)) for s in result.stages},
                             "matches": _matches_digest(database) if database.is_file() else None})
        return rows

    rows = benchmark.pedantic(sweep, rounds=1, iterations=1)
    for r in rows:
        error = f" ({r['focal_error_pct']:+.2f} %)" if r["focal_error_pct"] is not None else ""
        print(f"\n{r['sequence']} [{r['variant']}]: {r['path']}, focal {r['focal_px']!r} px{error}, registered "
              f"{r['registered']}, {r['wall_s']:.1f} s wall, {r['cpu_s']:.1f} CPU s, stages (wall s, CPU s) "
              f"{r['stages']}, matches {r['matches']}")
    benchmark.extra_info["rows"] = rows
