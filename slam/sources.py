"""Data sources: `open_sequence(path)` gives a Sequence whatever the path holds.

Today: TUM-format folders (what `slamscope simulate` writes and what the TUM RGB-D benchmark
ships). Frames are read lazily, one at a time.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

from slam.errors import InputError
from slam.fileio import read_file_list, read_json, read_tum_trajectory
from slam.geometry import base_poses_from_camera, interpolate_planar, quat_to_matrix
from slam.metrics import associate
from slam.types import FREIBURG2, Camera

DEPTH_SCALE = 5000.0
MAX_STAMP_DIFF = 0.02  # seconds, for rgb/depth/ground-truth association


@dataclass
class Frame:
    """One RGB-D frame; images are read on first use."""

    index: int
    stamp: float
    rgb_path: Path
    depth_path: Path
    instances_path: Path | None = None

    def rgb(self) -> np.ndarray:
        """(H,W,3) uint8, RGB order."""
        img = cv2.imread(str(self.rgb_path), cv2.IMREAD_COLOR)
        if img is None:
            raise InputError(f"{self.rgb_path}: cannot read the colour image (missing or not an image)")
        return img[:, :, ::-1]

    def depth(self) -> np.ndarray:
        """(H,W) float32 metres, 0 = no reading."""
        return read_depth_png(self.depth_path)

    def instances(self) -> np.ndarray | None:
        """(H,W) uint16 object ids of a simulated sequence (0 = walls and floor), else None."""
        if self.instances_path is None:
            return None
        img = cv2.imread(str(self.instances_path), cv2.IMREAD_UNCHANGED)
        if img is None or img.dtype != np.uint16 or img.ndim != 2:
            raise InputError(f"{self.instances_path}: expected a 16-bit single-channel instance PNG")
        return img


def read_depth_png(path: Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path}: cannot read the depth image (missing or not an image)")
    if img.dtype != np.uint16 or img.ndim != 2:
        channels = 1 if img.ndim == 2 else img.shape[2]
        raise InputError(
            f"{path}: expected a 16-bit single-channel depth PNG (5000 per metre), found {img.dtype} with {channels} channel(s)"
        )
    return img.astype(np.float32) / DEPTH_SCALE


class Sequence(Protocol):
    """What every data source offers the pipeline."""

    name: str
    camera: Camera
    stamps: np.ndarray  # (N,) frame times
    odometry: np.ndarray | None  # (N,3) planar base poses from wheel odometry at the frame times
    ground_truth: np.ndarray | None  # (N,3) planar base poses, nan where there is none
    world: dict | None  # simulated sequences: the world

    def __len__(self) -> int: ...
    def frame(self, index: int) -> Frame: ...
    def fingerprint(self) -> str: ...


def _planar_at(path: Path, stamps: np.ndarray, what: str, camera_frame: bool) -> np.ndarray:
    """A TUM trajectory file as planar base poses at `stamps`, nan outside its time range."""
    traj = read_tum_trajectory(path)
    planar = base_poses_from_camera(traj.xyz, traj.quat) if camera_frame else _yaw_poses(traj.xyz, traj.quat)
    out = interpolate_planar(traj.stamps, planar, stamps)
    outside = (stamps < traj.stamps[0] - MAX_STAMP_DIFF) | (stamps > traj.stamps[-1] + MAX_STAMP_DIFF)
    out[outside] = np.nan
    if outside.all():
        raise InputError(f"{path}: the {what} does not overlap the frames' timestamps "
                         f"({traj.stamps[0]:.3f}-{traj.stamps[-1]:.3f} vs {stamps[0]:.3f}-{stamps[-1]:.3f})")
    return out


def _yaw_poses(xyz: np.ndarray, quat: np.ndarray) -> np.ndarray:
    r = quat_to_matrix(quat)
    return np.column_stack([xyz[:, 0], xyz[:, 1], np.arctan2(r[:, 1, 0], r[:, 0, 0])])


class TumFolder:
    """A TUM RGB-D folder: rgb.txt, depth.txt, optional groundtruth.txt (camera frame),
    odometry.txt (base frame), camera.json, world.json and instances/ (simulated)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise InputError(f"{self.path}: sequence folder not found")
        self.name = self.path.name
        for required in ("rgb.txt", "depth.txt"):
            if not (self.path / required).is_file():
                raise InputError(f"{self.path}: no {required}; expected a TUM RGB-D folder (rgb.txt, depth.txt, rgb/, depth/)")
        rgb_stamps, rgb_names = read_file_list(self.path / "rgb.txt")
        depth_stamps, depth_names = read_file_list(self.path / "depth.txt")
        i_rgb, i_depth = associate(rgb_stamps, depth_stamps, MAX_STAMP_DIFF)
        if len(i_rgb) == 0:
            raise InputError(f"{self.path}: no rgb.txt and depth.txt timestamps match within {MAX_STAMP_DIFF} s")
        self.stamps = rgb_stamps[i_rgb]
        self._rgb = [self.path / rgb_names[i] for i in i_rgb]
        self._depth = [self.path / depth_names[i] for i in i_depth]
        instances = self.path / "instances"
        self._instances = [instances / p.name for p in self._depth] if instances.is_dir() else None
        camera_file = self.path / "camera.json"
        self.camera = Camera.from_dict(read_json(camera_file)) if camera_file.exists() else FREIBURG2
        self.world = read_json(self.path / "world.json") if (self.path / "world.json").exists() else None
        gt, odo = self.path / "groundtruth.txt", self.path / "odometry.txt"
        self.ground_truth = _planar_at(gt, self.stamps, "ground truth", camera_frame=True) if gt.exists() else None
        self.odometry = _planar_at(odo, self.stamps, "odometry", camera_frame=False) if odo.exists() else None
        if self.odometry is not None and np.isnan(self.odometry).any():
            bad = int(np.argmax(np.isnan(self.odometry[:, 0])))
            raise InputError(
                f"{odo}: no odometry at frame {bad} (t = {self.stamps[bad]:.6f}); expected odometry covering every frame"
            )

    def __len__(self) -> int:
        return len(self.stamps)

    def frame(self, index: int) -> Frame:
        inst = self._instances[index] if self._instances else None
        return Frame(index, float(self.stamps[index]), self._rgb[index], self._depth[index], inst)

    def fingerprint(self) -> str:
        """Identifies the sequence's content cheaply (file lists, sizes and mtimes of the lists)."""
        h = hashlib.sha256(str(self.path.resolve()).encode())
        for name in ("rgb.txt", "depth.txt", "odometry.txt", "world.json", "simulation.json"):
            p = self.path / name
            if p.exists():
                h.update(p.read_bytes())
        return h.hexdigest()[:16]


def open_sequence(path: str | Path) -> Sequence:
    """Pick the reader for `path` (a TUM-format folder today)."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such sequence (expected a TUM RGB-D folder)")
    if p.is_dir():
        return TumFolder(p)
    raise InputError(f"{p}: unsupported sequence; expected a TUM RGB-D folder")
