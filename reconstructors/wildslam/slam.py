"""The ``wildslam`` reconstructor: the paper's pipeline around the patch VO (:mod:`reconstructors.wildslam.vo`).

Intrinsics (known, or self-calibrated by a short global SfM run), priors (masks, depth), the working size;
then a forward pass of the VO over the video with loop closure and relocalisation
(:mod:`~reconstructors.wildslam.sweep`), backward passes into the gaps (:mod:`~reconstructors.wildslam.bridge`),
model merges by place recognition (:mod:`~reconstructors.wildslam.merge`), the COLMAP models and the
post-refinement (:mod:`reconstructors.refine`).  Every frame in no model gets a reason
(``details["unregistered_frames"]``); tracking losses that ended a model are in ``details["breaks"]``.
"""


import dataclasses
import time
from functools import partial
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np

from reconstructors.base import ReconstructionFailed, ReconstructionOutput, Reconstructor
from reconstructors.calib import CalibResult, SfmStart, parse_intrinsics, resolve_intrinsics
from reconstructors.loop.verify import upsampling
from reconstructors.priors.masks import MaskCache
from reconstructors.priors.settings import resolve_priors
from reconstructors.refine import refine_reconstruction
from reconstructors.refine.features import ReusedFeatures
from reconstructors.wildslam.blas import single_threaded_blas
from reconstructors.wildslam.config import WildSlamConfig
from reconstructors.wildslam.frontend import make_estimator
from reconstructors.wildslam.bridge import BridgeOptions, Track, bridge
from reconstructors.wildslam.loops import LoopCloser
from reconstructors.wildslam.merge import MergeOptions, merge_tracks
from reconstructors.wildslam.opencv_threads import opencv_threads
from reconstructors.wildslam.reader import Prefetcher
from wildbench.core.timing import Stopwatch
from reconstructors.wildslam.relocalize import RelocalizeOptions, Relocalizer
from reconstructors.wildslam.sweep import FrameInput, FrameOutcome, PassModel, PassResult, track_frames
from reconstructors.wildslam.working import working_frame
from wildbench.core.colmap_model import build_reconstruction, image_name
from wildbench.core.errors import ConfigError, InputError
from wildbench.core.progress import Progress
from wildbench.core.sequence import Sequence
from reconstructors.wildslam.vo import PatchVO, VOStats

#: A mask provider: frame index -> boolean keep-mask (True = usable) or None.
MaskProvider = Callable[[int], "np.ndarray | None"]

def sequence_mask_provider(sequence: Sequence) -> MaskProvider | None:
    """Keep-masks from the sequence's ``masks/`` folder, or None when it has none."""
    if not sequence.has("masks"):
        return None
    return sequence.read_mask


