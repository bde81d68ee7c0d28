"""Sequence folders: the on-disk input every reconstructor reads.

Layout (``FORMAT`` = ``wildbench-sequence/1``)::

    sequence.json     name, source, fps, width, height, frames, intrinsics, ground_truth
    images/           one image per frame (PNG or JPEG), all width x height
    groundtruth.txt   optional TUM lines ``t tx ty tz qx qy qz qw`` (camera-to-world)
    depth/<stem>.npy  optional float32 z-depth in metres (H, W); non-finite = no depth
    semantics/<stem>.png   optional uint8 labels, table in :mod:`wildbench.core.labels`
    instances/<stem>.png   optional uint16 instance ids (0 = none)
    masks/<stem>.png  optional uint8 keep-masks, nonzero = keep
    gps.csv           optional per-frame GPS positions (local ENU metres and lat/lon), described by
                      ``extra.gps`` in sequence.json; see :mod:`wildbench.core.gps`

``<stem>`` is the image file name without its extension.  ``frames`` is a
list of ``{"image": "images/000000.png", "timestamp": 0.0}``.  Ground-truth
poses are matched to frames by timestamp (within ``GT_TIME_TOLERANCE``).
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from wildbench.core.errors import InputError
from wildbench.core.fsutil import atomic_write_json, to_jsonable
from wildbench.core.gps import GPS_FILE, FrameGps, read_frame_gps
from wildbench.core.trajectory import Trajectory, associate, read_tum, write_tum

FORMAT = "wildbench-sequence/1"
GT_TIME_TOLERANCE = 1e-3
CAMERA_MODELS = {"PINHOLE": 4, "SIMPLE_PINHOLE": 3, "SIMPLE_RADIAL": 4, "RADIAL": 5, "OPENCV": 8}
OPTIONAL_FOLDERS = ("depth", "semantics", "instances", "masks")


@dataclass(kw_only=True, frozen=True)
class Intrinsics:
    """A camera in COLMAP's parameterisation (``PINHOLE``: fx, fy, cx, cy)."""

    model: str
    width: int
    height: int
    params: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.model not in CAMERA_MODELS:
            raise ValueError(f"unknown camera model {self.model!r}; known: {sorted(CAMERA_MODELS)}")
        if len(self.params) != CAMERA_MODELS[self.model]:
            raise ValueError(f"{self.model} takes {CAMERA_MODELS[self.model]} parameters, got {len(self.params)}")
        object.__setattr__(self, "params", tuple(float(p) for p in self.params))

    @classmethod
    def pinhole(cls, *, fx: float, fy: float, cx: float, cy: float, width: int, height: int) -> "Intrinsics":
        return cls(model="PINHOLE", width=width, height=height, params=(fx, fy, cx, cy))

    @property
    def focal(self) -> float:
        """Mean focal length in pixels."""
        return float(np.mean(self.params[:2])) if self.model in ("PINHOLE", "OPENCV") else float(self.params[0])

    def K(self) -> np.ndarray:
        """3x3 calibration matrix (distortion ignored)."""
        if self.model in ("PINHOLE", "OPENCV"):
            fx, fy, cx, cy = self.params[:4]
        else:
            fx = fy = self.params[0]
            cx, cy = self.params[1:3]
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    def scaled(self, width: int, height: int) -> "Intrinsics":
        """The same camera for images resized to ``width`` x ``height``."""
        sx, sy = width / self.width, height / self.height
        p = list(self.params)
        if self.model in ("PINHOLE", "OPENCV"):
            p[0] *= sx; p[1] *= sy; p[2] *= sx; p[3] *= sy
        else:
            p[0] *= (sx + sy) / 2; p[1] *= sx; p[2] *= sy
        return Intrinsics(model=self.model, width=width, height=height, params=tuple(p))

    def to_dict(self) -> dict[str, Any]:
        return {"model": self.model, "width": self.width, "height": self.height, "params": list(self.params)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "Intrinsics":
        return cls(model=str(data["model"]), width=int(data["width"]), height=int(data["height"]),
                   params=tuple(float(p) for p in data["params"]))


@dataclass(kw_only=True, frozen=True)
class Frame:
    index: int
    image: str  # relative to the sequence folder
    timestamp: float

    @property
    def stem(self) -> str:
        return Path(self.image).stem


@dataclass(kw_only=True)
class SequenceInfo:
    """Everything in ``sequence.json``."""

    name: str
    source: str
    fps: float
    width: int
    height: int
    frames: list[Frame]
    intrinsics: Intrinsics | None = None
    #: Which ground truth exists: keys ``poses``, ``depth``, ``semantics``, ``instances``, ``masks``, ``intrinsics``.
    ground_truth: dict[str, bool] = field(default_factory=dict)
    #: Free-form metadata (generator settings, label table, sky depth convention ...).
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "name": self.name,
            "source": self.source,
            "fps": self.fps,
            "width": self.width,
            "height": self.height,
            "intrinsics": None if self.intrinsics is None else self.intrinsics.to_dict(),
            "ground_truth": dict(self.ground_truth),
            "extra": to_jsonable(self.extra),
            "frames": [{"image": f.image, "timestamp": f.timestamp} for f in self.frames],
        }


