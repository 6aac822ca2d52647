"""The simulator's error sources beyond a constant calibration (slam.sim.odometry, issue 19 section
4): off by default and then the odometry and its record are what they always were; each seeded, and
each doing what it says (a drift that grows with the distance, slip on patches only, turns
over-counted by their rate)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from model.windows import motions
from slam.sim.odometry import OdometryNoise, noisy_odometry, slip_patch_centres
from slam.sim.simulate import SimulationSettings
from slam.sim.trajectory import random_trajectory
from slam.sim.world import load_world


@pytest.fixture(scope="module")
def drive() -> np.ndarray:
    return random_trajectory(load_world("paper-room"), 1500, 5)


def odometry(poses: np.ndarray, noise: OdometryNoise, seed: int = 2) -> np.ndarray:
    return noisy_odometry(poses, noise, np.random.default_rng([seed, 2]))


def quiet(**sources: float) -> OdometryNoise:
    """No random part, no constant calibration error: only the named error sources."""
    return OdometryNoise(alpha1=0, alpha2=0, alpha3=0, alpha4=0, wheel_radius_error=0, wheelbase_error=0, **sources)


def test_off_by_default_and_left_out_of_the_record(drive: np.ndarray) -> None:
    default = OdometryNoise()
    assert not default.stateful
    assert set(default.as_dict()) == {"alpha1", "alpha2", "alpha3", "alpha4", "wheel_radius_error", "wheelbase_error"}
    assert set(SimulationSettings().as_dict()["odometry_noise"]) == set(default.as_dict())
    # A source set to its off value is the default odometry, bit for bit.
    assert np.array_equal(odometry(drive, default), odometry(drive, replace(default, slip=0.9, drift_distance=3.0)))
    on = replace(default, radius_drift=0.05)
    assert on.stateful and on.as_dict()["radius_drift"] == 0.05 and "slip" not in on.as_dict()


def test_each_source_is_seeded(drive: np.ndarray) -> None:
    noise = replace(OdometryNoise(), radius_drift=0.05, slip_patches=4, turn_skid=0.2)
    assert np.array_equal(odometry(drive, noise), odometry(drive, noise))
    assert not np.array_equal(odometry(drive, noise, 1), odometry(drive, noise, 2))


def test_the_radius_drifts_with_the_distance_driven(drive: np.ndarray) -> None:
    out = odometry(drive, quiet(radius_drift=0.1, drift_distance=5.0))
    true, measured = motions(drive)[1:], motions(out)[1:]
    ratio = np.hypot(*measured[:, :2].T) / np.maximum(np.hypot(*true[:, :2].T), 1e-9)
    moving = np.hypot(*true[:, :2].T) > 1e-3
    driven = np.concatenate([[0.0], np.cumsum(np.hypot(*true[:, :2].T))[:-1]])  # before each frame's motion
    assert np.allclose(ratio[moving], (1 + 0.1 * (1 - np.exp(-driven / 5.0)))[moving], atol=1e-6)
    assert ratio[moving][:20].mean() < 1.01 < 1.05 < ratio[moving][-20:].mean()


def test_slip_is_on_the_patches_only(drive: np.ndarray) -> None:
    noise = quiet(slip_patches=5, slip=0.3, slip_radius=0.6)
    out = odometry(drive, noise)
    centres = slip_patch_centres(drive, noise, np.random.default_rng([2, 2]).spawn(1)[0])
    on_patch = np.array([np.min(np.hypot(*(centres - p[:2]).T)) < 0.6 for p in drive[1:]])
    true, measured = motions(drive)[1:], motions(out)[1:]
    gain = np.hypot(*measured[:, :2].T) / np.maximum(np.hypot(*true[:, :2].T), 1e-9)
    moving = np.hypot(*true[:, :2].T) > 1e-3
    assert on_patch.any() and (~on_patch).any()
    assert np.allclose(gain[moving & on_patch], 1.3, atol=1e-6) and np.allclose(gain[moving & ~on_patch], 1.0, atol=1e-6)
    assert np.allclose(measured[:, 2], true[:, 2], atol=1e-9)  # the turns as they are


def test_turns_are_over_counted_by_their_rate(drive: np.ndarray) -> None:
    out = odometry(drive, quiet(turn_skid=0.5))
    true, measured = motions(drive)[1:, 2], motions(out)[1:, 2]
    sharp, gentle = np.abs(true) > 0.02, (np.abs(true) > 1e-3) & (np.abs(true) < 0.01)
    assert sharp.any() and gentle.any()
    # Not a constant scale: sharper turns gain more of themselves (a linear calibration cannot fit both).
    assert (measured[sharp] / true[sharp]).mean() > (measured[gentle] / true[gentle]).mean() + 0.1
