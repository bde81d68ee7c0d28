"""A small radiance field that fits on a CPU: a dense voxel grid in contracted space.

The field is a ``(1 + 3)``-channel grid (density logit, RGB logits) over
the cube ``[-2, 2]^3`` of nerfstudio's L-infinity scene contraction, read
with trilinear interpolation (``grid_sample``).  Space is first normalised
(axes along the principal directions of the camera centres, one isotropic
scale) so that every camera centre of the segment lies in the unit cube; what
lies beyond (the rest of an unbounded outdoor scene) is squeezed into the
shell ``1 < |x|_inf < 2``.  Samples along a ray follow nerfacto's
piecewise spacing (half linear up to distance 1, half linear in disparity
up to ``far``), and pixels are composited by standard volume rendering.
Training is plain Adam on the grid with a coarse-to-fine schedule (the grid
is upsampled once, DVGO/Plenoxels style) and an optional total-variation term (off by default).

Everything is vectorised torch: rays are processed in batches, never pixel
by pixel.  Randomness comes from one ``torch.Generator``, so a fit is
deterministic for a given seed and thread count.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch
import torch.nn.functional as F


@dataclass(kw_only=True)
class FieldSettings:
    """The knobs of one fit (a subset of :class:`metrics.psnr.PsnrConfig`)."""

    grid_size: int = 96
    samples_per_ray: int = 48
    iterations: int = 1500
    rays_per_batch: int = 1024
    lr: float = 0.1
    lr_final: float = 0.01
    coarse_fraction: float = 0.3
    tv_weight: float = 1e-4
    near: float = 0.05
    far: float = 1000.0
    density_bias: float = -4.0
    chunk_rays: int = 8192


@dataclass(kw_only=True)
class Normalisation:
    """World to normalised coordinates: ``x_n = scale * rotation @ (x - center)``."""

    center: np.ndarray
    scale: float
    rotation: np.ndarray  # (3, 3), rows are the principal axes of the camera centres

    @classmethod
    def from_centers(cls, centers: np.ndarray) -> "Normalisation":
        """Fit the unit cube around camera centres, axes along their principal directions.

        Aligning the grid with the trajectory makes the proxy (nearly) independent of the
        reconstruction's gauge; the scale is isotropic, and degenerate extents get scale 1.
        """
        centers = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
        mean = centers.mean(axis=0)
        rotation = np.eye(3)
        if len(centers) >= 2 and np.all(np.isfinite(centers)):
            _, _, vt = np.linalg.svd(centers - mean, full_matrices=True)
            rotation = vt * np.where(vt.sum(axis=1, keepdims=True) < 0, -1.0, 1.0)  # a fixed sign per axis
        local = (centers - mean) @ rotation.T
        lo, hi = local.min(axis=0), local.max(axis=0)
        half = float(np.max(hi - lo)) / 2.0
        finite = np.isfinite(half) and half > 1e-9
        center = mean + ((lo + hi) / 2.0) @ rotation
        return cls(center=center, scale=1.0 / (1.1 * half) if finite else 1.0, rotation=rotation)


def make_rays(R_w2c: np.ndarray, t_w2c: np.ndarray, K: np.ndarray, width: int, height: int,
              norm: Normalisation) -> tuple[torch.Tensor, torch.Tensor]:
    """Ray origins and unit directions (N*H*W, 3) in normalised space for N OpenCV cameras.

    ``K`` is (N, 3, 3) (or (3, 3), shared), already scaled to ``width`` x ``height``.
    """
    R = np.asarray(R_w2c, dtype=np.float64).reshape(-1, 3, 3)
    t = np.asarray(t_w2c, dtype=np.float64).reshape(-1, 3)
    K = np.broadcast_to(np.asarray(K, dtype=np.float64), (len(R), 3, 3))
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=1)  # (P, 3)
    cam = np.einsum("nij,pj->npi", np.linalg.inv(K), pix)  # (N, P, 3)
    R_c2w = np.transpose(R, (0, 2, 1))
    dirs = np.einsum("nij,npj->npi", norm.rotation @ R_c2w, cam)
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    origins = (-np.einsum("nij,nj->ni", R_c2w, t) - norm.center) @ norm.rotation.T * norm.scale  # (N, 3)
    origins = np.broadcast_to(origins[:, None, :], dirs.shape)
    return (torch.from_numpy(np.ascontiguousarray(origins.reshape(-1, 3), dtype=np.float32)),
            torch.from_numpy(np.ascontiguousarray(dirs.reshape(-1, 3), dtype=np.float32)))


def contract(x: torch.Tensor) -> torch.Tensor:
    """nerfstudio's L-infinity scene contraction: the unit cube stays, infinity maps to ``|x|_inf = 2``."""
    n = x.abs().amax(dim=-1, keepdim=True).clamp_min(1e-9)
    return torch.where(n <= 1.0, x, (2.0 - 1.0 / n) * (x / n))


def _spacing(x: torch.Tensor) -> torch.Tensor:
    return torch.where(x < 1.0, x / 2.0, 1.0 - 1.0 / (2.0 * x))


def _spacing_inv(s: torch.Tensor) -> torch.Tensor:
    return torch.where(s < 0.5, 2.0 * s, 1.0 / (2.0 * (1.0 - s).clamp_min(1e-9)))


