"""Frames and transforms: planar poses, SE(3) from TUM quaternions, the base-to-camera mount.

Conventions (README, "Frames and conventions"): world z up; base x forward, y left, z up; camera optical frame
z forward, x right, y down. Quaternions are TUM's order (qx, qy, qz, qw).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Base-to-camera mount, used everywhere a camera pose and a base pose meet.
# The Kinect sits MOUNT_FORWARD metres ahead of the base origin, MOUNT_HEIGHT above the floor,
# level, looking along the base's x axis. The height matches the TUM freiburg2 pioneer
# ground truth (camera at z ~ 0.59 m); the planar conversion ignores height and tilt.
MOUNT_FORWARD = 0.10
MOUNT_HEIGHT = 0.59
# Columns are the camera axes expressed in the base frame: x_cam = -y_base, y_cam = -z_base,
# z_cam = x_base.
R_BASE_CAM = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to (-pi, pi]."""
    w = np.mod(np.asarray(a) + np.pi, 2.0 * np.pi) - np.pi
    w = np.where(w <= -np.pi, w + 2.0 * np.pi, w)
    return float(w) if np.ndim(w) == 0 else w


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(N,4) quaternions (qx, qy, qz, qw) to (N,3,3) rotation matrices (normalised first)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - z * w)
    r[..., 0, 2] = 2 * (x * z + y * w)
    r[..., 1, 0] = 2 * (x * y + z * w)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - x * w)
    r[..., 2, 0] = 2 * (x * z - y * w)
    r[..., 2, 1] = 2 * (y * z + x * w)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def matrix_to_quat(r: np.ndarray) -> np.ndarray:
    """(N,3,3) rotation matrices to (N,4) quaternions (qx, qy, qz, qw), qw >= 0."""
    r = np.asarray(r, dtype=float)
    flat = r.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for i, m in enumerate(flat):
        tr = m[0, 0] + m[1, 1] + m[2, 2]
        if tr > 0:
            s = np.sqrt(tr + 1.0) * 2
            w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
        elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
            s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
            w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
        elif m[1, 1] > m[2, 2]:
            s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
            w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
        else:
            s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
            w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
        q = np.array([x, y, z, w])
        out[i] = -q if w < 0 else q
    return out.reshape(r.shape[:-2] + (4,))


def yaw_quat(theta: np.ndarray) -> np.ndarray:
    """(N,) yaw angles to (N,4) quaternions about z."""
    theta = np.asarray(theta, dtype=float)
    q = np.zeros(theta.shape + (4,))
    q[..., 2] = np.sin(theta / 2)
    q[..., 3] = np.cos(theta / 2)
    return q


def planar_to_matrix(pose: np.ndarray) -> np.ndarray:
    """(N,3) planar poses (x, y, theta) to (N,4,4) SE(3) matrices in the plane z = 0."""
    pose = np.atleast_2d(np.asarray(pose, dtype=float))
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    t = np.tile(np.eye(4), (len(pose), 1, 1))
    t[:, 0, 0], t[:, 0, 1], t[:, 1, 0], t[:, 1, 1] = c, -s, s, c
    t[:, 0, 3], t[:, 1, 3] = pose[:, 0], pose[:, 1]
    return t


def base_to_camera_matrix() -> np.ndarray:
    """4x4 pose of the camera optical frame in the base frame (the mount)."""
    t = np.eye(4)
    t[:3, :3] = R_BASE_CAM
    t[:3, 3] = [MOUNT_FORWARD, 0.0, MOUNT_HEIGHT]
    return t


