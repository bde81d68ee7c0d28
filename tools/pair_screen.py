"""How the self-calibration's pair screen (``calib.matching=screened``) chooses, on one sequence.

Builds the self-calibration's database of the sequence in OUT (its frame selection, classical masks and SIFT),
matches every pair once (``pycolmap.match_exhaustive``) and prints how well the screen's counts predict each
pair's verified inliers.  Then, for each pair set named (``exhaustive`` or ``partnersK``: the screen's pairs with
``screen_partners=K``), it matches a fresh copy on those pairs and runs each mapper on it alone, printing the
matching's CPU seconds (the screen included) and each mapper's focal, registered frames and, when the sequence has ground truth, the
median camera-centre error after a similarity (as % of the ground truth's extent).

    .venv/bin/python tools/pair_screen.py SEQUENCE_FOLDER OUT [exhaustive,partners10,partners14]

A second call with the same OUT reuses the databases.
"""

from __future__ import annotations

import dataclasses
import shutil
import sys
from pathlib import Path

import cv2  # noqa: F401  - before pycolmap: the other order crashes cv2's PNG writer
import numpy as np

from reconstructors.calib import CalibConfig
from reconstructors.calib import init as calib_init
from reconstructors.calib.select import select_init_frames
from reconstructors.colmap.pairs import read_largest_features, screen_matches
from reconstructors.priors.classical_masks import ClassicalMasks
from wildbench.core.alignment import umeyama
from wildbench.core.sequence import Sequence
from wildbench.core.timing import Stopwatch


def inlier_matrix(database: Path, ids: list[int]) -> np.ndarray:
    """Verified inliers of every pair (symmetric, indices into ``ids``)."""
    import pycolmap

    index = {image_id: k for k, image_id in enumerate(ids)}
    out = np.zeros((len(ids), len(ids)))
    with pycolmap.Database.open(database) as db:
        for pair_id, geometry in zip(*db.read_two_view_geometries()):
            a, b = (index[i] for i in pycolmap.pair_id_to_image_pair(pair_id))
            out[a, b] = out[b, a] = len(geometry.inlier_matches)
    return out


def camera_error(model, sequence: Sequence, frame_of: dict[str, int]) -> float:
    """Median camera-centre error of ``model`` after a similarity, as a share of the ground truth's extent."""
    truth = sequence.groundtruth()
    if truth is None:
        return float("nan")
    centres = dict(zip((int(f) for f in truth.frame_indices), truth.centers))
    est, ref = [], []
    for image in model.images.values():
        frame = frame_of.get(image.name)
        if frame in centres and image.has_pose:
            est.append(image.projection_center())
            ref.append(centres[frame])
    if len(est) < 3:
        return float("nan")
    est, ref = np.asarray(est), np.asarray(ref)
    error = np.linalg.norm(umeyama(est, ref, with_scale=True).apply_points(est) - ref, axis=1)
    return float(np.median(error) / max(np.ptp(ref, axis=0).max(), 1e-12))


def main(argv: list[str]) -> None:
    if len(argv) < 2:
        sys.exit(__doc__)
    import pycolmap

    sequence, work = Sequence.load(argv[0]), Path(argv[1])
    variants = (argv[2] if len(argv) > 2 else "exhaustive,partners10,partners14").split(",")
    work.mkdir(parents=True, exist_ok=True)
    base = CalibConfig(matching="exhaustive")
    frames, _ = select_init_frames(sequence, base)
    extracted, exhaustive = work / "extracted.db", work / "exhaustive.db"
    if not exhaustive.is_file():
        database, _, names = calib_init._extract_features(sequence, frames, work, base, ClassicalMasks(sequence))
        shutil.copyfile(database, extracted)
        calib_init._match_frames(database, names, work, base, 0)
        shutil.copyfile(database, exhaustive)
    with pycolmap.Database.open(extracted) as db:
        images = sorted(db.read_all_images(), key=lambda image: image.name)
    ids, names = [image.image_id for image in images], [image.name for image in images]
    frame_of = dict(zip(names, sorted(frames)))
    counts = screen_matches(read_largest_features(extracted, ids, base.screen_features))
    inliers = inlier_matrix(exhaustive, ids)
    upper = np.triu_indices(len(ids), 1)
    screen, truth = counts[upper], inliers[upper]
    verified, kept = truth >= 15, screen >= base.screen_min_matches
    print(f"{sequence.name}: {len(ids)} frames, {len(truth)} pairs, {verified.sum()} verified (>= 15 inliers); "
          f"correlation screen/inliers {np.corrcoef(screen, truth)[0, 1]:.2f}; "
          f"{kept.sum()} with >= {base.screen_min_matches} screen matches, keeping {np.sum(kept & verified)} "
          f"of the verified", flush=True)
    for variant in variants:
        out = work / variant
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir()
        database = out / "database.db"
        if variant == "exhaustive":
            shutil.copyfile(exhaustive, database)
            n_pairs, cost = len(truth), "as above"
        else:
            config = dataclasses.replace(base, matching="screened", screen_partners=int(variant[len("partners"):]))
            shutil.copyfile(extracted, database)
            watch = Stopwatch()
            with watch.stage("match"):
                n_pairs = calib_init._match_frames(database, names, out, config, 0)["pairs"]
            cost = f"{watch.stages[0].cpu_s:.1f} CPU s"
        answers = []
        for mapper in ("glomap", "incremental"):
            copy = out / f"{mapper}.db"
            shutil.copyfile(database, copy)
            models = calib_init._run_mapper(mapper, copy, sequence.root / "images", out / mapper, base, 0)
            if not models:
                answers.append(f"{mapper}: no model")
                continue
            model = max(models.values(), key=lambda m: m.num_reg_images())
            focal = float(next(iter(model.cameras.values())).params[0])
            answers.append(f"{mapper}: f {focal:.1f} px, {model.num_reg_images()} frames, "
                           f"camera error {100 * camera_error(model, sequence, frame_of):.2f} %")
        print(f"  {variant}: {n_pairs} pairs, matching {cost}; " + "; ".join(answers), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
