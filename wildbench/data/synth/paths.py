"""Camera paths for the synthetic world, composed from segments, and the presets.

A :class:`PathBuilder` integrates segments (walks with head bob, arcs, turns
in place, look-around pans, fly-overs) into densely sampled camera states.
Positions are world metres with z up; ``heading`` is the direction of motion,
``yaw``/``pitch``/``roll`` the viewing direction (radians).  Each sample also
carries world-generation attributes (street clearance, crowd density,
textureless walls, building height cap) that :mod:`wildbench.data.synth.world`
reads to build the scene around the path.

Presets (see :data:`PRESETS`) repeat their challenge unit until the path
lasts ``frames / fps`` seconds and is at least :data:`MIN_LENGTH` metres, so
the length scales with the number of frames.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from wildbench.core.geometry import look_at_w2c

MIN_LENGTH = 20.0  # metres
DT = 0.05  # seconds between dense samples
EYE_HEIGHT = 1.6
WALK_SPEED = 1.4
TURN_RATE = np.deg2rad(45.0)  # rad/s, in-place turns
#: A segment whose view starts elsewhere than the last one ended (a new look-around phase, pitch) eases from
#: the old view at most this fast, so no preset has a cut (a jump of the view between two frames).
BLEND_RATE = np.deg2rad(30.0)  # rad/s
ATTRS = ("clearance", "crowd", "textureless", "max_height", "far", "lookalike")
DEFAULT_ATTRS = {"clearance": 8.0, "crowd": 0.0, "textureless": 0.0, "max_height": np.inf, "far": 0.0,
                 "lookalike": 0.0}


@dataclass(kw_only=True)
class CameraPath:
    """Dense samples of a camera path (arrays of length N)."""

    t: np.ndarray
    pos: np.ndarray  # (N, 3) without head bob
    heading: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    walking: np.ndarray  # bool: head bob applies
    dist: np.ndarray  # cumulative horizontal distance
    attrs: dict[str, np.ndarray]

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0

    @property
    def length(self) -> float:
        return float(self.dist[-1]) if len(self.dist) else 0.0


class PathBuilder:
    """Appends segments to a path, starting at the origin heading +x."""

    def __init__(self, start: tuple[float, float, float] = (0.0, 0.0, EYE_HEIGHT), heading: float = 0.0):
        self.x, self.y, self.z = start
        self.heading = heading
        self.time = 0.0
        self.dist = 0.0
        self._chunks: list[dict[str, np.ndarray]] = []
        self._view: tuple[float, float] | None = None  # (yaw, pitch) at the end of the last segment
        self.start()

    @property
    def duration(self) -> float:
        return self.time

    @property
    def length(self) -> float:
        return self.dist

    def _blend_view(self, dt: float, yaw: np.ndarray, pitch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ease the segment's view from where the last one ended (at most :data:`BLEND_RATE`)."""
        yaw, pitch = np.asarray(yaw, dtype=np.float64), np.asarray(pitch, dtype=np.float64)
        if self._view is None:
            return yaw, pitch
        d_yaw = (self._view[0] - yaw[0] + np.pi) % (2 * np.pi) - np.pi
        d_pitch = self._view[1] - pitch[0]
        span = max(abs(d_yaw), abs(d_pitch)) / BLEND_RATE * 1.5  # smoothstep peaks at 1.5x the mean rate
        if span < 1e-9:
            return yaw, pitch
        u = np.clip(dt * np.arange(1, len(yaw) + 1) / span, 0.0, 1.0)
        w = 1.0 - (3 * u ** 2 - 2 * u ** 3)
        return yaw + d_yaw * w, pitch + d_pitch * w

    def _append(self, n: int, dt: float, x, y, z, heading, yaw, pitch, walking: bool, dist, attrs) -> None:
        yaw, pitch = self._blend_view(dt, yaw, pitch)
        chunk = {"t": self.time + dt * np.arange(1, n + 1), "x": x, "y": y, "z": z, "heading": heading,
                 "yaw": yaw, "pitch": pitch, "walking": np.full(n, walking), "dist": dist}
        for key in ATTRS:
            chunk[key] = np.full(n, float(attrs.get(key, DEFAULT_ATTRS[key])))
        self._chunks.append(chunk)
        self.time += dt * n
        self.x, self.y, self.z = float(x[-1]), float(y[-1]), float(z[-1])
        self.heading, self.dist = float(heading[-1]), float(dist[-1])
        self._view = (float(yaw[-1]), float(pitch[-1]))

    def walk(self, length: float, *, speed: float = WALK_SPEED, curve: float = 0.0,
             look: Callable[[np.ndarray], np.ndarray] | None = None, pitch: float = -0.06,
             height_to: float | None = None, walking: bool = True, **attrs: float) -> "PathBuilder":
        """Move ``length`` m at ``speed`` while the heading turns by ``curve`` rad (an arc when nonzero).

        ``look(u)`` gives the view's yaw offset from the heading for u in [0, 1].
        """
        n = max(1, int(round(length / speed / DT)))
        u = np.arange(1, n + 1) / n
        h0, h = self.heading, self.heading + curve * u
        s = length * u
        if abs(curve) > 1e-9:
            r = length / curve
            x = self.x + r * (np.sin(h) - np.sin(h0))
            y = self.y - r * (np.cos(h) - np.cos(h0))
        else:
            x = self.x + s * np.cos(h0)
            y = self.y + s * np.sin(h0)
        z0 = self.z
        z = z0 + ((height_to if height_to is not None else z0) - z0) * (3 * u ** 2 - 2 * u ** 3)
        yaw = h + (look(u) if look is not None else 0.0)
        self._append(n, length / speed / n, x, y, z, h, yaw, np.full(n, pitch), walking, self.dist + s, attrs)
        return self

    def turn(self, angle: float, *, rate: float = TURN_RATE, pitch: float = -0.06, **attrs: float) -> "PathBuilder":
        """Turn in place by ``angle`` rad (pure rotation, smooth start and stop)."""
        n = max(2, int(round(abs(angle) / rate * 1.5 / DT)))  # smoothstep peaks at 1.5x the mean rate
        u = np.arange(1, n + 1) / n
        h = self.heading + angle * (3 * u ** 2 - 2 * u ** 3)
        const = lambda v: np.full(n, v)  # noqa: E731
        self._append(n, DT, const(self.x), const(self.y), const(self.z), h, h, const(pitch), False,
                     const(self.dist), attrs)
        return self

    def build(self) -> CameraPath:
        c = {k: np.concatenate([ch[k] for ch in self._chunks]) for k in self._chunks[0]}
        first = {k: v[:1] for k, v in c.items()}  # the start state at t = 0
        first["t"] = np.zeros(1)
        first["x"], first["y"], first["z"] = np.array([self._x0]), np.array([self._y0]), np.array([self._z0])
        c = {k: np.concatenate([first[k], c[k]]) for k in c}
        return CameraPath(t=c["t"], pos=np.stack([c["x"], c["y"], c["z"]], 1), heading=c["heading"],
                          yaw=c["yaw"], pitch=c["pitch"], walking=c["walking"].astype(bool), dist=c["dist"],
                          attrs={k: c[k] for k in ATTRS})

    def start(self) -> "PathBuilder":
        """Remember the current state as the path's first sample (done on construction; call before any segment)."""
        self._x0, self._y0, self._z0 = self.x, self.y, self.z
        return self