def _integer(path: Path, key: str, value: Any) -> int:
    """``value`` as an integer (an integral number or numeric text), else InputError naming ``key``."""
    if isinstance(value, bool):
        raise InputError(path, f"{key}: {value!r} is not an integer")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(path, f"{key}: {value!r} is not an integer") from None
    if not np.isfinite(number) or number != int(number):
        raise InputError(path, f"{key}: {value!r} is not an integer")
    return int(number)


def _number(path: Path, key: str, value: Any) -> float:
    """``value`` as a finite number, else InputError naming ``key``."""
    if isinstance(value, bool):
        raise InputError(path, f"{key}: {value!r} is not a number")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise InputError(path, f"{key}: {value!r} is not a number") from None
    if not np.isfinite(number):
        raise InputError(path, f"{key}: {value!r} is not a finite number")
    return number


def _parse_intrinsics(path: Path, data: Any) -> Intrinsics:
    """The ``intrinsics`` entry; every problem names its key (``intrinsics.params[0] (fx)`` ...)."""
    if not isinstance(data, dict):
        raise InputError(path, f"intrinsics: expected an object with model, width, height, params, got {data!r}")
    for key in ("model", "width", "height", "params"):
        if key not in data:
            raise InputError(path, f"intrinsics.{key}: missing")
    model = str(data["model"])
    if model not in CAMERA_MODELS:
        raise InputError(path, f"intrinsics.model: unknown camera model {model!r}; known: {', '.join(CAMERA_MODELS)}")
    params = data["params"]
    if not isinstance(params, list) or len(params) != CAMERA_MODELS[model]:
        raise InputError(path, f"intrinsics.params: {model} takes {CAMERA_MODELS[model]} parameters, got {params!r}")
    names = ("fx", "fy", "cx", "cy") if model in ("PINHOLE", "OPENCV") else ("f", "cx", "cy")
    values = [_number(path, f"intrinsics.params[{i}]", v) for i, v in enumerate(params)]
    for i in range(2 if model in ("PINHOLE", "OPENCV") else 1):
        if not values[i] > 0:
            raise InputError(path, f"intrinsics.params[{i}] ({names[i]}): focal length {values[i]:g} must be positive")
    width = _integer(path, "intrinsics.width", data["width"])
    height = _integer(path, "intrinsics.height", data["height"])
    if width <= 0 or height <= 0:
        raise InputError(path, f"intrinsics.width/height: {width}x{height} is not positive")
    return Intrinsics(model=model, width=width, height=height, params=tuple(values))