class WildSlamReconstructor(Reconstructor):
    """DPVO-style patch visual odometry with a sliding-window Schur-complement BA (part 1 of wildslam)."""

    name = "wildslam"
    Config = WildSlamConfig

    def __init__(self, config: WildSlamConfig | None = None, mask_provider: MaskProvider | None = None):
        super().__init__(config)
        self.mask_provider = mask_provider

    def reconstruct(self, sequence: Sequence, workdir: Path, seed: int, progress: Progress) -> ReconstructionOutput:
        with single_threaded_blas():
            return self._reconstruct(sequence, Path(workdir), seed, progress)

    def _calibrate(self, sequence: Sequence, workdir: Path, seed: int, progress: Progress,
                   mask_provider: Any) -> CalibResult:
        """The camera (config ``calib``, rule in :class:`WildSlamConfig`): known intrinsics skip the init."""
        cfg: WildSlamConfig = self.config  # type: ignore[assignment]
        mode = cfg.calib
        given = None
        if cfg.intrinsics:
            try:
                given = parse_intrinsics(cfg.intrinsics, sequence.width, sequence.height)
            except ConfigError as exc:
                raise ReconstructionFailed(str(exc)) from exc
        if given is not None:
            pass  # given intrinsics win over every calib mode (path "given")
        elif mode == "auto":
            mode = "sequence" if sequence.intrinsics is not None else "auto"
        elif mode == "images":
            mode = "auto"  # resolve_intrinsics' "auto" always self-calibrates
        elif sequence.intrinsics is None:
            raise ReconstructionFailed(f"calib=sequence but {sequence.root / 'sequence.json'} has no intrinsics; "
                                       "use calib=auto or calib=images")
        try:
            return resolve_intrinsics(sequence, workdir / "calib", mode=mode, given=given, config=cfg.calib_options,
                                      seed=seed, progress=progress, mask_provider=mask_provider)
        except ConfigError as exc:
            raise ReconstructionFailed(f"intrinsics: {exc}") from exc

    def _reconstruct(self, sequence: Sequence, workdir: Path, seed: int, progress: Progress) -> ReconstructionOutput:
        cfg: WildSlamConfig = self.config  # type: ignore[assignment]
        # process CPU is cheap to read and exact in line; with a reader thread each thread counts its own
        timer = Stopwatch(time.process_time if cfg.threads < 2 else time.thread_time)
        reader_timer = timer if cfg.threads < 2 else Stopwatch(time.thread_time)
        n = len(sequence)
        if n < cfg.init_frames:
            raise ReconstructionFailed(f"the sequence has {n} frames, fewer than init_frames={cfg.init_frames} "
                                       "that initialisation needs")
        with timer.stage("priors"):
            try:
                priors = resolve_priors(sequence, cfg, seed=seed)
            except (ConfigError, InputError) as exc:
                raise ReconstructionFailed(f"priors: {exc}") from exc
        # masks: an explicit provider (constructor) wins; else the resolved prior (``mask=``), where
        # ``mask=off`` means no mask at all and ``use_masks=false`` ignores every mask
        masks: MaskProvider | None = None
        prior_masks = False
        if self.mask_provider is not None:
            masks = self.mask_provider
        elif cfg.use_masks and priors.mask.name != "off":
            # computed once per frame: the self-calibration's frames, the backward passes and the refinement
            # read the same masks again
            masks, prior_masks = MaskCache(priors.mask.keep_mask_or_none, workdir / "mask_cache"), True
        calib = self._calibrate(sequence, workdir, seed, progress, masks if prior_masks else None)
        for st in calib.stages:
            timer.add(f"calib/{st.name}", st.wall_s, st.cpu_s)
        intr = calib.intrinsics
        if intr.model not in ("PINHOLE", "SIMPLE_PINHOLE"):
            raise ReconstructionFailed(f"wildslam handles pinhole cameras only, not {intr.model}")
        cv2.setRNGSeed(seed)
        working = working_frame(cfg.working_size, sequence.width, sequence.height)
        K = working.camera(intr.K())
        depth_source = priors.depth
        if cfg.init == "depth" and depth_source is None:
            raise ReconstructionFailed("init=depth needs a depth prior, but the run has none (depth=off, or a real "
                                       "sequence without depth/): use init=auto or set depth=")
        if cfg.init == "sfm" and calib.start is None:
            raise ReconstructionFailed(f"init=sfm needs the self-calibration's model, but the camera came from "
                                       f"{calib.path} ({calib.reason}): use calib=images, or init=auto")
        frames_without_depth: set[int] = set()

        def read(f: int) -> FrameInput:
            with reader_timer.stage("read"):
                image = sequence.read_image(f, gray=True)
                mask = masks(f) if masks is not None else None
            if mask is None and prior_masks:  # all-masked frame (the provider warned)
                return FrameInput(image=None, mask=None, depth=None, skip="mask keeps no pixel")
            depth = None
            if depth_source is not None:
                with reader_timer.stage("depth_prior"):
                    depth = depth_source.depth_or_none(f, intr)
                if depth is None:
                    frames_without_depth.add(f)
            return FrameInput(image=working.image(image), mask=working.mask(mask), depth=working.depth(depth))

        start = calib.start

        def new_vo(order: np.ndarray, loops: bool, known: SfmStart | None = start) -> PatchVO:
            """A VO over the frames ``order``; ``known`` poses (the self-calibration's model, or the model a
            backward pass starts in) are its ``sfm`` start."""
            v = PatchVO(cfg, K, working.work_width, working.work_height, len(order),
                        make_estimator(cfg.estimator, cfg), timer)
            if known is not None:
                position = {int(f): i for i, f in enumerate(order)}
                v.start.sfm_poses = {position[int(f)]: (R, t) for f, R, t in zip(known.frames, known.R, known.t)
                               if int(f) in position}
                v.start.sfm_depth = known.median_depth
            if depth_source is not None:
                v.enable_depth_prior()
            if loops and cfg.loop == "on":
                v.loops = LoopCloser(cfg, v.graph, v.map_moved, seed)
            return v

        def offered(v: PatchVO, i: int, fi: FrameInput) -> None:
            if v.loops is not None:
                with timer.stage("loop"):
                    v.loops.after_step(i, fi.image, fi.depth)

        options = RelocalizeOptions(keyframes=cfg.relocalize_keyframes, min_inliers=cfg.relocalize_min_inliers,
                                    min_inlier_ratio=cfg.relocalize_min_inlier_ratio, max_error_px=cfg.outlier_px,
                                    verify=cfg.loop_verify)
        relocalizer = partial(Relocalizer, options) if cfg.relocalize == "on" else None

        prefetcher = Prefetcher(read, timer) if cfg.threads >= 2 else None
        frame_input = prefetcher if prefetcher is not None else read
        passes = dict(prefetch=prefetcher.prefetch if prefetcher is not None else None, ahead=cfg.read_ahead,
                      relocalize=relocalizer, relocalize_frames=cfg.relocalize_frames)
        # the passes' OpenCV loops on cfg.opencv_threads threads (reconstructors.wildslam.opencv_threads)
        with opencv_threads(cfg.opencv_threads):
            try:
                t0 = time.perf_counter()
                forward = track_frames(np.arange(n), frame_input, lambda: new_vo(np.arange(n), loops=True), progress,
                                       offered=offered, **passes)
                vo_fps = round(n / max(time.perf_counter() - t0, 1e-9), 2)
                tracks = [Track.of(m) for m in forward.models]
                merges: list[dict] = []
                backward_passes: list[dict] = []
                outcomes = dict(forward.outcomes)
                if cfg.backward == "on" and tracks:
                    def run_backward(order: np.ndarray, known: SfmStart | None) -> PassResult:
                        with timer.stage("backward"):
                            return track_frames(order, frame_input,
                                                lambda: new_vo(order, loops=False, known=known or start),
                                                progress, stage="wildslam/backward", **passes)

                    tracks, merges, backward_passes = bridge(tracks, run_backward,
                                                             BridgeOptions(overlap=cfg.backward_overlap))
            finally:
                if prefetcher is not None:
                    prefetcher.close()
                    for st in reader_timer.stages:
                        timer.add(st.name, st.wall_s, st.cpu_s)
        merge_attempts: list[dict] = []
        if cfg.merge == "on" and len(tracks) > 1:
            with timer.stage("merge"):
                tracks, place_merges, merge_attempts = merge_tracks(tracks, MergeOptions(
                    candidates=cfg.merge_candidates, min_agreeing=cfg.merge_min_agreeing, pgo=cfg.merge_pgo == "on",
                    odometry_weight=cfg.loop_odometry_weight, loop_scale_weight=cfg.loop_scale_weight, seed=seed))
            merges.extend(place_merges)
        registered_now = {int(f) for tr in tracks for f in tr.frames}
        outcomes = {f: o for f, o in outcomes.items() if f not in registered_now}
        if not tracks:
            raise ReconstructionFailed(self._why_not(forward.attempts, forward.last_error), stages=timer.stages)
        with timer.stage("output"):
            reconstructions = [build_reconstruction(intr, [image_name(sequence, int(i)) for i in tr.frames], tr.R, tr.t,
                                                    image_ids=[int(i) + 1 for i in tr.frames]) for tr in tracks]
            sizes = [len(tr.frames) for tr in tracks]
        forward_parts = [[m for m, _ in tr.parts if any(m is fm for fm in forward.models)] for tr in tracks]
        vos = [m.vo for parts in forward_parts for m in parts]
        refine_records: list[dict] = []
        # known intrinsics are held by default (refine_focal=auto): refining them only adds the SLAM's errors
        refine_focal = cfg.refine_focal == "on" or (cfg.refine_focal == "auto"
                                                    and calib.path not in ("given", "sequence"))
        # the refinement extracts its features with the run's own masks (none with mask=off), never with a
        # sequence's ground-truth masks/ behind a classical mask's back
        refine_masks = masks is not None
        loop_pairs = [(a["query"], a["match"]) for v in vos if v.loops is not None for a in v.loops.accepted]

        def reused_features(track: Track) -> ReusedFeatures:
            """The loop closers' keyframe features, in the input frames' pixels, for the refinement."""
            by_frame = {f: dataclasses.replace(x, points=working.input_points(x.points))
                        for f, x in track.loop_features().items()}
            work = (working.work_height, working.work_width)
            side = max(work) * upsampling(work, cfg.loop_verify) * (2 if cfg.loop_first_octave == -1 else 1)
            return ReusedFeatures(by_frame=by_frame, side=side)

        if cfg.refine != "off":
            for k, rec in enumerate(reconstructions):
                try:
                    res = refine_reconstruction(sequence, rec, workdir / "refine" / str(k), loop_pairs=loop_pairs,
                                                config=dataclasses.replace(
                                                    cfg.refine_options, mode=cfg.refine, refine_focal=refine_focal,
                                                    use_masks=refine_masks),
                                                seed=seed, progress=progress, keep_mask=masks,
                                                scene_depth=tracks[k].frame_depths(),
                                                keyframes=tracks[k].keyframes(),
                                                reused=reused_features(tracks[k]))
                except ReconstructionFailed as exc:
                    res, spent = None, exc.stages  # what a failed refinement cost is still the run's
                    refine_records.append({"model": k, "refined": False, "reason": f"kept unrefined: {exc}"})
                else:
                    spent = res.stages
                for st in spent:
                    timer.add(f"refine/{st.name}", st.wall_s, st.cpu_s)
                if res is None:
                    continue
                reconstructions[k] = res.reconstruction
                sizes[k] = int(res.registered_after)
                refine_records.append({"model": k, "refined": True, **res.to_dict()})
                for lost in res.lost:
                    outcomes[int(lost.frame_index)] = FrameOutcome(
                        kind="refine_lost", reason=f"lost in the post-refinement ({lost.stage}): {lost.reason}")
        registered = int(sum(sizes))

        def per_track(values: Callable[[PatchVO], int]) -> list[int]:
            return [int(sum(values(m.vo) for m, _ in tr.parts)) for tr in tracks]

        details = {
            "models": len(tracks), "frames_per_model": sizes, "registered": registered, "frames": n,
            "breaks": forward.breaks, "keyframes": per_track(lambda v: len(v.graph.keyframes)),
            "keyframes_culled": per_track(lambda v: v.stats.keyframes_culled),
            "pnp_jumps_refused": per_track(lambda v: v.stats.pnp_jumps_refused),
            "frames_rotation_dominant": per_track(lambda v: v.stats.frames_rotation_dominant),
            "ground_gauges": per_track(lambda v: v.stats.ground_gauges),
            "init": [self._init_record(tr, parts) for tr, parts in zip(tracks, forward_parts)],
            "frames_dropped_before_init": [int(sum(m.vo.stats.frames_dropped_before_init for m in parts))
                                           for parts in forward_parts],
            "fps": vo_fps, "estimator": cfg.estimator, "working_size": working.to_dict(),
            "priors": priors.record, "calib": calib.to_dict(),
            "skipped_frames": [{"frame": f, "reason": o.reason} for f, o in sorted(forward.outcomes.items())
                               if o.kind == "unusable"],
            "backward": {"enabled": cfg.backward == "on", "overlap": cfg.backward_overlap,
                         "passes": backward_passes},
            "relocalize": {"enabled": cfg.relocalize == "on", "frames": cfg.relocalize_frames,
                           "relocalized": forward.relocalizations},
            "merges": merges, "merge": {"enabled": cfg.merge == "on", "attempts": merge_attempts},
            "depth_prior": {
                "used": depth_source is not None, "weight": cfg.depth_weight if depth_source is not None else 0.0,
                "residual": "mu * (P[d] - v) / v on inverse depth, v = 1 / (alpha_i * D_ik)",
                "frames_aligned": per_track(lambda v: len(v.depth_state.alpha)),
                "patches_with_prior": per_track(lambda v: int(v.depth_state.has.sum())),
                "frames_without_depth": sorted(frames_without_depth)},
            "loops": {"enabled": cfg.loop == "on",
                      "accepted": sum(len(v.loops.accepted) for v in vos if v.loops is not None),
                      "rejected": sum(len(v.loops.rejected) for v in vos if v.loops is not None),
                      "models": [v.loops.summary() for v in vos if v.loops is not None]},
            "refine": {"mode": cfg.refine, "refine_focal": refine_focal, "masks": refine_masks,
                       "models": refine_records,
                       "lost_frames": sorted(f["frame_index"] for r in refine_records for f in r.get("lost", []))},
            "unregistered_frames": [o.to_dict(f) for f, o in sorted(outcomes.items())],
        }
        if registered < n:
            details["unregistered_reason"] = forward.last_error or "frames before a model could initialise"
        return ReconstructionOutput(reconstructions=reconstructions, stages=timer.stages, details=details)

    @staticmethod
    def _init_record(track: Track, forward_parts: list[PassModel]) -> dict:
        """How a model started (``details.init``): method, start frame, and how the frames before it came in."""
        first = forward_parts[0].vo if forward_parts else None
        earlier = sorted(f for f in track.backward_frames if f < track.start)
        parallax = first.start.two_view_parallax_deg if first is not None else None
        return {"method": first.start.method if first is not None else "", "note": first.stats.init_error if first else "",
                "two_view_parallax_deg": None if parallax is None else round(parallax, 3),
                "start_frame": int(track.start), "first_frame": int(track.frames[0]),
                "earlier_frames": {"registered": len(earlier),
                                   "by": "backward tracking from the start" if earlier else "none before the start"},
                "forward_models_merged": len(forward_parts)}

    def _why_not(self, attempts: list[VOStats], last_error: str) -> str:
        """The reason no model could start, from the statistics of every attempt."""
        cfg: WildSlamConfig = self.config  # type: ignore[assignment]
        max_patches = max((a.max_patches for a in attempts), default=0)
        if max_patches < cfg.min_patches:
            return (f"no frame has enough texture to track ({max_patches} patches at most, min_patches="
                    f"{cfg.min_patches}): black or flat images")
        kept = max((a.frames_offered - a.frames_dropped_before_init for a in attempts), default=0)
        if kept < cfg.init_frames:
            flow = max((a.max_probe_flow for a in attempts), default=0.0)
            return (f"the camera did not move enough to initialise: at most {kept} of init_frames="
                    f"{cfg.init_frames} frames had median flow above init_motion_px={cfg.init_motion_px} "
                    f"(largest {flow:.2f} px); static camera?")
        errors = [a.init_error for a in attempts if a.init_error]
        return f"initialisation failed: {errors[-1] if errors else last_error}"
