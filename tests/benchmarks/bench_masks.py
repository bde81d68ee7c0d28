"""Cost and recall of the classical people masks (OpenCV HOG) against its settings.

Run with ``.venv/bin/python -m pytest tests/benchmarks/bench_masks.py --benchmark-enable -s -n 0``: renders
the synthetic crowd (cached), and prints, per HOG setting (smallest person, window stride, pyramid step) and
per ``detect_every``, the CPU time per frame and the share of ground-truth pedestrian pixels (and of the
other pixels) inside a detection box.
"""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from reconstructors.priors.masks import boxes_to_keep, detect_people

def pedestrian_truth(seq, frames) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The RGB images of ``frames`` and their ground-truth pedestrian pixels (bool)."""
    labels = {v: int(k) for k, v in json.loads((seq.root / "sequence.json").read_text())["extra"]["labels"].items()}
    return ([seq.read_image(i) for i in frames], [seq.read_semantics(i) == labels["pedestrian"] for i in frames])


DETECT_EVERY = (1, 2, 3, 4)


@pytest.mark.benchmark(group="masks")
def test_bench_detect_every_cost_and_recall(benchmark, synth_loaded):
    """``mask=classical`` over 60 consecutive crowd frames for each ``detect_every``: CPU per frame, the share of
    ground-truth pedestrian pixels masked, and the share of other pixels masked by the people boxes."""
    from reconstructors.priors.masks import ClassicalMasks

    seq = synth_loaded("crowd", 100, (512, 288))
    frames = range(20, 80)
    images, people = (dict(zip(frames, x)) for x in pedestrian_truth(seq, frames))

    def sweep() -> dict[int, tuple[float, float, float]]:
        out = {}
        for every in DETECT_EVERY:
            provider = ClassicalMasks(seq, sky=False, detect_every=every)
            start, found, spill = time.process_time(), [], []
            for i in frames:
                masked = ~provider.keep_mask(i, images[i])
                if people[i].sum() > 200:
                    found.append((masked & people[i]).sum() / people[i].sum())
                spill.append((masked & ~people[i]).sum() / (~people[i]).sum())
            out[every] = ((time.process_time() - start) / len(frames), float(np.mean(found)), float(np.mean(spill)))
        return out

    table = benchmark.pedantic(sweep, rounds=1, iterations=1)
    base = table[1][0]
    for every, (cpu, recall, spill) in table.items():
        print(f"\ndetect_every={every}: {1000 * cpu:.0f} CPU ms per frame ({base / cpu:.2f}x), pedestrian pixels "
              f"masked {recall:.3f}, other pixels masked {spill:.3f}")
    benchmark.extra_info.update({str(k): v for k, v in table.items()})


#: (smallest person in pixels, window stride, pyramid step): the default first
HOG_SETTINGS = ((64, 8, 1.05), (96, 8, 1.05), (64, 16, 1.05), (80, 8, 1.05), (64, 8, 1.1), (64, 8, 1.15),
                (64, 8, 1.2))


@pytest.mark.benchmark(group="masks")
def test_bench_hog_settings_cost_and_recall(benchmark, synth_loaded):
    """HOG people boxes on 40 frames of the synthetic crowd (300 frames 512x288) per (smallest person, window
    stride, pyramid step): CPU per frame, the share of ground-truth pedestrian pixels inside a box and the
    share of all other pixels inside one."""
    import cv2

    seq = synth_loaded("crowd", 300, (512, 288))
    images, people = pedestrian_truth(seq, range(0, len(seq), max(1, len(seq) // 40)))
    hog = cv2.HOGDescriptor()
    hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())

    def sweep() -> dict[tuple, tuple[float, float, float]]:
        out = {}
        for height, stride, step in HOG_SETTINGS:
            start, found, spill = time.process_time(), [], []
            for image, person in zip(images, people):
                boxes, _ = detect_people(image, hog=hog, min_height=height, win_stride=stride, scale_step=step)
                masked = ~boxes_to_keep(boxes, *image.shape[:2])
                if person.sum() > 200:
                    found.append((masked & person).sum() / person.sum())
                spill.append((masked & ~person).sum() / (~person).sum())
            out[(height, stride, step)] = ((time.process_time() - start) / len(images), float(np.mean(found)),
                                           float(np.mean(spill)))
        return out

    table = benchmark.pedantic(sweep, rounds=1, iterations=1)
    for (height, stride, step), (cpu, recall, spill) in table.items():
        print(f"\nHOG from {height} px, stride {stride}, step {step}: {1000 * cpu:.0f} CPU ms per frame, pedestrian "
              f"pixels masked {recall:.3f}, other pixels masked {spill:.3f}")
    benchmark.extra_info.update({str(k): v for k, v in table.items()})


@pytest.mark.benchmark(group="masks")
def test_bench_sky_cost_and_recall(benchmark, synth_loaded):
    """The colour sky segmenter on 40 frames of the synthetic forward walk (300 frames 512x288): CPU per frame,
    the share of ground-truth sky pixels it masks and the share of all other pixels it masks."""
    from reconstructors.priors.masks import segment_sky

    seq = synth_loaded("forward", 300, (512, 288))
    frames = range(0, len(seq), max(1, len(seq) // 40))
    sky_label = next(int(k) for k, v in json.loads((seq.root / "sequence.json").read_text())["extra"]["labels"].items()
                     if v == "sky")
    images = [seq.read_image(i) for i in frames]
    truth = [seq.read_semantics(i) == sky_label for i in frames]

    def sweep() -> tuple[float, float, float]:
        start, found, spill = time.process_time(), [], []
        masks = [segment_sky(image) for image in images]
        cpu = (time.process_time() - start) / len(images)
        for masked, sky in zip(masks, truth):
            if sky.sum() > 200:
                found.append((masked & sky).sum() / sky.sum())
            spill.append((masked & ~sky).sum() / (~sky).sum())
        return cpu, float(np.mean(found)) if found else float("nan"), float(np.mean(spill))

    cpu, recall, spill = benchmark.pedantic(sweep, rounds=1, iterations=1)
    print(f"\nsky: {1000 * cpu:.1f} CPU ms per frame, sky pixels masked {recall:.3f}, other pixels masked {spill:.4f}")
    benchmark.extra_info.update({"cpu_s_per_frame": cpu, "sky_masked": recall, "other_masked": spill})