def _parse_info(path: Path) -> SequenceInfo:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(path, "missing sequence.json (not a sequence folder)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"cannot parse sequence.json: {exc}") from None
    if not isinstance(data, dict):
        raise InputError(path, "sequence.json must hold a JSON object")
    if data.get("format", FORMAT) != FORMAT:
        raise InputError(path, f"unsupported format {data.get('format')!r} (expected {FORMAT})")
    for key in ("name", "fps", "width", "height", "frames"):
        if key not in data:
            raise InputError(path, f"missing key {key!r}")
    frames_raw = data["frames"]
    if not isinstance(frames_raw, list) or not frames_raw:
        raise InputError(path, "empty frame list")
    width, height = _integer(path, "width", data["width"]), _integer(path, "height", data["height"])
    fps = _number(path, "fps", data["fps"])
    if not fps > 0:
        raise InputError(path, f"fps: {fps:g} must be positive")
    frames = []
    for i, f in enumerate(frames_raw):
        if not isinstance(f, dict) or "image" not in f or "timestamp" not in f:
            raise InputError(path, f"frames[{i}]: expected an object with image and timestamp, got {f!r}")
        frames.append(Frame(index=i, image=str(f["image"]), timestamp=_number(path, f"frames[{i}].timestamp",
                                                                                f["timestamp"])))
    intrinsics = _parse_intrinsics(path, data["intrinsics"]) if data.get("intrinsics") else None
    if width <= 0 or height <= 0:
        raise InputError(path, f"width/height: image size {width}x{height} is not positive")
    stamps = np.array([f.timestamp for f in frames])
    if np.any(np.diff(stamps) <= 0):
        bad = int(np.argmax(np.diff(stamps) <= 0)) + 1
        raise InputError(path, f"frame {bad} ({frames[bad].image}): timestamps are not strictly increasing")
    if intrinsics is not None and (intrinsics.width, intrinsics.height) != (width, height):
        raise InputError(path, f"intrinsics are for {intrinsics.width}x{intrinsics.height}, images are {width}x{height}")
    for key in ("ground_truth", "extra"):
        if not isinstance(data.get(key, {}), dict):
            raise InputError(path, f"{key}: expected an object, got {data[key]!r}")
    return SequenceInfo(name=str(data["name"]), source=str(data.get("source", "")), fps=fps, width=width,
                        height=height, frames=frames, intrinsics=intrinsics,
                        ground_truth={k: bool(v) for k, v in dict(data.get("ground_truth", {})).items()},
                        extra=dict(data.get("extra", {})))


def _read_image_file(path: Path, flags: int) -> np.ndarray:
    import cv2

    if not path.is_file():
        raise InputError(path, "missing file")
    image = cv2.imread(str(path), flags)
    if image is None:
        raise InputError(path, "unreadable or corrupt image")
    return image


class Sequence:
    """A validated sequence folder. Readers name the file on any error."""

    def __init__(self, root: Path, info: SequenceInfo):
        self.root = Path(root)
        self.info = info

    # -- loading ---------------------------------------------------------
    @classmethod
    def load(cls, root: str | Path, check: Literal["none", "header", "decode"] = "header") -> "Sequence":
        """Load and validate ``root``.

        ``check`` decides how images are verified: ``header`` opens each one
        and checks its size, ``decode`` decodes every pixel (what ``wildbench
        run`` uses before starting), ``none`` only checks that files exist.
        """
        root = Path(root)
        if not root.is_dir():
            raise InputError(root, "sequence folder does not exist")
        seq = cls(root, _parse_info(root / "sequence.json"))
        seq._validate(check)
        return seq

    def _validate(self, check: str) -> None:
        from PIL import Image, UnidentifiedImageError

        for frame in self.frames:
            path = self.root / frame.image
            if not path.is_file():
                raise InputError(path, "missing image")
            if check == "none":
                continue
            try:
                with Image.open(path) as im:
                    size = im.size
                    if check == "decode":
                        im.load()
            except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
                raise InputError(path, f"unreadable or corrupt image ({exc})") from None
            if size != (self.width, self.height):
                raise InputError(path, f"image is {size[0]}x{size[1]}, sequence.json says {self.width}x{self.height}")
        gt = self.root / "groundtruth.txt"
        if self.info.ground_truth.get("poses") and not gt.is_file():
            raise InputError(gt, "sequence.json declares ground-truth poses but the file is missing")
        if gt.is_file():
            self._groundtruth = self._read_groundtruth(gt)
        for folder in OPTIONAL_FOLDERS:
            if self.info.ground_truth.get(folder) and not (self.root / folder).is_dir():
                raise InputError(self.root / folder, f"sequence.json declares {folder} but the folder is missing")
        if "gps" in self.info.extra:
            gps = self.info.extra["gps"]
            if not isinstance(gps, dict):
                raise InputError(self.root / "sequence.json", f"extra.gps: expected an object, got {gps!r}")
            if not (self.root / GPS_FILE).is_file():
                raise InputError(self.root / GPS_FILE, "sequence.json declares GPS (extra.gps) but the file is missing")

    def _read_groundtruth(self, path: Path) -> Trajectory:
        traj = read_tum(path)
        i_gt, i_frame = associate(traj.timestamps, self.timestamps, GT_TIME_TOLERANCE)
        if len(i_gt) == 0:
            raise InputError(path, "no ground-truth timestamp matches a frame timestamp")
        matched = traj.subset(i_gt)
        matched.frame_indices = i_frame
        return matched

    # -- properties ------------------------------------------------------
    @property
    def name(self) -> str:
        return self.info.name

    @property
    def frames(self) -> list[Frame]:
        return self.info.frames

    @property
    def width(self) -> int:
        return self.info.width

    @property
    def height(self) -> int:
        return self.info.height

    @property
    def intrinsics(self) -> Intrinsics | None:
        return self.info.intrinsics

    @property
    def timestamps(self) -> np.ndarray:
        return np.array([f.timestamp for f in self.frames], dtype=np.float64)

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def has_poses(self) -> bool:
        return (self.root / "groundtruth.txt").is_file()

    def has(self, what: str) -> bool:
        """Whether per-frame data ``what`` (depth, semantics, instances, masks) exists."""
        return (self.root / what).is_dir()

    # -- readers ---------------------------------------------------------
    def image_path(self, index: int) -> Path:
        return self.root / self.frames[index].image

    def read_image(self, index: int, gray: bool = False) -> np.ndarray:
        """RGB uint8 (H, W, 3) image, or (H, W) grayscale."""
        import cv2

        image = _read_image_file(self.image_path(index), cv2.IMREAD_GRAYSCALE if gray else cv2.IMREAD_COLOR)
        if image.shape[:2] != (self.height, self.width):
            raise InputError(self.image_path(index), f"image is {image.shape[1]}x{image.shape[0]}, "
                             f"expected {self.width}x{self.height}")
        return image if gray else image[:, :, ::-1].copy()

    def _frame_file(self, folder: str, index: int, suffix: str) -> Path:
        return self.root / folder / f"{self.frames[index].stem}{suffix}"

    def read_depth(self, index: int) -> np.ndarray:
        """float32 z-depth in metres (H, W); non-finite or <= 0 means no depth."""
        path = self._frame_file("depth", index, ".npy")
        if not path.is_file():
            raise InputError(path, "missing depth file")
        try:
            depth = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise InputError(path, f"unreadable depth ({exc})") from None
        if depth.shape != (self.height, self.width):
            raise InputError(path, f"depth is {depth.shape}, expected ({self.height}, {self.width})")
        return depth.astype(np.float32, copy=False)

    def read_semantics(self, index: int) -> np.ndarray:
        import cv2

        return self._checked_size(_read_image_file(self._frame_file("semantics", index, ".png"),
                                                   cv2.IMREAD_UNCHANGED), "semantics", index)

    def read_instances(self, index: int) -> np.ndarray:
        import cv2

        return self._checked_size(_read_image_file(self._frame_file("instances", index, ".png"),
                                                   cv2.IMREAD_UNCHANGED), "instances", index)

    def read_mask(self, index: int) -> np.ndarray:
        """Boolean keep-mask (True = usable)."""
        import cv2

        return self._checked_size(_read_image_file(self._frame_file("masks", index, ".png"),
                                                   cv2.IMREAD_GRAYSCALE), "masks", index) > 0

    def _checked_size(self, array: np.ndarray, folder: str, index: int) -> np.ndarray:
        if array.shape[:2] != (self.height, self.width):
            raise InputError(self._frame_file(folder, index, ".png"),
                             f"is {array.shape[1]}x{array.shape[0]}, expected {self.width}x{self.height}")
        return array

    def groundtruth(self) -> Trajectory | None:
        """Ground-truth world-to-camera poses matched to frames, or None."""
        if not hasattr(self, "_groundtruth"):
            gt = self.root / "groundtruth.txt"
            self._groundtruth = self._read_groundtruth(gt) if gt.is_file() else None
        return self._groundtruth

    @property
    def has_gps(self) -> bool:
        return "gps" in self.info.extra

    def gps(self) -> FrameGps | None:
        """The frames' GPS positions (``gps.csv``, with the track's stated accuracy), or None without GPS."""
        if not self.has_gps:
            return None
        if not hasattr(self, "_gps"):
            accuracy = self.info.extra["gps"].get("accuracy_m")
            if accuracy is not None:
                accuracy = _number(self.root / "sequence.json", "extra.gps.accuracy_m", accuracy)
            gps = read_frame_gps(self.root / GPS_FILE, accuracy_m=accuracy)
            if len(gps) and gps.frame_indices[-1] >= len(self):
                raise InputError(self.root / GPS_FILE, f"frame {gps.frame_indices[-1]} is beyond the sequence's "
                                                       f"{len(self)} frames")
            self._gps = gps
        return self._gps

    def content_hash(self) -> str:
        """A stable hash of the sequence's description, ground truth, GPS and image files (names and sizes)."""
        h = hashlib.sha256()
        h.update((self.root / "sequence.json").read_bytes())
        gt = self.root / "groundtruth.txt"
        if gt.is_file():
            h.update(gt.read_bytes())
        if self.has_gps:
            h.update((self.root / GPS_FILE).read_bytes())
        for frame in self.frames:
            h.update(f"{frame.image}:{self.image_path(frame.index).stat().st_size};".encode())
        return h.hexdigest()[:16]


class SequenceWriter:
    """Writes a sequence folder frame by frame into a staging folder, then
    renames it into place on :meth:`close` so a crash never leaves a folder
    that loads as complete."""

    def __init__(self, root: str | Path, *, name: str, source: str, fps: float, width: int, height: int,
                 intrinsics: Intrinsics | None = None, extra: dict[str, Any] | None = None,
                 image_ext: str = ".png", overwrite: bool = False):
        self.root = Path(root)
        if self.root.exists() and not overwrite:
            raise InputError(self.root, "output folder already exists (use overwrite)")
        self.stage = self.root.parent / f".{self.root.name}.partial"
        shutil.rmtree(self.stage, ignore_errors=True)
        (self.stage / "images").mkdir(parents=True)
        self.info = SequenceInfo(name=name, source=source, fps=fps, width=width, height=height, frames=[],
                                 intrinsics=intrinsics, ground_truth={}, extra=dict(extra or {}))
        if intrinsics is not None:
            self.info.ground_truth["intrinsics"] = True
        self.image_ext = image_ext
        self._poses: list[tuple[np.ndarray, np.ndarray]] = []

    def add_frame(self, *, timestamp: float, image: np.ndarray | None = None, image_file: Path | None = None,
                  pose_w2c: tuple[np.ndarray, np.ndarray] | None = None, depth: np.ndarray | None = None,
                  semantics: np.ndarray | None = None, instances: np.ndarray | None = None,
                  mask: np.ndarray | None = None) -> Frame:
        """Add one frame: an RGB uint8 ``image`` array or an ``image_file`` to copy, plus optional ground truth."""
        import cv2

        index = len(self.info.frames)
        stem = f"{index:06d}"
        if image_file is not None:
            rel = f"images/{stem}{Path(image_file).suffix.lower()}"
            shutil.copyfile(image_file, self.stage / rel)
        elif image is not None:
            if image.shape[:2] != (self.info.height, self.info.width):
                raise ValueError(f"frame {index}: image {image.shape[:2]} != ({self.info.height}, {self.info.width})")
            rel = f"images/{stem}{self.image_ext}"
            bgr = image[:, :, ::-1] if image.ndim == 3 else image
            if not cv2.imwrite(str(self.stage / rel), np.ascontiguousarray(bgr)):
                raise OSError(f"cannot write {self.stage / rel}")
        else:
            raise ValueError("add_frame needs image or image_file")
        frame = Frame(index=index, image=rel, timestamp=float(timestamp))
        self.info.frames.append(frame)
        for folder, array, suffix in (("depth", depth, ".npy"), ("semantics", semantics, ".png"),
                                      ("instances", instances, ".png"), ("masks", mask, ".png")):
            if array is None:
                continue
            (self.stage / folder).mkdir(exist_ok=True)
            target = self.stage / folder / f"{stem}{suffix}"
            if suffix == ".npy":
                np.save(target, np.asarray(array, dtype=np.float32))
            else:
                out = array.astype(np.uint8) * 255 if array.dtype == bool else array
                if not cv2.imwrite(str(target), out):
                    raise OSError(f"cannot write {target}")
            self.info.ground_truth[folder] = True
        if pose_w2c is not None:
            self._poses.append((float(timestamp), *pose_w2c))
        return frame

    def close(self) -> Sequence:
        """Write ``sequence.json`` (and ``groundtruth.txt``) and move the folder into place."""
        if not self.info.frames:
            raise InputError(self.root, "no frames were written")
        if not (np.isfinite(self.info.fps) and self.info.fps > 0):  # the source did not say its rate
            stamps = np.array([f.timestamp for f in self.info.frames])
            span = float(stamps[-1] - stamps[0])
            self.info.fps = (len(stamps) - 1) / span if len(stamps) > 1 and span > 0 else 1.0
            self.info.extra["fps_source"] = "frame timestamps" if len(stamps) > 1 and span > 0 else "unknown (1.0)"
        if self._poses:
            stamps = np.array([p[0] for p in self._poses])
            R = np.stack([p[1] for p in self._poses])
            t = np.stack([p[2] for p in self._poses])
            write_tum(self.stage / "groundtruth.txt", Trajectory(timestamps=stamps, R=R, t=t))
            self.info.ground_truth["poses"] = True
        atomic_write_json(self.stage / "sequence.json", self.info.to_dict())
        if self.root.exists():
            shutil.rmtree(self.root)
        self.stage.rename(self.root)
        return Sequence.load(self.root, check="none")

    def abort(self) -> None:
        shutil.rmtree(self.stage, ignore_errors=True)

    def __enter__(self) -> "SequenceWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
