"""What each of the self-calibration's mappers costs on one sequence, alone.

Builds the database the default self-calibration builds (its frame selection, classical masks, SIFT and
matching) in OUT, then runs each named mapper (glomap, incremental) alone on a fresh copy of it, printing its
wall and CPU seconds, registered frames, points and camera.  ``KEY=VALUE`` arguments set the self-calibration's
options (``CalibConfig`` fields, e.g. ``glomap_tracks_per_view=0``); ``-v`` lets COLMAP log its stages and
timings.

    .venv/bin/python tools/mapper_cost.py SEQUENCE_FOLDER OUT glomap,incremental [KEY=VALUE ...] [-v]

A second call with the same OUT reuses the database (built with the options of the first).
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from reconstructors.calib import CalibConfig
from reconstructors.calib import init as calib_init
from reconstructors.calib.select import select_init_frames
from reconstructors.priors.classical_masks import ClassicalMasks
from wildbench.core.config import from_overrides, parse_set_options
from wildbench.core.errors import ConfigError
from wildbench.core.sequence import Sequence
from wildbench.core.timing import Stopwatch


def main(argv: list[str]) -> None:
    if len(argv) < 3:
        sys.exit(__doc__)
    import pycolmap

    sequence, work, mappers = Sequence.load(argv[0]), Path(argv[1]), argv[2].split(",")
    work.mkdir(parents=True, exist_ok=True)
    try:
        config = from_overrides(CalibConfig, parse_set_options([arg for arg in argv[3:] if arg != "-v"]),
                                what="the self-calibration")
    except ConfigError as exc:
        sys.exit(str(exc))
    built = work / "built.db"
    if not built.is_file():
        frames, _ = select_init_frames(sequence, config)
        database, _ = calib_init._build_database(sequence, frames, work, config, 0, ClassicalMasks(sequence))
        shutil.copyfile(database, built)
        print(f"database of {len(frames)} frames: {built}", flush=True)
    if "-v" in argv[3:]:
        pycolmap.logging.minloglevel = 0
        pycolmap.logging.verbose_level = 2
        pycolmap.logging.alsologtostderr = True
    database = work / "database.db"
    for mapper in mappers:
        shutil.copyfile(built, database)
        watch = Stopwatch()
        with watch.stage(mapper):
            models = calib_init._run_mapper(mapper, database, sequence.root / "images", work / f"out_{mapper}",
                                            config, 0)
        wall, cpu = watch.stages[0].wall_s, watch.stages[0].cpu_s
        if not models:
            print(f"{mapper}: no model, {wall:.1f} s wall, {cpu:.1f} CPU s", flush=True)
            continue
        model = max(models.values(), key=lambda m: m.num_reg_images())
        cameras = {c: [round(float(p), 2) for p in camera.params] for c, camera in model.cameras.items()}
        print(f"{mapper}: {wall:.1f} s wall, {cpu:.1f} CPU s; {model.num_reg_images()} frames, "
              f"{model.num_points3D()} points, cameras {cameras}", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
