"""Data sources: `open_sequence(path)` gives a Sequence whatever the path holds.

TUM-format folders (what `slamscope simulate` writes, what the TUM RGB-D benchmark ships, and the
layout ORB-SLAM2 users make from their own cameras: rgb.txt, depth.txt and/or associations.txt,
any folder names the lists point to), `.tgz` archives and ROS bags. Frames are read lazily, one
at a time.
"""

from __future__ import annotations

import hashlib
import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from slam.errors import InputError
from slam.fileio import TumTrajectory, _check_increasing, _data_lines, read_json, read_tum_trajectory
from slam.geometry import base_poses_from_camera, interpolate_planar, yaw_poses
from slam.metrics import associate
from slam.pngcheck import SIGNATURE as PNG_SIGNATURE
from slam.pngcheck import check_png_bytes, check_png_file
from slam.types import FREIBURG1, FREIBURG2, FREIBURG3, Camera

DEPTH_SCALE = 5000.0  # depth PNG units per metre: TUM's (and the simulator's); RealSense and most others write 1000
MAX_STAMP_DIFF = 0.02  # seconds, for rgb/depth/ground-truth association
# ORB-SLAM2's pairing of colour and depth images, made by TUM's associate.py (the second name is
# what some guides write).
ASSOCIATION_FILES = ("associations.txt", "association.txt")


@dataclass
class Frame:
    """One RGB-D frame; its images are decoded on first use, from wherever the sequence keeps them."""

    index: int
    stamp: float
    source: str  # where the frame lives (folder, archive or bag), for messages
    load_rgb: Callable[[], np.ndarray]
    load_depth: Callable[[], np.ndarray]
    load_instances: Callable[[], np.ndarray | None] | None = None

    def rgb(self) -> np.ndarray:
        """(H,W,3) uint8, RGB order."""
        return self.load_rgb()

    def depth(self) -> np.ndarray:
        """(H,W) float32 metres, 0 = no reading."""
        return self.load_depth()

    def instances(self) -> np.ndarray | None:
        """(H,W) uint16 object ids of a simulated sequence (0 = walls and floor), else None."""
        return None if self.load_instances is None else self.load_instances()


def _decode(data: bytes | Path, flags: int, name: str, what: str) -> np.ndarray | None:
    """An image decoded; a PNG is checked whole first, because OpenCV's libpng prints lines of its own
    on stderr for a broken one (and OpenCV a warning for a missing file) before returning None."""
    if isinstance(data, Path):
        try:
            data = data.read_bytes()
        except FileNotFoundError:
            raise InputError(f"{name}: file not found; expected the {what}") from None
        except OSError as e:
            raise InputError(f"{name}: cannot read the {what} ({e.strerror})") from None
    if data.startswith(PNG_SIGNATURE):
        check_png_bytes(data, name, what=what)
    return cv2.imdecode(np.frombuffer(data, np.uint8), flags)


def decode_rgb(data: bytes | Path, name: str) -> np.ndarray:
    img = _decode(data, cv2.IMREAD_COLOR, name, "colour image")
    if img is None:
        raise InputError(f"{name}: cannot read the colour image (missing or not an image)")
    return np.ascontiguousarray(img[:, :, ::-1])


def decode_depth_png(data: bytes | Path, name: str, scale: float = DEPTH_SCALE) -> np.ndarray:
    """A 16-bit depth PNG in metres, `scale` units per metre (0 stays 0: no reading)."""
    img = _decode(data, cv2.IMREAD_UNCHANGED, name, "depth image")
    if img is None:
        raise InputError(f"{name}: cannot read the depth image (missing or not an image)")
    if img.dtype != np.uint16 or img.ndim != 2:
        channels = 1 if img.ndim == 2 else img.shape[2]
        raise InputError(f"{name}: expected a 16-bit single-channel depth PNG ({scale:g} per metre), "
                         f"found {img.dtype} with {channels} channel(s)")
    return img.astype(np.float32) / scale


