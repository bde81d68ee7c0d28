"""Novel-view-synthesis PSNR, as a CPU proxy for the paper's Nerfacto evaluation.

``psnr_for_run(run_dir, sequence, config) -> PsnrResult`` is the entry point
for the metrics command, the compare runner and reports; every number it
returns is labelled a proxy (:data:`PROXY_LABEL`).  See
:mod:`metrics.psnr.proxy` for the protocol and :mod:`metrics.psnr.field`
for the radiance field.
"""

from metrics.psnr.image_metrics import psnr, ssim
from wildbench.core.psnr_protocol import FramePoses, Unregistered, fill_unregistered, holdout_mask, run_frame_poses, segment_bounds
from metrics.psnr.proxy import (PROXY_LABEL, PSNR_FILE, PsnrConfig, PsnrResult, SegmentResult, psnr_for_poses,
                               psnr_for_run, read_psnr, write_psnr)

__all__ = ["PROXY_LABEL", "PSNR_FILE", "FramePoses", "PsnrConfig", "PsnrResult", "SegmentResult", "Unregistered", "fill_unregistered",
           "holdout_mask", "psnr", "psnr_for_poses", "psnr_for_run", "run_frame_poses", "read_psnr", "segment_bounds", "ssim",
           "write_psnr"]
