"""Wheel odometry: the standard odometry motion model (rot1, trans, rot2 with alpha1..alpha4)
plus a systematic part (wheel radius and wheelbase errors) that drifts in a way an estimator
cannot average away."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from slam.core.geometry import wrap_angle


@dataclass
class OdometryNoise:
    """Per frame, with (rot1, trans, rot2) the true motion (Thrun et al., Probabilistic Robotics, 5.4):

    rot1' = s_rot rot1 + N(0, alpha1 |rot1| + alpha2 trans)
    trans' = s_trans trans + N(0, alpha3 trans + alpha4 (|rot1| + |rot2|))
    rot2' = s_rot rot2 + N(0, alpha1 |rot2| + alpha2 trans)

    (sigmas, not variances, so the drift scales with the distance and not with the frame rate's
    square). s_trans = 1 + wheel_radius_error, s_rot = (1 + wheel_radius_error) / (1 + wheelbase_error).
    """

    alpha1: float = 0.05
    alpha2: float = 0.02
    alpha3: float = 0.05
    alpha4: float = 0.01
    wheel_radius_error: float = 0.01
    wheelbase_error: float = 0.03

    def as_dict(self) -> dict:
        return asdict(self)


def motion_decomposition(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    dx, dy = b[0] - a[0], b[1] - a[1]
    trans = float(np.hypot(dx, dy))
    rot1 = float(wrap_angle(np.arctan2(dy, dx) - a[2])) if trans > 1e-6 else 0.0
    # A unicycle never drives backwards here, but a real ground truth can: fold it forwards.
    if abs(rot1) > np.pi / 2:
        rot1, trans = float(wrap_angle(rot1 + np.pi)), -trans
    rot2 = float(wrap_angle(b[2] - a[2] - rot1))
    return rot1, trans, rot2


def noisy_odometry(poses: np.ndarray, noise: OdometryNoise, rng: np.random.Generator) -> np.ndarray:
    """Integrate noisy per-frame motions; the result starts at the first true pose."""
    s_trans = 1.0 + noise.wheel_radius_error
    s_rot = (1.0 + noise.wheel_radius_error) / (1.0 + noise.wheelbase_error)
    out = np.empty_like(poses)
    out[0] = poses[0]
    for i in range(1, len(poses)):
        rot1, trans, rot2 = motion_decomposition(poses[i - 1], poses[i])
        at = abs(trans)
        rot1 = s_rot * rot1 + rng.normal(0, noise.alpha1 * abs(rot1) + noise.alpha2 * at + 1e-12)
        trans = s_trans * trans + rng.normal(0, noise.alpha3 * at + noise.alpha4 * (abs(rot1) + abs(rot2)) + 1e-12)
        rot2 = s_rot * rot2 + rng.normal(0, noise.alpha1 * abs(rot2) + noise.alpha2 * at + 1e-12)
        x, y, th = out[i - 1]
        out[i] = (x + trans * np.cos(th + rot1), y + trans * np.sin(th + rot1), wrap_angle(th + rot1 + rot2))
    return out