def decode_instances(data: bytes | Path, name: str) -> np.ndarray:
    img = _decode(data, cv2.IMREAD_UNCHANGED, name, "instance image")
    if img is None or img.dtype != np.uint16 or img.ndim != 2:
        raise InputError(f"{name}: expected a 16-bit single-channel instance PNG")
    return img


def read_depth_png(path: Path) -> np.ndarray:
    return decode_depth_png(Path(path), str(path))


def camera_for(name: str, camera_file: Path | None = None) -> Camera:
    """A camera file (see load_camera_file), else the freiburg intrinsics the sequence's name says
    (freiburg2 when it says none)."""
    if camera_file is not None:
        return read_camera_file(camera_file)
    low = name.lower()
    if "freiburg1" in low or "fr1" in low:
        return FREIBURG1
    if "freiburg3" in low or "fr3" in low:
        return FREIBURG3
    return FREIBURG2


@dataclass(frozen=True)
class CameraFile:
    """What a camera file says: the intrinsics and, where it gives one, the depth PNGs' units per metre."""

    camera: Camera
    depth_scale: float | None = None


def read_camera_file(path: Path) -> Camera:
    return load_camera_file(path).camera


def load_camera_file(path: Path) -> CameraFile:
    """JSON like camera.json (an optional "depth_scale" key), an ORB-SLAM2 settings YAML (Camera.fx,
    .fy, .cx, .cy, .k1, .k2, .p1, .p2, .k3, DepthMapFactor), or one line 'fx fy cx cy [d0 d1 d2 d3 d4]'."""
    path = Path(path)
    if path.suffix == ".json":
        return camera_file_from_dict(read_json(path), path)
    if path.suffix in (".yaml", ".yml"):
        return _read_orbslam_settings(path)
    try:
        lines = [ln.split() for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
        values = [float(v) for v in lines[0]]
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except (IndexError, ValueError):
        raise InputError(f"{path}:1: expected 'fx fy cx cy [d0 d1 d2 d3 d4]'") from None
    if len(values) not in (4, 9):
        raise InputError(f"{path}:1: expected 4 or 9 numbers 'fx fy cx cy [d0 d1 d2 d3 d4]', found {len(values)}")
    return CameraFile(Camera(640, 480, *values[:4], tuple(values[4:])))


def camera_file_from_dict(d: dict, where: str | Path) -> CameraFile:
    """A camera.json's content: Camera.as_dict()'s keys and an optional "depth_scale"."""
    try:
        camera = Camera.from_dict(d)
    except (KeyError, TypeError, ValueError, AttributeError):
        raise InputError(f"{where}: expected width, height, fx, fy, cx, cy (and distortion, depth_scale)") from None
    scale = d.get("depth_scale")
    return CameraFile(camera, None if scale is None else checked_depth_scale(scale, f"{where}: depth_scale"))


def checked_depth_scale(value: object, what: str) -> float:
    """A depth scale (units per metre) must be a finite number above zero."""
    try:
        scale = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        scale = float("nan")
    if isinstance(value, bool) or not np.isfinite(scale) or scale <= 0:
        raise InputError(f"{what} must be a number of depth units per metre above 0 (e.g. 1000, 5000), found {value!r}")
    return scale


def _read_orbslam_settings(path: Path) -> CameraFile:
    """ORB-SLAM2's settings file: OpenCV FileStorage YAML (a '%YAML:1.0' header), read by OpenCV itself."""
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    expected = "expected ORB-SLAM2's camera settings (OpenCV YAML with a %YAML:1.0 header: Camera.fx, Camera.fy, ...)"
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as e:
        reason = str(e).strip().splitlines()[-1] if str(e).strip() else "unreadable"
        raise InputError(f"{path}: not an OpenCV YAML file ({reason}); {expected}") from None
    if not storage.isOpened():
        raise InputError(f"{path}: cannot be read as OpenCV YAML; {expected}")

    def number(key: str, default: float | None = None) -> float:
        node = storage.getNode(key)
        if node.empty() or node.isNone():
            if default is None:
                raise InputError(f"{path}: no {key}; {expected}")
            return default
        if not (node.isReal() or node.isInt()):
            raise InputError(f"{path}: {key} must be a number; {expected}")
        return float(node.real())

    try:
        fx, fy, cx, cy = (number(f"Camera.{k}") for k in ("fx", "fy", "cx", "cy"))
        distortion = tuple(number(f"Camera.{k}", 0.0) for k in ("k1", "k2", "p1", "p2", "k3"))
        # ORB-SLAM2's own example files give no image size; its cameras (TUM, RealSense) are 640 x 480.
        width, height = int(number("Camera.width", 640)), int(number("Camera.height", 480))
        factor = storage.getNode("DepthMapFactor")
        scale = None if factor.empty() or factor.isNone() else checked_depth_scale(number("DepthMapFactor"),
                                                                                  f"{path}: DepthMapFactor")
    finally:
        storage.release()
    return CameraFile(Camera(width, height, fx, fy, cx, cy, distortion if any(distortion) else ()), scale)


class Sequence(Protocol):
    """What every data source offers the pipeline."""

    name: str
    camera: Camera
    stamps: np.ndarray  # (N,) frame times
    odometry: np.ndarray | None  # (N,3) planar base poses from wheel odometry at the frame times
    odometry_source: str  # "wheel" or "none" (the pipeline then runs visual odometry)
    ground_truth: np.ndarray | None  # (N,3) planar base poses, nan where there is none
    world: dict | None  # simulated sequences: the world

    def __len__(self) -> int: ...
    def frame(self, index: int) -> Frame: ...
    def fingerprint(self) -> str: ...


PREFETCH_ENV = "SLAMSCOPE_PREFETCH"  # "0": frames_ahead decodes nothing ahead (to compare, or to debug a reader)


def frames_ahead(sequence: Sequence, images: Callable[[int], Iterable[str]], indices: list[int] | None = None,
                 ahead: int = 8, workers: int = 2) -> Iterator[Frame]:
    """The sequence's frames in order (or those of `indices`), with the images that `images(i)` names
    ("rgb", "depth", "instances") already being decoded on `workers` threads up to `ahead` frames
    before frame i is used.

    PNG decoding is most of what a front-end pass spends on a simulated sequence (a noisy 16-bit depth
    PNG takes ~5 ms), and OpenCV releases the GIL while it decodes, so on another core it runs beside
    segmentation. A prefetched image is decoded once (the frame hands out the same array each call).
    An error (a missing or damaged file) is raised where frame i or its image is asked for, as without
    prefetching, never early. Only sequences whose images may be read from several threads in any
    order say so (`concurrent_reads`: TUM folders; an archive's or a bag's readers only move forward);
    the others, and SLAMSCOPE_PREFETCH=0, get the plain lazy frames."""
    order = range(len(sequence)) if indices is None else indices
    n = len(order)
    if workers < 1 or not getattr(sequence, "concurrent_reads", False) or os.environ.get(PREFETCH_ENV, "1") == "0":
        yield from (sequence.frame(i) for i in order)
        return
    pool = ThreadPoolExecutor(workers, thread_name_prefix="decode")
    pending: deque[Frame | Exception] = deque()

    def submit(i: int) -> None:
        try:
            frame = sequence.frame(i)
        except Exception as e:  # raised when frame i's turn comes
            pending.append(e)
            return
        futures: dict[str, Future] = {name: pool.submit(getattr(frame, name)) for name in images(i)}
        pending.append(replace(frame, **{f"load_{name}": f.result for name, f in futures.items()}))

    try:
        for k in range(min(ahead, n)):
            submit(order[k])
        for k in range(n):
            item = pending.popleft()
            if isinstance(item, Exception):
                raise item
            if k + ahead < n:
                submit(order[k + ahead])
            yield item
    finally:
        # A consumer that stops early (an error, an interrupt) leaves nothing decoding behind it.
        pool.shutdown(wait=True, cancel_futures=True)


def _planar_at(path: Path, stamps: np.ndarray, what: str, camera_frame: bool, text: str | None = None) -> np.ndarray:
    """A TUM trajectory file as planar base poses at `stamps`, nan outside its time range."""
    traj = read_tum_trajectory(path, text)
    return planar_at(traj.stamps, traj.xyz, traj.quat, stamps, f"{path}: the {what}", camera_frame)


def planar_at(t: np.ndarray, xyz: np.ndarray, quat: np.ndarray, stamps: np.ndarray, what: str,
              camera_frame: bool) -> np.ndarray:
    """Poses (camera optical frame, or base frame) as planar base poses at `stamps`, nan outside their time range."""
    traj = TumTrajectory(t, xyz, quat)
    planar = base_poses_from_camera(traj.xyz, traj.quat) if camera_frame else yaw_poses(traj.xyz, traj.quat)
    out = interpolate_planar(traj.stamps, planar, stamps)
    # No pose within MAX_STAMP_DIFF of a frame (before, after, or in a gap of the ground truth): none there.
    nearest = np.clip(np.searchsorted(traj.stamps, stamps), 1, len(traj.stamps) - 1) if len(traj.stamps) > 1 else None
    if nearest is None:
        gap = np.abs(stamps - traj.stamps[0])
    else:
        gap = np.minimum(np.abs(traj.stamps[nearest] - stamps), np.abs(traj.stamps[nearest - 1] - stamps))
    outside = gap > MAX_STAMP_DIFF
    out[outside] = np.nan
    if outside.all():
        raise InputError(f"{what} does not overlap the frames' timestamps "
                         f"({traj.stamps[0]:.3f}-{traj.stamps[-1]:.3f} vs {stamps[0]:.3f}-{stamps[-1]:.3f})")
    return out


ASSOCIATION_FIELDS = "rgb_timestamp rgb_file depth_timestamp depth_file"


def _stamped_lines(path: Path, text: str | None, fields: str) -> tuple[list[float], list[list[str]], list[int]]:
    """A list of stamped files in file order (rgb.txt: 'timestamp filename'; associations.txt:
    ASSOCIATION_FIELDS): every timestamp field parsed, the order not checked yet."""
    names = fields.split()
    stamps, rows, numbers = [], [], []
    for number, row in _data_lines(path, text):
        if len(row) < len(names):
            raise InputError(f"{path}:{number}: expected '{fields}', found {' '.join(row)!r}")
        for k, name in enumerate(names):
            if name.endswith("timestamp"):
                try:
                    value = float(row[k])
                except ValueError:
                    raise InputError(f"{path}:{number}: expected a timestamp, found {row[k]!r}") from None
                if k == 0:
                    stamps.append(value)
        rows.append(row)
        numbers.append(number)
    if not rows:
        raise InputError(f"{path}: no entries; expected lines '{fields}'")
    return stamps, rows, numbers


def _in_order(path: Path, stamps: list[float], numbers: list[int]) -> None:
    try:
        _check_increasing(path, stamps, numbers)
    except InputError as e:
        # Capture scripts that write the time since the previous frame (or a clock that jumps) give
        # lists that cannot be timed, but whose order is right: the frame index can stand in.
        raise InputError(f"{e}, or re-stamp the frames by their order with --restamp HZ (e.g. --restamp 30)") from None


def associated_file_lists(rgb: Path, depth: Path, where: str | Path, rgb_text: str | None = None,
                          depth_text: str | None = None, *, associations: Path | None = None,
                          associations_text: str | None = None,
                          restamp: float | None = None) -> tuple[np.ndarray, list[str], list[str]]:
    """The frames' stamps (the colour images') and each frame's colour and depth file names.

    From `associations` (ORB-SLAM2's associations.txt, ASSOCIATION_FIELDS a line) where given, else
    rgb.txt and depth.txt associated within MAX_STAMP_DIFF; lists are read from disk or from `*_text`.
    With `restamp` (Hz) the listed stamps are not used: frame i is stamped i / restamp, and rgb.txt
    and depth.txt pair line by line."""
    if associations is not None:
        stamps, rows, numbers = _stamped_lines(associations, associations_text, ASSOCIATION_FIELDS)
        if restamp is None:
            _in_order(associations, stamps, numbers)
        out = np.array(stamps), [r[1] for r in rows], [r[3] for r in rows]
    else:
        (rgb_stamps, rgb_rows, rgb_numbers), (depth_stamps, depth_rows, depth_numbers) = (
            _stamped_lines(rgb, rgb_text, "timestamp filename"), _stamped_lines(depth, depth_text, "timestamp filename"))
        if restamp is not None:
            if len(rgb_rows) != len(depth_rows):
                raise InputError(f"{where}: with --restamp, rgb.txt and depth.txt pair line by line, but they list "
                                 f"{len(rgb_rows)} and {len(depth_rows)} images; give an associations.txt")
            i_rgb = i_depth = np.arange(len(rgb_rows))
        else:
            _in_order(rgb, rgb_stamps, rgb_numbers)
            _in_order(depth, depth_stamps, depth_numbers)
            i_rgb, i_depth = associate(np.array(rgb_stamps), np.array(depth_stamps), MAX_STAMP_DIFF)
            if len(i_rgb) == 0:
                raise InputError(f"{where}: no rgb.txt and depth.txt timestamps match within {MAX_STAMP_DIFF} s")
        out = (np.array(rgb_stamps)[i_rgb], [rgb_rows[i][1] for i in i_rgb], [depth_rows[i][1] for i in i_depth])
    if restamp is not None:
        out = (np.arange(len(out[1])) / checked_rate(restamp), out[1], out[2])
    return out


def checked_rate(hz: object) -> float:
    rate = float(hz) if isinstance(hz, int | float) and not isinstance(hz, bool) else float("nan")
    if not np.isfinite(rate) or rate <= 0:
        raise InputError(f"--restamp must be a frame rate in Hz above 0 (e.g. 30), found {hz!r}")
    return rate


def depth_scale_for(flag: float | None, camera_file: CameraFile | None) -> float:
    """Depth units per metre: the flag's, else the camera file's, else TUM's DEPTH_SCALE."""
    if flag is not None:
        return checked_depth_scale(flag, "--depth-scale")
    if camera_file is not None and camera_file.depth_scale is not None:
        return camera_file.depth_scale
    return DEPTH_SCALE


def reading_digest(camera: Camera, camera_file: Path | None, depth_scale: float, restamp: float | None) -> str:
    """What the reading options change in the frames (for the caches' fingerprints); empty at the
    defaults, so that caches made before these options existed stay valid."""
    parts = []
    if camera_file is not None:
        parts.append(repr(camera))
    if depth_scale != DEPTH_SCALE:
        parts.append(f"depth_scale={depth_scale!r}")
    if restamp is not None:
        parts.append(f"restamp={restamp!r}")
    return ";".join(parts)


@dataclass
class RecordedPoses:
    """A folder's or archive's groundtruth.txt and odometry.txt at the frames."""

    ground_truth: np.ndarray | None  # (N,3) planar base poses, nan where there is none
    ground_truth_camera: TumTrajectory | None  # the camera poses as recorded (for the planarity check)
    odometry: np.ndarray | None  # (N,3) planar base poses
    warnings: list[str]


def recorded_poses(where: Path, stamps: np.ndarray, restamp: float | None,
                   read: Callable[[str], tuple[Path, str | None] | None]) -> RecordedPoses:
    """Ground truth and wheel odometry at the frame stamps; `read(name)` gives a file's path (and its
    text, from an archive) or None where the sequence has no such file."""
    gt, odo = read("groundtruth.txt"), read("odometry.txt")
    if restamp is not None and (gt or odo):
        # Re-stamped frames have no clock in common with the recorded poses, so these cannot be matched.
        names = " and ".join(f[0].name for f in (gt, odo) if f)
        return RecordedPoses(None, None, None, [f"{where}: {names} not used: with --restamp the frames' times are "
                                                f"their index / {restamp:g} Hz, which the poses' stamps do not share"])
    camera = None if gt is None else read_tum_trajectory(*gt)
    ground_truth = None if camera is None else planar_at(camera.stamps, camera.xyz, camera.quat, stamps,
                                                         f"{gt[0]}: the ground truth", True)
    odometry = None if odo is None else _planar_at(odo[0], stamps, "odometry", camera_frame=False, text=odo[1])
    if odometry is not None and np.isnan(odometry).any():
        bad = int(np.argmax(np.isnan(odometry[:, 0])))
        raise InputError(
            f"{odo[0]}: no odometry at frame {bad} (t = {stamps[bad]:.6f}); expected odometry covering every frame"
        )
    return RecordedPoses(ground_truth, camera, odometry, [])


class TumFolder:
    """A TUM RGB-D folder: rgb.txt and depth.txt or ORB-SLAM2's associations.txt, optional
    groundtruth.txt (camera frame), odometry.txt (base frame), camera.json, world.json and
    instances/ (simulated)."""

    def __init__(self, path: str | Path, camera_file: Path | None = None, depth_scale: float | None = None,
                 restamp: float | None = None) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise InputError(f"{self.path}: sequence folder not found")
        self.name = self.path.name
        associations = next((self.path / n for n in ASSOCIATION_FILES if (self.path / n).is_file()), None)
        if associations is None:
            for required in ("rgb.txt", "depth.txt"):
                if not (self.path / required).is_file():
                    raise InputError(f"{self.path}: no {required}; expected a TUM RGB-D folder (rgb.txt, depth.txt, "
                                     "rgb/, depth/) or ORB-SLAM2's associations.txt")
        self.stamps, rgb_names, depth_names = associated_file_lists(
            self.path / "rgb.txt", self.path / "depth.txt", self.path, associations=associations, restamp=restamp)
        self._rgb = [self.path / n for n in rgb_names]
        self._depth = [self.path / n for n in depth_names]
        instances = self.path / "instances"
        self._instances = [instances / p.name for p in self._depth] if instances.is_dir() else None
        own = self.path / "camera.json"
        given = camera_file or (own if own.exists() else None)
        intrinsics = None if given is None else load_camera_file(given)
        self.camera = camera_for(self.name) if intrinsics is None else intrinsics.camera
        self.depth_scale = depth_scale_for(depth_scale, intrinsics)
        self._digest = reading_digest(self.camera, camera_file, self.depth_scale, restamp)
        self.world = read_json(self.path / "world.json") if (self.path / "world.json").exists() else None
        poses = recorded_poses(self.path, self.stamps, restamp,
                               lambda name: (self.path / name, None) if (self.path / name).exists() else None)
        self.ground_truth, self.ground_truth_camera = poses.ground_truth, poses.ground_truth_camera
        self.odometry, self.warnings = poses.odometry, poses.warnings
        self.odometry_source = "wheel" if self.odometry is not None else "none"

    # Each image is a file of its own, so frames_ahead may decode several at once, on several threads.
    concurrent_reads = True

    def __len__(self) -> int:
        return len(self.stamps)

    def frame(self, index: int) -> Frame:
        rgb, depth = self._rgb[index], self._depth[index]
        inst = self._instances[index] if self._instances else None
        # The simulated detector never decodes the colour image: its first and last bytes tell that it is
        # there, whole and the camera's size, so a damaged one is named here, not when something draws it.
        if rgb.suffix.lower() == ".png":
            check_png_file(rgb, (self.camera.width, self.camera.height), "colour image")
        return Frame(index, float(self.stamps[index]), str(self.path), lambda: decode_rgb(rgb, str(rgb)),
                     lambda: decode_depth_png(depth, str(depth), self.depth_scale),
                     None if inst is None else (lambda: decode_instances(inst, str(inst))))

    def fingerprint(self) -> str:
        """Identifies the sequence's content cheaply (file lists, sizes and mtimes of the lists) and
        how it is read (camera file, depth scale, re-stamping)."""
        h = hashlib.sha256(str(self.path.resolve()).encode())
        for name in ("rgb.txt", "depth.txt", *ASSOCIATION_FILES, "odometry.txt", "groundtruth.txt", "camera.json",
                     "world.json", "simulation.json"):
            p = self.path / name
            if p.exists():
                h.update(p.read_bytes())
        if self._digest:
            h.update(self._digest.encode())
        return h.hexdigest()[:16]


# Depth no RGB-D camera reads as a typical value: most of a scene nearer than this or farther than
# that means the depth PNGs' units are not what the depth scale says.
PLAUSIBLE_MEDIAN_DEPTH = (0.25, 20.0)  # metres
KNOWN_DEPTH_SCALES = {1000.0: "millimetres", 5000.0: "TUM's 5000 per metre"}  # the usual ones: RealSense and others, TUM


def depth_scale_hint(sequence: Sequence, samples: int = 5) -> str | None:
    """One line when the depth PNGs' scale is plainly wrong (the median valid depth of a few frames
    spread over the sequence below 0.25 m or beyond 20 m), naming the likely scale; else None.
    Only for readers with a depth scale (TUM folders and archives)."""
    scale = getattr(sequence, "depth_scale", None)
    if scale is None or len(sequence) == 0:
        return None
    picked = np.unique(np.linspace(0, len(sequence) - 1, min(samples, len(sequence))).round().astype(int))
    valid = [d[d > 0] for d in (sequence.frame(int(i)).depth() for i in picked)]
    pooled = np.concatenate(valid) if valid else np.zeros(0)
    if len(pooled) == 0:
        return None  # no depth at all is for the odometry and segmentation to report
    median = float(np.median(pooled))
    low, high = PLAUSIBLE_MEDIAN_DEPTH
    if low <= median <= high:
        return None
    units = median * scale  # the PNGs' own median value
    # The known scale that puts the median nearest a room's typical 1.5 m (on a log scale).
    likely = min(KNOWN_DEPTH_SCALES, key=lambda k: abs(np.log(units / k / 1.5)))
    if not low <= units / likely <= high:
        likely = float(round(units / 1.5))
    what = KNOWN_DEPTH_SCALES.get(likely, f"{likely:g} units per metre")
    return (f"{sequence.name}: depth looks like {what}: try --depth-scale {likely:g} (the median depth of "
            f"{len(picked)} frames is {median:.3g} m at {scale:g} per metre, {units / likely:.3g} m at {likely:g})")


def open_sequence(path: str | Path, camera_file: Path | None = None, topics: dict[str, str] | None = None,
                  depth_scale: float | None = None, restamp: float | None = None) -> Sequence:
    """Pick the reader for `path`: a TUM folder, a TUM .tgz / .tar.gz, or a ROS bag (.bag, ROS 2 folder, .mcap).

    depth_scale: the depth PNGs' units per metre (default: the camera file's, else 5000); restamp:
    stamp frame i at i / restamp seconds (TUM folders and archives whose stamps are unusable)."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such sequence (expected a TUM RGB-D folder, .tgz archive or ROS bag)")
    name = p.name.lower()
    if name.endswith((".tgz", ".tar.gz", ".tar")):
        from slam.tumarchive import TumArchive

        return TumArchive(p, camera_file, depth_scale, restamp)
    if name.endswith((".bag", ".mcap")) or (p.is_dir() and (p / "metadata.yaml").exists()):
        from slam.rosbag import BagSequence

        if depth_scale is not None or restamp is not None:
            # A bag's messages carry their own stamps and depth encoding (32FC1 metres or 16UC1 millimetres).
            flag = "--depth-scale" if depth_scale is not None else "--restamp"
            raise InputError(f"{p}: {flag} applies to TUM folders and archives, not to ROS bags")
        return BagSequence(p, camera_file, topics)
    if p.is_dir():
        return TumFolder(p, camera_file, depth_scale, restamp)
    raise InputError(f"{p}: unsupported sequence; expected a TUM RGB-D folder, a .tgz archive or a ROS bag")