def _bump(centre: float, width: float, amplitude: float) -> Callable[[np.ndarray], np.ndarray]:
    """Yaw offset that eases out to ``amplitude`` around u = centre and back."""
    return lambda u: amplitude * np.exp(-0.5 * ((u - centre) / width) ** 4)


def _sway(amplitude: float, cycles: float, phase: float = 0.0) -> Callable[[np.ndarray], np.ndarray]:
    return lambda u: amplitude * np.sin(2 * np.pi * cycles * u + phase)


# -- preset units: each adds one repetition of its challenge -------------------------------------------
Unit = Callable[[PathBuilder, np.random.Generator, int, float], None]


def _forward(b: PathBuilder, rng: np.random.Generator, i: int, target: float) -> None:
    b.walk(15.0, curve=rng.uniform(-0.25, 0.25), look=_sway(np.deg2rad(4), 1, rng.uniform(0, 6)))


def _rotation(b: PathBuilder, rng: np.random.Generator, i: int, target: float) -> None:
    b.walk(7.0, look=_sway(np.deg2rad(3), 0.5))
    sign = 1.0 if i % 2 == 0 else -1.0
    b.turn(sign * np.deg2rad(rng.uniform(90.0, 180.0)))


def _crowd(b: PathBuilder, rng: np.random.Generator, i: int, target: float) -> None:
    b.walk(12.0, speed=1.1, curve=rng.uniform(-0.15, 0.15), look=_sway(np.deg2rad(12), 1, rng.uniform(0, 6)),
           crowd=1.0)


