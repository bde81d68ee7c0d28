"""PatchGraph: the one structure the frontend and the backend share.

Frames are numbered by their input frame index; every frame the VO accepts
is added once (DPVO adds every frame as a keyframe and later removes
redundant ones).  Per frame it holds a world-to-camera pose, up to
``n_patches`` patches (a centre in pixels, one inverse depth, the ``p x p``
pixel grid of paper Sec. III-B around the centre, and an appearance
snippet for the correspondence weight) and, while the frame is inside the
window, its grey image.  Edges link a source patch to a target frame and
carry the frontend's correspondence (target pixel, weight) and the frame
counter at which they were created.

Windows (all counted in keyframes, as DPVO's buffer indices are):

* ``patch_lifetime`` (DPVO ``PATCH_LIFETIME``): patches of the last N keyframes
  get edges into a new frame;
* ``removal_window`` (DPVO ``REMOVAL_WINDOW``): edges whose source patch lives
  in an older keyframe are retired;
* ``optimization_window`` (DPVO ``OPTIMIZATION_WINDOW``): only the last N
  keyframes' poses are free in BA; older poses that edges still touch are fixed.

A removed keyframe keeps its pose relative to the previous keyframe
(``ref``, ``rel_R``, ``rel_t``), so every accepted frame gets a pose at the end;
later stages (loop closure) change poses and depths through
:meth:`PatchGraph.apply_similarity`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from reconstructors.wildslam.lie import relative


def _grow(array: np.ndarray, size: int) -> np.ndarray:
    """``array`` with at least ``size`` rows (capacity doubles)."""
    if len(array) >= size:
        return array
    out = np.zeros((max(size, 2 * len(array)),) + array.shape[1:], dtype=array.dtype)
    out[:len(array)] = array
    return out


@dataclass(kw_only=True)
class Edges:
    """A set of edges (a view or a request): source patch id and target frame."""

    patch: np.ndarray  # (E,) global patch id = frame * n_patches + k
    frame: np.ndarray  # (E,) target frame

    def __len__(self) -> int:
        return len(self.patch)


class PatchGraph:
    """Poses, patches, edges and windows of the patch VO."""

    def __init__(self, *, n_frames: int, n_patches: int, patch_size: int, appearance_size: int,
                 K: np.ndarray, width: int, height: int):
        self.n_patches = n_patches
        self.patch_size = patch_size
        self.K = np.asarray(K, dtype=np.float64)
        self.width, self.height = width, height
        F, N = n_frames, n_patches
        # per input frame
        self.R = np.tile(np.eye(3), (F, 1, 1))
        self.t = np.zeros((F, 3))
        self.added = np.zeros(F, dtype=bool)  # ever added to the graph
        self.is_keyframe = np.zeros(F, dtype=bool)
        self.ref = np.full(F, -1, dtype=np.int64)  # removed/dropped frames: pose = rel * pose(ref)
        self.rel_R = np.tile(np.eye(3), (F, 1, 1))
        self.rel_t = np.zeros((F, 3))
        # frames dropped before initialisation: interpolated between ref and the next kept frame
        self.interp_next = np.full(F, -1, dtype=np.int64)
        #: rotation-dominant frames whose centre is the previous keyframe's (a turn in place: the scale is
        #: not observed between them and that keyframe)
        self.centre_held = np.zeros(F, dtype=bool)
        self._pending_dropped: list[int] = []
        # per patch (global id = frame * N + k)
        self.centre = np.zeros((F * N, 2))
        self.inv_depth = np.ones(F * N)
        self.patch_valid = np.zeros(F * N, dtype=bool)
        self.appearance_size = appearance_size
        self.appearances: dict[int, np.ndarray] = {}  # (N, a, a) float32 snippets of frames inside the window
        # edges (active only; retired edges are dropped)
        self.e_patch = np.zeros(0, dtype=np.int64)
        self.e_frame = np.zeros(0, dtype=np.int64)
        self.e_target = np.zeros((0, 2))
        self.e_weight = np.zeros(0)
        self.e_created = np.zeros(0, dtype=np.int64)
        self.keyframes: list[int] = []  # in order
        self.images: dict[int, np.ndarray] = {}  # grey uint8 images of frames inside the window
        self.masks: dict[int, np.ndarray] = {}  # keep-masks (bool) of frames inside the window, when given
        self.counter = 0  # frames offered so far
        #: whether poses and depths are estimates (after initialisation) that can predict correspondences
        self.poses_valid = False

    # -- frames and patches --------------------------------------------------
    def add_frame(self, f: int, R: np.ndarray, t: np.ndarray, image: np.ndarray, centres: np.ndarray,
                  inv_depth: np.ndarray | float, appearance: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Add frame ``f`` as the newest keyframe with its patches."""
        self.R[f], self.t[f] = R, t
        self.added[f] = self.is_keyframe[f] = True
        self.interp_next[self._pending_dropped] = f
        self._pending_dropped = []
        self.keyframes.append(f)
        self.images[f] = image
        if mask is not None:
            self.masks[f] = mask
        n = len(centres)
        ids = f * self.n_patches + np.arange(n)
        self.centre[ids] = centres
        self.inv_depth[ids] = inv_depth
        snippets = np.zeros((self.n_patches, self.appearance_size, self.appearance_size), np.float32)
        snippets[:n] = appearance
        self.appearances[f] = snippets
        self.patch_valid[ids] = True

    def add_dropped(self, f: int, ref: int) -> None:
        """Frame ``f`` is not tracked (too little motion before initialisation): its pose is interpolated
        between keyframe ``ref`` and the next frame added (``ref``'s pose when none follows)."""
        self.ref[f] = ref
        self.rel_R[f], self.rel_t[f] = np.eye(3), np.zeros(3)
        self.added[f] = True
        self._pending_dropped.append(f)

    def forget(self, f: int) -> None:
        """Take frame ``f`` out again (tracking was lost while adding it): no pose, patches or edges."""
        if f in self.keyframes:
            self.keyframes.remove(f)
        self.added[f] = self.is_keyframe[f] = False
        self.patch_valid[f * self.n_patches:(f + 1) * self.n_patches] = False
        self.keep_edges((self.host(self.e_patch) != f) & (self.e_frame != f))
        for store in (self.images, self.appearances, self.masks):
            store.pop(f, None)

    def patch_ids(self, frames: np.ndarray | list[int]) -> np.ndarray:
        """Valid patch ids of ``frames``."""
        frames = np.asarray(frames, dtype=np.int64)
        ids = (frames[:, None] * self.n_patches + np.arange(self.n_patches)[None]).ravel()
        return ids[self.patch_valid[ids]]

    def host(self, patch: np.ndarray) -> np.ndarray:
        return np.asarray(patch) // self.n_patches

    def bearing(self, patch: np.ndarray) -> np.ndarray:
        """Normalised rays [x, y, 1] of patch centres."""
        c = self.centre[patch]
        fx, fy, cx, cy = self.K[0, 0], self.K[1, 1], self.K[0, 2], self.K[1, 2]
        return np.stack([(c[:, 0] - cx) / fx, (c[:, 1] - cy) / fy, np.ones(len(c))], axis=1)

    def patch_grid(self, patch: np.ndarray) -> np.ndarray:
        """Pixel coordinates (P, p, p, 2) of each patch's p x p grid (all share the patch's inverse depth)."""
        r = (self.patch_size - 1) / 2.0
        o = np.arange(self.patch_size) - r
        gx, gy = np.meshgrid(o, o)
        return self.centre[patch][:, None, None, :] + np.stack([gx, gy], axis=-1)[None]

    def appearance(self, patch: np.ndarray) -> np.ndarray:
        """Appearance snippets (P, a, a) of patches whose host is inside the window."""
        patch = np.asarray(patch)
        out = np.zeros((len(patch), self.appearance_size, self.appearance_size), np.float32)
        h = self.host(patch)
        for f in np.unique(h):  # a loop over frames, not over patches
            sel = h == f
            out[sel] = self.appearances[int(f)][patch[sel] - f * self.n_patches]
        return out

    # -- geometry ------------------------------------------------------------
    def depth_lookup(self, f: int):
        """``lookup(pixels (N, 2)) -> z-depths (N,)`` of frame ``f`` from its patches: linear interpolation of
        the patch depths between patch centres, NaN outside their convex hull (and everywhere with fewer than
        three patches)."""
        from scipy.interpolate import LinearNDInterpolator

        ids = self.patch_ids([f])
        interp = LinearNDInterpolator(self.centre[ids], 1.0 / self.inv_depth[ids]) if len(ids) >= 3 else None

        def lookup(pixels: np.ndarray) -> np.ndarray:
            if interp is None:
                return np.full(len(pixels), np.nan)
            return np.asarray(interp(pixels), dtype=np.float64).reshape(-1)

        return lookup

    def reproject(self, patch: np.ndarray, frame: np.ndarray, R: np.ndarray | None = None,
                  t: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Pixel positions of patch centres in ``frame`` (poses from the graph unless ``R``/``t`` of the
        targets are given); second output: point in front of the camera."""
        patch, frame = np.asarray(patch), np.asarray(frame)
        h = self.host(patch)
        Rj = self.R[frame] if R is None else R
        tj = self.t[frame] if t is None else t
        R_jh, t_jh = relative(Rj, tj, self.R[h], self.t[h])
        P = np.einsum("nij,nj->ni", R_jh, self.bearing(patch)) + t_jh * self.inv_depth[patch][:, None]
        front = P[:, 2] > 1e-9
        Z = np.where(front, P[:, 2], 1.0)
        uv = np.stack([self.K[0, 0] * P[:, 0] / Z + self.K[0, 2], self.K[1, 1] * P[:, 1] / Z + self.K[1, 2]], axis=1)
        return uv, front

    def rotation_parallax(self, patch: np.ndarray) -> np.ndarray:
        """Per patch: the largest distance in pixels, over its live edges, between an observation and where the
        patch would be at infinite depth (its host bearing turned by the relative rotation alone); 0 for a
        patch without edges.  Small = the observations are explained by rotation: they say nothing of depth."""
        patch = np.asarray(patch)
        slot = np.full(len(self.inv_depth), -1)
        slot[patch] = np.arange(len(patch))
        live = (self.e_weight > 0) & (slot[self.e_patch] >= 0)
        ep, ef = self.e_patch[live], self.e_frame[live]
        h = self.host(ep)
        ray = np.einsum("nij,njk,nk->ni", self.R[ef], np.transpose(self.R[h], (0, 2, 1)), self.bearing(ep))
        front = ray[:, 2] > 1e-9
        z = np.where(front, ray[:, 2], 1.0)
        uv = np.stack([self.K[0, 0] * ray[:, 0] / z + self.K[0, 2], self.K[1, 1] * ray[:, 1] / z + self.K[1, 2]], axis=1)
        dist = np.where(front, np.linalg.norm(uv - self.e_target[live], axis=1), np.inf)
        out = np.zeros(len(patch))
        np.maximum.at(out, slot[ep], dist)
        return out

    def flow_magnitude(self, i: int, j: int) -> float:
        """Mean reprojection displacement of frame ``i``'s patches into frame ``j`` (DPVO ``motionmag``)."""
        ids = self.patch_ids([i])
        if len(ids) == 0:
            return 0.0
        uv, front = self.reproject(ids, np.full(len(ids), j))
        if not front.any():
            return 0.0
        return float(np.mean(np.linalg.norm(uv[front] - self.centre[ids][front], axis=1)))

    # -- edges ---------------------------------------------------------------
    def add_edges(self, edges: Edges, target: np.ndarray, weight: np.ndarray) -> None:
        self.e_patch = np.concatenate([self.e_patch, edges.patch])
        self.e_frame = np.concatenate([self.e_frame, edges.frame])
        self.e_target = np.concatenate([self.e_target, target])
        self.e_weight = np.concatenate([self.e_weight, weight])
        self.e_created = np.concatenate([self.e_created, np.full(len(edges), self.counter, dtype=np.int64)])

    def keep_edges(self, keep: np.ndarray) -> None:
        self.e_patch, self.e_frame = self.e_patch[keep], self.e_frame[keep]
        self.e_target, self.e_weight, self.e_created = self.e_target[keep], self.e_weight[keep], self.e_created[keep]

    def observations(self, patch: np.ndarray, toward: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each (patch, frame ``toward``) the patch's known position nearest to ``toward`` on the host's
        side: the latest measured edge target in a frame between host and ``toward`` (exclusive), else the
        host centre.  Returns (frame, pixel); used to chain tracking through short gaps."""
        patch, toward = np.asarray(patch, dtype=np.int64), np.asarray(toward, dtype=np.int64)
        host = self.host(patch)
        frame, pos = host.copy(), self.centre[patch].copy()
        if len(self.e_patch) == 0 or len(patch) == 0:
            return frame, pos
        big = np.int64(len(self.added) + 1)
        key = self.e_patch * big + self.e_frame
        order = np.argsort(key)
        skey = key[order]
        q = patch * big + toward
        forward = toward > host
        k = np.where(forward, np.searchsorted(skey, q, side="left") - 1, np.searchsorted(skey, q, side="right"))
        ok = (k >= 0) & (k < len(skey))
        e = order[np.clip(k, 0, len(skey) - 1)]
        ef = self.e_frame[e]
        between = np.where(forward, (ef > host) & (ef < toward), (ef < host) & (ef > toward))
        ok &= (self.e_patch[e] == patch) & between & (self.e_weight[e] > 0)
        frame[ok], pos[ok] = ef[ok], self.e_target[e[ok]]
        return frame, pos

    # -- windows -------------------------------------------------------------
    def window(self, n: int) -> list[int]:
        """The last ``n`` keyframes."""
        return self.keyframes[-n:] if n > 0 else []

    def retire_edges(self, removal_window: int) -> None:
        """Drop edges whose source patch lives outside the last ``removal_window`` keyframes, and free the
        images of frames that no edge or live patch needs any more."""
        live = np.zeros(len(self.added), dtype=bool)
        live[self.window(removal_window)] = True
        self.keep_edges(live[self.host(self.e_patch)] & live[self.e_frame])
        for f in [f for f in self.images if not live[f]]:
            del self.images[f]
        for store in (self.appearances, self.masks):
            for f in [f for f in store if not live[f]]:
                del store[f]

    def remove_keyframe(self, k: int) -> None:
        """Remove keyframe ``k`` (DPVO keyframe culling): its edges and patches go, and its pose is kept
        relative to the previous keyframe."""
        pos = self.keyframes.index(k)
        prev = self.keyframes[pos - 1]
        self.ref[k] = prev
        self.rel_R[k], self.rel_t[k] = relative(self.R[k], self.t[k], self.R[prev], self.t[prev])
        self.is_keyframe[k] = False
        self.keyframes.pop(pos)
        self.patch_valid[self.patch_ids([k])] = False
        self.keep_edges((self.host(self.e_patch) != k) & (self.e_frame != k))
        self.images.pop(k, None)
        self.appearances.pop(k, None)
        self.masks.pop(k, None)

    # -- results -------------------------------------------------------------
    def all_poses(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Poses of every added frame (keyframes directly, others through their relative poses or, for
        frames dropped before initialisation, interpolated by frame index): returns (frames, R, t)."""
        from reconstructors.wildslam.lie import interpolate

        frames = np.flatnonzero(self.added)
        R, t = self.R.copy(), self.t.copy()
        # culled keyframes first: their reference is an earlier keyframe, so one pass in frame order resolves
        # every chain; then frames dropped before initialisation (never a reference themselves)
        others = frames[~self.is_keyframe[frames]]
        for f in others[self.interp_next[others] < 0]:
            r = self.ref[f]
            R[f] = self.rel_R[f] @ R[r]
            t[f] = self.rel_R[f] @ t[r] + self.rel_t[f]
        for f in others[self.interp_next[others] >= 0]:
            r, nxt = self.ref[f], self.interp_next[f]
            R[f], t[f] = interpolate(R[r], t[r], R[nxt], t[nxt], (f - r) / (nxt - r))
        return frames, R[frames], t[frames]

    def apply_similarity(self, frames: np.ndarray, R: np.ndarray, t: np.ndarray, scale: np.ndarray) -> None:
        """Set new poses for keyframes ``frames`` whose local map was scaled by ``scale`` (Sim(3) pose-graph
        output): poses are replaced and each frame's patch inverse depths divided by its scale."""
        frames = np.asarray(frames)
        self.R[frames], self.t[frames] = R, t
        ids = (frames[:, None] * self.n_patches + np.arange(self.n_patches)[None])
        self.inv_depth[ids] = self.inv_depth[ids] / np.asarray(scale, dtype=np.float64)[:, None]
