"""The one trajectory type (as evo's core/trajectory.py): TUM's stamps, positions and quaternions."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from slam.core.geometry import yaw_quat
from slam.core.types import FrameRecord


@dataclass
class TumTrajectory:
    """A TUM-format trajectory: stamps (N,), positions (N,3), quaternions (N,4) as qx qy qz qw."""

    stamps: np.ndarray
    xyz: np.ndarray
    quat: np.ndarray

    def __len__(self) -> int:
        return len(self.stamps)


def planar_tum(stamps: np.ndarray, poses: np.ndarray) -> TumTrajectory:
    """Planar base poses (x, y, theta) as a TUM trajectory at z = 0."""
    return TumTrajectory(stamps, np.column_stack([poses[:, :2], np.zeros(len(poses))]), yaw_quat(poses[:, 2]))


def ground_truth_tum(records: Sequence[FrameRecord]) -> TumTrajectory | None:
    """The ground truth at the frames that have one (base frame, z = 0), or None."""
    rows = [(r.stamp, r.ground_truth) for r in records if r.ground_truth is not None]
    if not rows:
        return None
    return planar_tum(np.array([t for t, _ in rows]), np.array([g for _, g in rows]))