def _textureless(b: PathBuilder, rng: np.random.Generator, i: int, target: float) -> None:
    # walls 4.5 m away, mostly textureless; the view turns to face them, left then right
    b.walk(6.0, look=_bump(0.5, 0.25, np.deg2rad(rng.uniform(65, 85))), clearance=4.5, textureless=1.0)
    b.walk(6.0, look=_bump(0.5, 0.25, -np.deg2rad(rng.uniform(65, 85))), clearance=4.5, textureless=1.0)


def _far(b: PathBuilder, rng: np.random.Generator, i: int, target: float) -> None:
    # an open plaza: buildings >= 45 m away; the camera looks sideways and pans slowly while the walk curves
    # gently left and right, so the view sweeps across the plaza (the pan is 0 at both ends: no cut)
    pan = _sway(np.deg2rad(30), 1.5)
    b.walk(12.0, speed=0.8, curve=(0.5 if i % 2 == 0 else -0.5), look=lambda u: np.pi / 2 + pan(u),
           clearance=45.0, far=1.0)


def _loop_lap(b: PathBuilder, perimeter: float, **attrs: float) -> None:
    """One lap of a rounded rectangle, turning left; it ends exactly where and how it started."""
    radius = min(4.0, 0.1 * perimeter)
    straight = max(perimeter - 2 * np.pi * radius, 4.0) / 2
    a, c = 0.6 * straight, 0.4 * straight
    arc = np.pi * radius / 2
    for side in (a, c, a, c):
        b.walk(side, look=_sway(np.deg2rad(4), 0.5), **attrs)
        b.walk(arc, curve=np.pi / 2, **attrs)


def _loop(b: PathBuilder, rng: np.random.Generator, i: int, target: float) -> None:
    # the same loop every lap (at least two laps, each >= MIN_LENGTH): every lap closes the loop again
    laps = max(2, int(round(target / 60.0)))
    _loop_lap(b, max(MIN_LENGTH, target / laps))


def _lookalike(b: PathBuilder, rng: np.random.Generator, i: int, target: float) -> None:
    # a straight street whose buildings all wear the same two facade designs: places look alike but none is
    # ever revisited (the loop-closure false-positive test)
    b.walk(15.0, look=_sway(np.deg2rad(4), 1, rng.uniform(0, 6)), lookalike=1.0)


DRONE_ALTITUDE = 30.0


def _drone(b: PathBuilder, rng: np.random.Generator, i: int, target: float) -> None:
    attrs = {"clearance": 0.0, "max_height": DRONE_ALTITUDE - 10.0}
    sweep = _sway(np.deg2rad(25), 1, rng.uniform(0, 6))
    b.walk(40.0, speed=4.0, pitch=-0.9, look=sweep, walking=False, **attrs)
    b.walk(np.pi * 12.0, speed=4.0, curve=np.pi * (1 if i % 2 == 0 else -1), pitch=-0.9, walking=False, **attrs)


def _tour(b: PathBuilder, rng: np.random.Generator, i: int, target: float) -> None:
    """Shorter versions of every challenge, in turn; one round lasts about 100 s (1000 frames at 10 fps)."""
    kind = i % 7
    if kind == 0:  # open plaza first, then walk well away: its 45 m clearance would clear any street nearby
        pan = _sway(np.deg2rad(30), 1.0)
        b.walk(10.0, speed=0.8, curve=0.5, look=lambda u: np.pi / 2 + pan(u), clearance=45.0, far=1.0)
        b.walk(30.0, curve=rng.uniform(-0.2, 0.2))
    elif kind == 1:
        b.walk(10.0, curve=rng.uniform(-0.2, 0.2), look=_sway(np.deg2rad(4), 1))
    elif kind == 2:
        _rotation(b, rng, i, target)
    elif kind == 3:
        b.walk(10.0, speed=1.1, look=_sway(np.deg2rad(12), 1), crowd=1.0)
    elif kind == 4:
        _textureless(b, rng, i, target)
    elif kind == 5:
        _loop_lap(b, 25.0)
    else:  # a drone hop over the street: climb, fly, come down
        b.walk(15.0, speed=3.0, pitch=-0.5, height_to=15.0, walking=False)
        b.walk(20.0, speed=4.0, pitch=-0.7, walking=False, look=_sway(np.deg2rad(20), 1))
        b.walk(15.0, speed=3.0, pitch=-0.3, height_to=EYE_HEIGHT, walking=False)


@dataclass(frozen=True)
class Preset:
    unit: Unit
    description: str
    start_height: float = EYE_HEIGHT


