"""A sequence of RGB-D frames, whatever reads it (TUM folder, archive, ROS bag, the simulator): the
one protocol every source implements in full, so that no caller probes for an attribute."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np

from slam.core.camera import Camera
from slam.core.trajectory import TumTrajectory

DEPTH_SCALE = 5000.0  # depth PNG units per metre: TUM's (and the simulator's); RealSense and most others write 1000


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


class Sequence(Protocol):
    """What every data source offers the pipeline."""

    name: str
    path: Path | None  # where it was read from (None: made in memory), for run folders and output checks
    camera: Camera
    stamps: np.ndarray  # (N,) frame times
    odometry: np.ndarray | None  # (N,3) planar base poses from wheel odometry at the frame times
    odometry_source: str  # "wheel" or "none" (the pipeline then runs visual odometry)
    ground_truth: np.ndarray | None  # (N,3) planar base poses, nan where there is none
    ground_truth_camera: TumTrajectory | None  # the camera's recorded poses (the planarity check), where read
    world: dict | None  # simulated sequences: the world
    depth_scale: float | None  # the depth PNGs' units per metre (None: the reader decodes metres itself)
    warnings: list[str]  # what reading the sequence found worth saying (a run keeps them)
    # Whether frames may be read from several threads in any order (a file each): frames_ahead then
    # decodes ahead; an archive's or a bag's readers only move forward.
    concurrent_reads: bool

    def __len__(self) -> int: ...
    def frame(self, index: int) -> Frame: ...
    def fingerprint(self) -> str: ...
