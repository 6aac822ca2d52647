"""Data sources: `open_sequence(path)` gives a Sequence whatever the path holds.

Today: TUM-format folders (what `slamscope simulate` writes and what the TUM RGB-D benchmark
ships). Frames are read lazily, one at a time.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from slam.errors import InputError
from slam.fileio import read_file_list, read_json, read_tum_trajectory
from slam.geometry import base_poses_from_camera, interpolate_planar, yaw_poses
from slam.metrics import associate
from slam.types import FREIBURG1, FREIBURG2, FREIBURG3, Camera

DEPTH_SCALE = 5000.0
MAX_STAMP_DIFF = 0.02  # seconds, for rgb/depth/ground-truth association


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


def _decode(data: bytes | Path, flags: int) -> np.ndarray | None:
    if isinstance(data, Path):
        return cv2.imread(str(data), flags)
    return cv2.imdecode(np.frombuffer(data, np.uint8), flags)


def decode_rgb(data: bytes | Path, name: str) -> np.ndarray:
    img = _decode(data, cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{name}: cannot read the colour image (missing or not an image)")
    return np.ascontiguousarray(img[:, :, ::-1])


def decode_depth_png(data: bytes | Path, name: str) -> np.ndarray:
    img = _decode(data, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{name}: cannot read the depth image (missing or not an image)")
    if img.dtype != np.uint16 or img.ndim != 2:
        channels = 1 if img.ndim == 2 else img.shape[2]
        raise InputError(
            f"{name}: expected a 16-bit single-channel depth PNG (5000 per metre), found {img.dtype} with {channels} channel(s)"
        )
    return img.astype(np.float32) / DEPTH_SCALE


def decode_instances(data: bytes | Path, name: str) -> np.ndarray:
    img = _decode(data, cv2.IMREAD_UNCHANGED)
    if img is None or img.dtype != np.uint16 or img.ndim != 2:
        raise InputError(f"{name}: expected a 16-bit single-channel instance PNG")
    return img


def read_depth_png(path: Path) -> np.ndarray:
    return decode_depth_png(Path(path), str(path))


def camera_for(name: str, camera_file: Path | None = None) -> Camera:
    """A camera file (JSON like camera.json, or TUM's 'fx fy cx cy d0 d1 d2 d3 d4'), else the
    freiburg intrinsics the sequence's name says (freiburg2 when it says none)."""
    if camera_file is not None:
        return read_camera_file(camera_file)
    low = name.lower()
    if "freiburg1" in low or "fr1" in low:
        return FREIBURG1
    if "freiburg3" in low or "fr3" in low:
        return FREIBURG3
    return FREIBURG2


def read_camera_file(path: Path) -> Camera:
    path = Path(path)
    if path.suffix == ".json":
        d = read_json(path)
        try:
            return Camera.from_dict(d)
        except (KeyError, TypeError, ValueError):
            raise InputError(f"{path}: expected width, height, fx, fy, cx, cy (and distortion)") from None
    try:
        lines = [ln.split() for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
        values = [float(v) for v in lines[0]]
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except (IndexError, ValueError):
        raise InputError(f"{path}:1: expected 'fx fy cx cy [d0 d1 d2 d3 d4]'") from None
    if len(values) not in (4, 9):
        raise InputError(f"{path}:1: expected 4 or 9 numbers 'fx fy cx cy [d0 d1 d2 d3 d4]', found {len(values)}")
    return Camera(640, 480, *values[:4], tuple(values[4:]))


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


def _planar_at(path: Path, stamps: np.ndarray, what: str, camera_frame: bool, text: str | None = None) -> np.ndarray:
    """A TUM trajectory file as planar base poses at `stamps`, nan outside its time range."""
    traj = read_tum_trajectory(path, text)
    return planar_at(traj.stamps, traj.xyz, traj.quat, stamps, f"{path}: the {what}", camera_frame)


def planar_at(t: np.ndarray, xyz: np.ndarray, quat: np.ndarray, stamps: np.ndarray, what: str,
              camera_frame: bool) -> np.ndarray:
    """Poses (camera optical frame, or base frame) as planar base poses at `stamps`, nan outside their time range."""
    from slam.fileio import TumTrajectory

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


def associated_file_lists(rgb: Path, depth: Path, where: str | Path, rgb_text: str | None = None,
                          depth_text: str | None = None) -> tuple[np.ndarray, list[str], list[str]]:
    """rgb.txt and depth.txt (read from disk, or from `*_text`) associated within MAX_STAMP_DIFF: the
    frames' stamps (the colour images') and each frame's colour and depth file names."""
    rgb_stamps, rgb_names = read_file_list(rgb, rgb_text)
    depth_stamps, depth_names = read_file_list(depth, depth_text)
    i_rgb, i_depth = associate(rgb_stamps, depth_stamps, MAX_STAMP_DIFF)
    if len(i_rgb) == 0:
        raise InputError(f"{where}: no rgb.txt and depth.txt timestamps match within {MAX_STAMP_DIFF} s")
    return rgb_stamps[i_rgb], [rgb_names[i] for i in i_rgb], [depth_names[i] for i in i_depth]


class TumFolder:
    """A TUM RGB-D folder: rgb.txt, depth.txt, optional groundtruth.txt (camera frame),
    odometry.txt (base frame), camera.json, world.json and instances/ (simulated)."""

    def __init__(self, path: str | Path, camera_file: Path | None = None) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise InputError(f"{self.path}: sequence folder not found")
        self.name = self.path.name
        for required in ("rgb.txt", "depth.txt"):
            if not (self.path / required).is_file():
                raise InputError(f"{self.path}: no {required}; expected a TUM RGB-D folder (rgb.txt, depth.txt, rgb/, depth/)")
        self.stamps, rgb_names, depth_names = associated_file_lists(self.path / "rgb.txt", self.path / "depth.txt", self.path)
        self._rgb = [self.path / n for n in rgb_names]
        self._depth = [self.path / n for n in depth_names]
        instances = self.path / "instances"
        self._instances = [instances / p.name for p in self._depth] if instances.is_dir() else None
        own = self.path / "camera.json"
        self.camera = camera_for(self.name, camera_file or (own if own.exists() else None))
        self.world = read_json(self.path / "world.json") if (self.path / "world.json").exists() else None
        gt, odo = self.path / "groundtruth.txt", self.path / "odometry.txt"
        self.ground_truth = _planar_at(gt, self.stamps, "ground truth", camera_frame=True) if gt.exists() else None
        self.odometry = _planar_at(odo, self.stamps, "odometry", camera_frame=False) if odo.exists() else None
        self.odometry_source = "wheel" if self.odometry is not None else "none"
        acc = self.path / "accelerometer.txt"
        self.accelerometer = read_accelerometer(acc) if acc.exists() else None
        if self.odometry is not None and np.isnan(self.odometry).any():
            bad = int(np.argmax(np.isnan(self.odometry[:, 0])))
            raise InputError(
                f"{odo}: no odometry at frame {bad} (t = {self.stamps[bad]:.6f}); expected odometry covering every frame"
            )

    def __len__(self) -> int:
        return len(self.stamps)

    def frame(self, index: int) -> Frame:
        rgb, depth = self._rgb[index], self._depth[index]
        inst = self._instances[index] if self._instances else None
        return Frame(index, float(self.stamps[index]), str(self.path), lambda: decode_rgb(rgb, str(rgb)),
                     lambda: decode_depth_png(depth, str(depth)),
                     None if inst is None else (lambda: decode_instances(inst, str(inst))))

    def fingerprint(self) -> str:
        """Identifies the sequence's content cheaply (file lists, sizes and mtimes of the lists)."""
        h = hashlib.sha256(str(self.path.resolve()).encode())
        for name in ("rgb.txt", "depth.txt", "odometry.txt", "groundtruth.txt", "camera.json", "world.json", "simulation.json"):
            p = self.path / name
            if p.exists():
                h.update(p.read_bytes())
        return h.hexdigest()[:16]


def read_accelerometer(path: Path, text: str | None = None) -> np.ndarray:
    """TUM accelerometer.txt: (N,4) timestamp ax ay az (m/s^2, the Kinect's frame)."""
    rows = []
    for number, line in enumerate((Path(path).read_text() if text is None else text).splitlines(), start=1):
        if not line.strip() or line.startswith("#"):
            continue
        try:
            values = [float(v) for v in line.split()]
        except ValueError:
            raise InputError(f"{path}:{number}: expected 'timestamp ax ay az'") from None
        if len(values) != 4:
            raise InputError(f"{path}:{number}: expected 4 numbers 'timestamp ax ay az', found {len(values)}")
        rows.append(values)
    return np.array(rows).reshape(-1, 4)


def open_sequence(path: str | Path, camera_file: Path | None = None, topics: dict[str, str] | None = None) -> Sequence:
    """Pick the reader for `path`: a TUM folder, a TUM .tgz / .tar.gz, or a ROS bag (.bag, ROS 2 folder, .mcap)."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such sequence (expected a TUM RGB-D folder, .tgz archive or ROS bag)")
    name = p.name.lower()
    if name.endswith((".tgz", ".tar.gz", ".tar")):
        from slam.tumarchive import TumArchive

        return TumArchive(p, camera_file)
    if name.endswith((".bag", ".mcap")) or (p.is_dir() and (p / "metadata.yaml").exists()):
        from slam.rosbag import BagSequence

        return BagSequence(p, camera_file, topics)
    if p.is_dir():
        return TumFolder(p, camera_file)
    raise InputError(f"{p}: unsupported sequence; expected a TUM RGB-D folder, a .tgz archive or a ROS bag")
