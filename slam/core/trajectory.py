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


# What a ground robot's trajectory can be (slamscope's models and back-end assume one): positions
# within MAX_EXTENT metres of the origin, moving at most MAX_SPEED (and STEP_SLACK metres of noise) between poses.
MAX_EXTENT, MAX_SPEED, STEP_SLACK = 1e5, 10.0, 0.1


def ground_robot_problem(stamps: np.ndarray, xy: np.ndarray) -> str | None:
    """Why positions (N,2) at `stamps` cannot be a ground robot's trajectory (not finite, beyond 100 km,
    faster than 10 m/s), naming the first pose at fault; None where they can."""
    bad = ~np.isfinite(xy).all(axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        return f"pose {k} (t = {stamps[k]:.6f}) is not finite"
    far = np.abs(xy).max(axis=1, initial=0.0) > MAX_EXTENT
    if far.any():
        k = int(np.argmax(far))
        return f"pose {k} (t = {stamps[k]:.6f}) lies {np.abs(xy[k]).max():.3g} m from the origin; expected positions within " \
               f"{MAX_EXTENT / 1e3:g} km"
    step, dt = np.linalg.norm(np.diff(xy, axis=0), axis=1), np.diff(stamps)
    fast = step > MAX_SPEED * np.maximum(dt, 0.0) + STEP_SLACK
    if fast.any():
        k = int(np.argmax(fast)) + 1
        return (f"pose {k} (t = {stamps[k]:.6f}) is {step[k - 1]:.3g} m from the one before, {dt[k - 1]:.3g} s later; "
                f"expected a ground robot's trajectory (at most {MAX_SPEED:g} m/s)")
    return None