def camera_poses_from_base(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Planar base poses (N,3) to camera optical-frame poses: positions (N,3), quats (N,4)."""
    t_world_cam = planar_to_matrix(pose) @ base_to_camera_matrix()
    return t_world_cam[:, :3, 3], matrix_to_quat(t_world_cam[:, :3, :3])


def base_poses_from_camera(xyz: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """Camera optical-frame poses in the world to planar base poses (N,3).

    The camera's optical axis, projected onto the floor, gives theta (this absorbs the
    Kinect's small tilt); the base origin is MOUNT_FORWARD behind the camera along it.
    """
    r = quat_to_matrix(quat)
    axis = r[:, :, 2]  # optical z axis in the world
    theta = np.arctan2(axis[:, 1], axis[:, 0])
    x = xyz[:, 0] - MOUNT_FORWARD * np.cos(theta)
    y = xyz[:, 1] - MOUNT_FORWARD * np.sin(theta)
    return np.stack([x, y, theta], axis=1)


def yaw_poses(xyz: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """Poses already in the base frame (e.g. odometry) to planar (x, y, yaw)."""
    r = quat_to_matrix(quat)
    return np.column_stack([xyz[:, 0], xyz[:, 1], np.arctan2(r[:, 1, 0], r[:, 0, 0])])


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Planar pose composition a * b, row-wise."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    return np.stack(
        [a[:, 0] + c * b[:, 0] - s * b[:, 1], a[:, 1] + s * b[:, 0] + c * b[:, 1], wrap_angle(a[:, 2] + b[:, 2])],
        axis=1,
    )


def compose_one(a: np.ndarray | tuple[float, float, float], b: tuple[float, float, float]) -> tuple[float, float, float]:
    """compose(a, b)[0] for one pair of poses, as the very same float64 operations in the same order
    (numpy's own cos, sin and mod on scalars): bit for bit its result, without its arrays (the
    incremental solve predicts every frame with it)."""
    c, s = np.cos(a[2]), np.sin(a[2])
    w = np.mod((a[2] + b[2]) + np.pi, 2.0 * np.pi) - np.pi
    if w <= -np.pi:
        w = w + 2.0 * np.pi
    return (a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], w)


def between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Planar relative pose a^-1 * b, row-wise."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    c, s = np.cos(a[:, 2]), np.sin(a[:, 2])
    dx, dy = b[:, 0] - a[:, 0], b[:, 1] - a[:, 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[:, 2] - a[:, 2])], axis=1)


def interpolate_planar(stamps: np.ndarray, pose: np.ndarray, query: np.ndarray) -> np.ndarray:
    """Linear interpolation of planar poses (theta unwrapped first) at query stamps."""
    theta = np.unwrap(pose[:, 2])
    out = np.stack(
        [np.interp(query, stamps, pose[:, 0]), np.interp(query, stamps, pose[:, 1]), np.interp(query, stamps, theta)],
        axis=1,
    )
    out[:, 2] = wrap_angle(out[:, 2])
    return out


# The planar robot model (camera at a fixed height, level) is taken to hold while the camera stays
# within these of it; a handheld capture goes well beyond.
PLANAR_HEIGHT_TOLERANCE = 0.3  # metres off the camera's mean height
PLANAR_TILT_TOLERANCE = 20.0  # degrees of pitch or roll


@dataclass
class Planarity:
    """How far a camera's poses (optical frame in a z-up world) stray from the planar model."""

    height_offset: float  # metres: the largest distance from the mean height
    pitch: float  # degrees: the largest elevation of the optical axis, up or down
    roll: float  # degrees: the largest tilt of the image's x axis

    @property
    def holds(self) -> bool:
        return (self.height_offset <= PLANAR_HEIGHT_TOLERANCE and self.pitch <= PLANAR_TILT_TOLERANCE
                and self.roll <= PLANAR_TILT_TOLERANCE)

    def as_dict(self) -> dict:
        return {"height_offset_max_m": round(self.height_offset, 4), "pitch_max_deg": round(self.pitch, 2),
                "roll_max_deg": round(self.roll, 2), "planar": self.holds}


def planarity(xyz: np.ndarray, quat: np.ndarray) -> Planarity:
    """Planarity of camera optical-frame poses (N,3 positions, N,4 quaternions) in a z-up world."""
    r = quat_to_matrix(quat)
    # Optical axis (column 2) and image x axis (column 0) in the world: their z parts are the sines
    # of pitch and roll; both are 0 for the level mount.
    pitch = np.degrees(np.arcsin(np.clip(r[:, 2, 2], -1, 1)))
    roll = np.degrees(np.arcsin(np.clip(r[:, 2, 0], -1, 1)))
    z = xyz[:, 2]
    return Planarity(float(np.max(np.abs(z - z.mean()))), float(np.max(np.abs(pitch))), float(np.max(np.abs(roll))))