def sample_edges(n_rays: int, settings: FieldSettings, generator: torch.Generator | None) -> torch.Tensor:
    """Bin edges (n_rays, S + 1) along each ray; stratified when ``generator`` is given, else bin midpoints."""
    S = settings.samples_per_ray
    base = torch.linspace(0.0, 1.0, S + 1)
    if generator is not None:
        jitter = (torch.rand(n_rays, S + 1, generator=generator) - 0.5) / S
        jitter[:, 0] = 0.0
        jitter[:, -1] = 0.0
        s = base[None, :] + jitter
    else:
        s = base[None, :].expand(n_rays, S + 1)
    lo = _spacing(torch.tensor(settings.near))
    hi = _spacing(torch.tensor(settings.far))
    return _spacing_inv(lo + s * (hi - lo))


class VoxelField(torch.nn.Module):
    """Density + RGB on a dense grid over the contracted cube ``[-2, 2]^3``."""

    def __init__(self, grid_size: int, density_bias: float):
        super().__init__()
        self.grid = torch.nn.Parameter(torch.zeros(1, 4, grid_size, grid_size, grid_size))
        self.background = torch.nn.Parameter(torch.zeros(3))
        self.density_bias = density_bias

    def query(self, points: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Density (...,) and RGB (..., 3) at normalised world points (..., 3)."""
        shape = points.shape[:-1]
        coords = (contract(points) / 2.0).reshape(1, -1, 1, 1, 3)
        feats = F.grid_sample(self.grid, coords, mode="bilinear", padding_mode="border", align_corners=True)
        feats = feats.reshape(4, -1).T.reshape(*shape, 4)
        return F.softplus(feats[..., 0] + self.density_bias), torch.sigmoid(feats[..., 1:])

    def render(self, origins: torch.Tensor, dirs: torch.Tensor, edges: torch.Tensor) -> torch.Tensor:
        """Composited RGB (N, 3) of rays with bin ``edges`` (N, S + 1)."""
        mids = 0.5 * (edges[:, 1:] + edges[:, :-1])
        delta = edges[:, 1:] - edges[:, :-1]
        points = origins[:, None, :] + dirs[:, None, :] * mids[..., None]
        sigma, rgb = self.query(points)
        tau = sigma * delta
        transmittance = torch.exp(-(torch.cumsum(tau, dim=1) - tau))
        weights = transmittance * (1.0 - torch.exp(-tau))
        colour = (weights[..., None] * rgb).sum(dim=1)
        return colour + (1.0 - weights.sum(dim=1, keepdim=True)) * torch.sigmoid(self.background)

    def upsample(self, grid_size: int) -> None:
        """Resample the grid to ``grid_size`` (trilinear), keeping what was learnt."""
        with torch.no_grad():
            fine = F.interpolate(self.grid.data, size=(grid_size,) * 3, mode="trilinear", align_corners=True)
        self.grid = torch.nn.Parameter(fine.contiguous())

    def tv_loss(self) -> torch.Tensor:
        """Mean squared difference between neighbouring voxels (all channels)."""
        g = self.grid
        return ((g[:, :, 1:] - g[:, :, :-1]).pow(2).mean() + (g[:, :, :, 1:] - g[:, :, :, :-1]).pow(2).mean()
                + (g[..., 1:] - g[..., :-1]).pow(2).mean())


def fit_field(origins: torch.Tensor, dirs: torch.Tensor, colours: torch.Tensor, settings: FieldSettings,
              generator: torch.Generator, progress: Callable[[int, int], None] | None = None) -> VoxelField:
    """Fit a :class:`VoxelField` to training rays (origins, dirs, target RGB in [0, 1])."""
    coarse_size = max(8, settings.grid_size // 2) if settings.coarse_fraction > 0 else settings.grid_size
    field = VoxelField(coarse_size, settings.density_bias)
    switch = int(settings.iterations * settings.coarse_fraction) if coarse_size != settings.grid_size else -1

    def optimiser() -> torch.optim.Adam:
        return torch.optim.Adam(field.parameters(), lr=settings.lr, betas=(0.9, 0.99), eps=1e-15)

    opt = optimiser()
    n = len(origins)
    decay = (settings.lr_final / settings.lr) ** (1.0 / max(settings.iterations, 1))
    for it in range(settings.iterations):
        if it == switch:
            field.upsample(settings.grid_size)
            opt = optimiser()
        lr = settings.lr * decay ** it
        for group in opt.param_groups:
            group["lr"] = lr
        idx = torch.randint(0, n, (settings.rays_per_batch,), generator=generator)
        edges = sample_edges(len(idx), settings, generator)
        pred = field.render(origins[idx], dirs[idx], edges)
        loss = F.mse_loss(pred, colours[idx])
        if settings.tv_weight > 0:
            loss = loss + settings.tv_weight * field.tv_loss()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if progress is not None and (it + 1) % 100 == 0:
            progress(it + 1, settings.iterations)
    return field


@torch.no_grad()
def render_rays(field: VoxelField, origins: torch.Tensor, dirs: torch.Tensor, settings: FieldSettings) -> torch.Tensor:
    """Render rays (N, 3) deterministically (bin midpoints), in chunks."""
    out = []
    for start in range(0, len(origins), settings.chunk_rays):
        o, d = origins[start:start + settings.chunk_rays], dirs[start:start + settings.chunk_rays]
        out.append(field.render(o, d, sample_edges(len(o), settings, None)))
    return torch.cat(out).clamp(0.0, 1.0) if out else torch.zeros(0, 3)
