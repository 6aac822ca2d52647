"""Wheel odometry: the standard odometry motion model (rot1, trans, rot2 with alpha1..alpha4)
plus a systematic part (wheel radius and wheelbase errors) that drifts in a way an estimator
cannot average away, and, off by default, error sources that no constant calibration of the
motions can model (issue 19 section 4): a wheel radius that drifts with the distance driven,
slippery floor patches, and turns over-counted in proportion to their rate."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from slam.core.geometry import wrap_angle

# The rate at which `turn_skid` over-counts a turn by its own size: radians of turn in one frame
# (0.02 rad a frame is 0.6 rad/s at the simulator's 30 Hz; its random drives turn at up to 0.8 rad/s).
SKID_TURN = 0.02


@dataclass
class OdometryNoise:
    """Per frame, with (rot1, trans, rot2) the true motion (Thrun et al., Probabilistic Robotics, 5.4):

    rot1' = s_rot rot1 + N(0, alpha1 |rot1| + alpha2 trans)
    trans' = s_trans trans + N(0, alpha3 trans + alpha4 (|rot1| + |rot2|))
    rot2' = s_rot rot2 + N(0, alpha1 |rot2| + alpha2 trans)

    (sigmas, not variances, so the drift scales with the distance and not with the frame rate's
    square). s_trans = 1 + wheel_radius_error, s_rot = (1 + wheel_radius_error) / (1 + wheelbase_error).

    The error sources below are off at their defaults (and then left out of the settings' record,
    so that every earlier simulation is the same, bit for bit). Each has state or is non-linear, so
    a constant affine calibration of the motions cannot undo it:
    * `radius_drift`: the wheel radius error grows by this much over the drive, as a tyre warms
      or a load settles: wheel_radius_error + radius_drift (1 - exp(-distance / drift_distance)),
      the distance driven so far in metres (the state).
    * `slip_patches` patches of slippery floor, each `slip_radius` metres round, centred on points
      of the drive drawn from the simulation's seed: while the robot is on one, its wheels spin
      `slip` more than it moves (trans' gains slip trans), frame after frame; the odometry cannot
      see the floor.
    * `turn_skid`: turns over-counted in proportion to their rate: rot' gains
      turn_skid |rot| / SKID_TURN of itself (a non-linear error)."""

    alpha1: float = 0.05
    alpha2: float = 0.02
    alpha3: float = 0.05
    alpha4: float = 0.01
    wheel_radius_error: float = 0.01
    wheelbase_error: float = 0.03
    radius_drift: float = 0.0
    drift_distance: float = 20.0
    slip_patches: int = 0
    slip: float = 0.3
    slip_radius: float = 0.6
    turn_skid: float = 0.0

    # Each error source's switch, and the parameters that mean something only while it is on.
    SOURCES = {"radius_drift": ("drift_distance",), "slip_patches": ("slip", "slip_radius"), "turn_skid": ()}

    def as_dict(self) -> dict:
        """The settings as a simulation records them: an error source that is off, with its parameters,
        left out (so a simulation without them records what it always has)."""
        record = asdict(self)
        for switch, parameters in self.SOURCES.items():
            if not record[switch]:
                for key in (switch, *parameters):
                    del record[key]
        return record

    @property
    def stateful(self) -> bool:
        """Whether any of the error sources beyond the constant calibration is on."""
        return any(getattr(self, switch) for switch in self.SOURCES)


def motion_decomposition(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    dx, dy = b[0] - a[0], b[1] - a[1]
    trans = float(np.hypot(dx, dy))
    rot1 = float(wrap_angle(np.arctan2(dy, dx) - a[2])) if trans > 1e-6 else 0.0
    # A unicycle never drives backwards here, but a real ground truth can: fold it forwards.
    if abs(rot1) > np.pi / 2:
        rot1, trans = float(wrap_angle(rot1 + np.pi)), -trans
    rot2 = float(wrap_angle(b[2] - a[2] - rot1))
    return rot1, trans, rot2


def wheel_scales(noise: OdometryNoise) -> tuple[float, float]:
    """(s_trans, s_rot): how the wheels' constant errors scale every measured distance and turn (a
    wheel radius error the distance, a wheelbase error the turns); their inverse is the wheels' true
    calibration."""
    return 1.0 + noise.wheel_radius_error, (1.0 + noise.wheel_radius_error) / (1.0 + noise.wheelbase_error)


def true_calibration(record: object) -> dict | None:
    """The scales of distance and turns that undo a simulated robot's wheels (wheel_scales' inverse),
    from a simulation's record of its odometry noise (simulation.json's "odometry_noise"; a parameter
    it leaves out at its default): None where its wheels' error is not one constant scale (an error
    source is on) or the record does not say (not an object of numbers, or a scale that is not above 0)."""
    if not isinstance(record, dict):
        return None
    defaults = OdometryNoise()
    values = {f.name: record.get(f.name, getattr(defaults, f.name)) for f in fields(OdometryNoise)}
    if not all(isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in values.values()):
        return None
    noise = OdometryNoise(**values)
    if noise.stateful or not (noise.wheel_radius_error > -1 and noise.wheelbase_error > -1):
        return None
    s_trans, s_rot = wheel_scales(noise)
    return {"distance_scale": 1.0 / s_trans, "turn_scale": 1.0 / s_rot}


def noisy_odometry(poses: np.ndarray, noise: OdometryNoise, rng: np.random.Generator) -> np.ndarray:
    """Integrate noisy per-frame motions; the result starts at the first true pose."""
    if noise.stateful:
        return _stateful_odometry(poses, noise, rng)
    s_trans, s_rot = wheel_scales(noise)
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


def slip_patch_centres(poses: np.ndarray, noise: OdometryNoise, rng: np.random.Generator) -> np.ndarray:
    """(slip_patches, 2) centres of the slippery patches: points of the drive itself, so that it
    crosses each (drawn from `rng`, the simulation's own stream for the floor)."""
    if not noise.slip_patches:
        return np.zeros((0, 2))
    return poses[rng.choice(len(poses), size=noise.slip_patches, replace=len(poses) < noise.slip_patches), :2]


def _stateful_odometry(poses: np.ndarray, noise: OdometryNoise, rng: np.random.Generator) -> np.ndarray:
    """noisy_odometry with the error sources beyond the constant calibration (OdometryNoise's
    docstring). The patches are drawn from a stream spawned from `rng` (spawning draws nothing: the
    motion noise keeps its draws)."""
    patches = slip_patch_centres(poses, noise, rng.spawn(1)[0])
    out = np.empty_like(poses)
    out[0] = poses[0]
    driven = 0.0
    for i in range(1, len(poses)):
        rot1, trans, rot2 = motion_decomposition(poses[i - 1], poses[i])
        at = abs(trans)
        radius = noise.wheel_radius_error
        if noise.radius_drift:
            radius += noise.radius_drift * (1.0 - math.exp(-driven / noise.drift_distance))
        driven += at
        s_trans, s_rot = 1.0 + radius, (1.0 + radius) / (1.0 + noise.wheelbase_error)
        if len(patches) and np.min(np.hypot(*(patches - poses[i, :2]).T)) < noise.slip_radius:
            s_trans *= 1.0 + noise.slip
        skid1 = 1.0 + noise.turn_skid * abs(rot1) / SKID_TURN
        skid2 = 1.0 + noise.turn_skid * abs(rot2) / SKID_TURN
        rot1 = s_rot * skid1 * rot1 + rng.normal(0, noise.alpha1 * abs(rot1) + noise.alpha2 * at + 1e-12)
        trans = s_trans * trans + rng.normal(0, noise.alpha3 * at + noise.alpha4 * (abs(rot1) + abs(rot2)) + 1e-12)
        rot2 = s_rot * skid2 * rot2 + rng.normal(0, noise.alpha1 * abs(rot2) + noise.alpha2 * at + 1e-12)
        x, y, th = out[i - 1]
        out[i] = (x + trans * np.cos(th + rot1), y + trans * np.sin(th + rot1), wrap_angle(th + rot1 + rot2))
    return out