PRESETS: dict[str, Preset] = {
    "forward": Preset(_forward, "pure forward walk along streets, with head bob"),
    "rotation": Preset(_rotation, "walk interrupted by in-place turns of 90-180 degrees (pure rotation)"),
    "crowd": Preset(_crowd, "slow walk through dense moving pedestrians and traffic"),
    "textureless": Preset(_textureless, "narrow street of mostly textureless walls; the view turns to face them"),
    "loop": Preset(_loop, "laps of one closed loop that return to the start (loop closure)"),
    "far": Preset(_far, "slow sideways-looking walk and pans across an open plaza, buildings >= 45 m away (low parallax)"),
    "drone": Preset(_drone, f"fly-over at {DRONE_ALTITUDE:.0f} m looking down, lawnmower turns",
                    start_height=DRONE_ALTITUDE),
    "tour": Preset(_tour, "one long walk through every challenge in turn (far plaza, forward, turns, crowd, "
                          "textureless, loop, drone hop; ~100 s a round)"),
    "lookalike": Preset(_lookalike, "straight walk down a street of look-alike buildings (two facade designs "
                                    "repeated), never revisiting a place (loop-closure false positives)"),
}


def build_path(preset: str, *, frames: int, fps: float, seed: int) -> CameraPath:
    """Dense path for ``preset``: units are added until it lasts ``frames / fps`` s and is >= MIN_LENGTH m."""
    if preset not in PRESETS:
        raise KeyError(preset)
    rng = np.random.default_rng([seed, 17])
    spec = PRESETS[preset]
    b = PathBuilder(start=(0.0, 0.0, spec.start_height), heading=float(rng.uniform(-np.pi, np.pi))).start()
    target_time = frames / fps
    target_len = max(MIN_LENGTH, WALK_SPEED * target_time)
    i = 0
    while b.duration < target_time or b.length < MIN_LENGTH:
        spec.unit(b, rng, i, target_len)
        i += 1
    return b.build()


def _smooth_noise(rng: np.random.Generator, t: np.ndarray, period: float, amplitude: float) -> np.ndarray:
    """Smooth random signal of roughly ``period`` seconds, amplitude ``amplitude``."""
    knots = np.arange(-1, t.max() / period + 3) * period
    values = rng.normal(0.0, amplitude, len(knots))
    from scipy.interpolate import CubicSpline

    return CubicSpline(knots, values)(t)


def frame_poses(path: CameraPath, frames: int, *, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``frames`` poses uniformly in path time: (R_w2c (F, 3, 3), t_w2c (F, 3), eye (F, 3)).

    Head bob (vertical 2.5 cm per step, sideways sway) and small smooth
    angular jitter are added here; in-place turns stay pure rotations.
    """
    rng = np.random.default_rng([seed, 23])
    tq = np.linspace(0.0, path.duration, frames)
    interp = lambda a: np.interp(tq, path.t, a)  # noqa: E731
    pos = np.stack([interp(path.pos[:, k]) for k in range(3)], 1)
    dist, heading = interp(path.dist), interp(path.heading)
    yaw, pitch = interp(path.yaw), interp(path.pitch)
    walking = interp(path.walking.astype(float))
    step = 0.7  # metres per step
    bob = 0.025 * np.cos(2 * np.pi * dist / step) * walking
    sway = 0.02 * np.sin(np.pi * dist / step) * walking
    pos = pos + np.stack([-np.sin(heading) * sway, np.cos(heading) * sway, bob], 1)
    # angular jitter depends on distance walked, so turning in place stays a pure rotation about a fixed centre
    yaw = yaw + _smooth_noise(rng, dist, 3.0, np.deg2rad(0.8))
    pitch = pitch + _smooth_noise(rng, dist, 2.0, np.deg2rad(0.6)) + np.deg2rad(0.4) * np.sin(2 * np.pi * dist / step)
    roll = _smooth_noise(rng, dist, 2.5, np.deg2rad(0.8))
    forward = np.stack([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], 1)
    R, t = look_at_w2c(pos, pos + forward, up=(0.0, 0.0, 1.0))
    c, s = np.cos(roll), np.sin(roll)
    Rz = np.zeros((frames, 3, 3))
    Rz[:, 0, 0], Rz[:, 0, 1], Rz[:, 1, 0], Rz[:, 1, 1], Rz[:, 2, 2] = c, -s, s, c, 1.0
    R = Rz @ R
    t = np.einsum("nij,nj->ni", Rz, t)
    return R, t, pos
