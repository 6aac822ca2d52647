"""Trajectories for the simulator: a Pioneer-like unicycle following seeded waypoints, or a
real TUM ground truth turned into the base frame and resampled at the camera's rate."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slam.core.errors import InputError
from slam.core.geometry import base_poses_from_camera, interpolate_planar, wrap_angle
from slam.io.formats import read_tum_trajectory
from slam.sim.world import World

CAMERA_RATE = 30.0
TRAJECTORY_KINDS = ("loop", "random")


def follow_waypoints(waypoints: np.ndarray, frames: int, rng: np.random.Generator, rate: float = CAMERA_RATE,
                     speed_range: tuple[float, float] = (0.2, 0.5), max_turn_rate: float = 0.8,
                     cyclic: bool = True) -> np.ndarray:
    """Unicycle (v, omega) steering to each waypoint in turn; returns (frames, 3) poses.

    The speed is drawn per segment from speed_range (Pioneer-like, m/s); it slows in turns.
    """
    dt = 1.0 / rate
    start, nxt = waypoints[0], waypoints[1 % len(waypoints)]
    pose = np.array([start[0], start[1], np.arctan2(nxt[1] - start[1], nxt[0] - start[0])])
    target, speed = 1 % len(waypoints), rng.uniform(*speed_range)
    out = np.empty((frames, 3))
    for i in range(frames):
        out[i] = pose
        goal = waypoints[target]
        dx, dy = goal[0] - pose[0], goal[1] - pose[1]
        if np.hypot(dx, dy) < 0.35:
            target += 1
            if target >= len(waypoints):
                if not cyclic:
                    out[i:] = pose
                    return out
                target = 0
            speed = rng.uniform(*speed_range)
            goal = waypoints[target]
            dx, dy = goal[0] - pose[0], goal[1] - pose[1]
        heading_error = wrap_angle(np.arctan2(dy, dx) - pose[2])
        omega = np.clip(2.0 * heading_error, -max_turn_rate, max_turn_rate)
        v = speed * max(0.0, np.cos(heading_error)) ** 2
        pose = pose + np.array([v * np.cos(pose[2]) * dt, v * np.sin(pose[2]) * dt, omega * dt])
        pose[2] = wrap_angle(pose[2])
    return out


def loop_trajectory(world: World, frames: int, seed: int) -> np.ndarray:
    """Laps of the world's 'loop' route, with seeded jitter, start corner and direction."""
    if not world.routes or "loop" not in world.routes:
        raise InputError(f"world {world.name!r} has no 'loop' route; use --trajectory random")
    rng = np.random.default_rng(seed)
    waypoints = np.array(world.routes["loop"], dtype=float)
    waypoints += rng.normal(0.0, 0.15, waypoints.shape)
    waypoints = np.roll(waypoints, -int(rng.integers(len(waypoints))), axis=0)
    if rng.random() < 0.5:
        waypoints = waypoints[::-1]
    return follow_waypoints(waypoints, frames, rng)


def random_trajectory(world: World, frames: int, seed: int, clearance: float = 0.8) -> np.ndarray:
    """Seeded waypoints in free space; each leg keeps `clearance` from objects and walls."""
    rng = np.random.default_rng(seed)
    xmin, ymin, xmax, ymax = world.bounds

    def free(points: np.ndarray) -> bool:
        return bool(np.all(world.clearance(points) >= clearance))

    waypoints: list[np.ndarray] = []
    while len(waypoints) < 2000 and (not waypoints or len(waypoints) < frames // 60 + 3):
        p = rng.uniform((xmin, ymin), (xmax, ymax))
        if not free(p[None]):
            continue
        if waypoints:
            leg = np.linspace(waypoints[-1], p, 40)
            if not free(leg) or np.linalg.norm(p - waypoints[-1]) < 1.0:
                continue
        waypoints.append(p)
    return follow_waypoints(np.array(waypoints), frames, rng, cyclic=False)


def trajectory_from_tum(path: str | Path, rate: float = CAMERA_RATE) -> tuple[np.ndarray, np.ndarray]:
    """A TUM ground truth (Kinect optical frame in the mocap world) as base poses at `rate` Hz.

    Returns (stamps, poses); the base pose comes from slam.geometry.base_poses_from_camera,
    gaps in the ground truth are bridged by linear interpolation.
    """
    traj = read_tum_trajectory(path)
    if len(traj) < 2:
        raise InputError(f"{path}: expected at least 2 poses to resample, found {len(traj)}")
    base = base_poses_from_camera(traj.xyz, traj.quat)
    stamps = np.arange(traj.stamps[0], traj.stamps[-1], 1.0 / rate)
    return stamps, interpolate_planar(traj.stamps, base, stamps)
