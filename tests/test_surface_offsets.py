"""The surface offsets of self-calibration (slam.backend.calibration.surface_offset_factor, issue 19 §2):
the factor's derivatives, and on a drive whose every range is its object's near side, the offsets found
and the wheels' distance scale freed of them."""

from __future__ import annotations

import math
from dataclasses import asdict, replace
from pathlib import Path

import gtsam
import numpy as np
import pytest
from conftest import numerical_jacobian
from gtsam.symbol_shorthand import L, R, X

from slam.backend.associate import AssociationSettings
from slam.backend.calibration import calibration_estimate, calibration_summary, surface_offset_factor
from slam.backend.factors import BackendSettings, settings_record
from slam.backend.solve import resolve, solve
from slam.core.geometry import between, compose_one
from slam.core.types import Detection, FrameRecord, FrontEnd, Observation


def test_the_surface_factor_has_the_derivatives_of_its_error_and_at_zero_is_the_bearing_range_factor() -> None:
    rng = np.random.default_rng(1)
    keys = ((X(0), 3), (L(0), 2), (R(0), 1))
    noise = gtsam.noiseModel.Unit.Create(2)  # Jacobians as they are, not whitened
    for _ in range(5):
        bearing, distance = rng.uniform(-1, 1), rng.uniform(0.5, 4)
        factor = surface_offset_factor(X(0), L(0), R(0), bearing, distance, noise)
        values = gtsam.Values()
        values.insert(X(0), gtsam.Pose2(*rng.normal(size=3)))
        values.insert(L(0), gtsam.Point2(*rng.uniform(-3, 3, 2)))
        values.insert(R(0), np.zeros(1))
        plain = gtsam.BearingRangeFactor2D(X(0), L(0), gtsam.Rot2.fromAngle(bearing), distance, noise)
        assert np.allclose(factor.unwhitenedError(values), plain.unwhitenedError(values), atol=1e-12)
        assert np.allclose(factor.linearize(values).jacobian()[0][:, :5], plain.linearize(values).jacobian()[0])
        values.update(R(0), np.array([rng.uniform(-0.1, 0.1)]))
        analytic, _ = factor.linearize(values).jacobian()
        assert np.abs(analytic - numerical_jacobian(factor, values, keys)).max() < 1e-5
    values.update(L(0), gtsam.Point2(*values.atPose2(X(0)).translation()))  # a landmark on the pose itself
    assert np.isfinite(factor.linearize(values).jacobian()[0]).all()


OBJECTS = [("bottle", -1.5, 1.0), ("bottle", 1.5, -1.0), ("bottle", 0.5, 2.0), ("bottle", -0.5, -2.0),
           ("tvmonitor", 2.5, 1.5), ("tvmonitor", -2.5, -1.5), ("tvmonitor", 0.0, 3.0), ("tvmonitor", 0.0, -3.0)]
NEAR_SIDE = {"bottle": 0.03, "tvmonitor": 0.05}  # how much nearer than the centre each class's centroid lies
WHEELS = (1.03, 0.98)  # the odometry's distances and turns, times the truth's


def near_side_drive(frames: int = 900, seed: int = 0) -> FrontEnd:
    """A drive of two lemniscates through 8 objects seen from every side, each range short of its
    object's centre by its class's NEAR_SIDE, the wheels' distances x 1.03 and turns x 0.98."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 4 * np.pi, frames)
    xy = np.stack([3.2 * np.sin(t / 2), 2.2 * np.sin(t)], axis=1)
    heading = np.unwrap(np.arctan2(*np.gradient(xy, axis=0).T[::-1]))
    truth = np.column_stack([xy, heading])
    odometry = [truth[0]]
    for dx, dy, dtheta in between(truth[:-1], truth[1:]):
        trans, rot1 = math.hypot(dx, dy), math.atan2(dy, dx)
        rot1, trans, dtheta = rot1 * WHEELS[1], trans * WHEELS[0], dtheta * WHEELS[1]
        odometry.append(compose_one(odometry[-1], (trans * math.cos(rot1), trans * math.sin(rot1), dtheta)))
    records = []
    for i, (x, y, theta) in enumerate(truth):
        detections, observations = [], []
        for label, ox, oy in OBJECTS:
            distance = math.hypot(ox - x, oy - y)
            bearing = math.remainder(math.atan2(oy - y, ox - x) - theta, 2 * math.pi)
            if distance < 4.0 and abs(bearing) < 0.6:
                observations.append(Observation(len(detections), label, distance - NEAR_SIDE[label] + rng.normal(0, 0.01),
                                                bearing + rng.normal(0, 0.004), 0.02, 0.008))
                detections.append(Detection((0, 0, 1, 1), label, 0.9))
        records.append(FrameRecord(i, i / 30, np.array(odometry[i]), detections, [None] * len(detections), observations,
                                   ground_truth=truth[i]))
    return FrontEnd(records, {}, "near-side")


@pytest.fixture(scope="module")
def near_side() -> FrontEnd:
    return near_side_drive()


def test_the_surface_offsets_take_the_near_sides_out_of_the_wheels_distance_scale(near_side: FrontEnd) -> None:
    association = AssociationSettings(threshold=0.6)
    calibrated = BackendSettings(self_calibrate=True, calibration_surface=False)
    truth = np.array([r.ground_truth for r in near_side.records])

    def ate(solution) -> float:
        return float(np.linalg.norm(solution.trajectory[:, :2] - truth[:, :2], axis=1).mean())

    without = solve(near_side, association, calibrated)
    solved = solve(near_side, association, replace(calibrated, calibration_surface=True))
    k = solved.settings["backend"]["calibration_estimate"]
    assert k["surface_offsets"] == pytest.approx(NEAR_SIDE, abs=0.01)
    assert k["distance_scale"] == pytest.approx(1 / WHEELS[0], abs=0.0015)
    assert k["turn_scale"] == pytest.approx(1 / WHEELS[1], abs=0.002)
    # Without them every range short alike bends the trajectory (0.033 m against 0.017 m when made).
    assert ate(solved) < 0.7 * ate(without), (ate(solved), ate(without))
    # The batch back-end solves the same graph, from iSAM2's trajectory.
    batch = resolve(near_side, solved.trajectory, association, replace(calibrated, calibration_surface=True))
    assert batch.settings["backend"]["calibration_estimate"]["surface_offsets"] == pytest.approx(k["surface_offsets"], abs=0.002)
    # The line run and the page show names each class's offset.
    assert f"visible surfaces nearer than the centres by bottle {100 * k['surface_offsets']['bottle']:.1f} cm, tvmonitor" \
        in calibration_summary(k)


def test_the_surface_offsets_are_a_setting_of_self_calibration_only() -> None:
    assert "calibration_surface" not in settings_record(BackendSettings(calibration_surface=True))
    assert settings_record(BackendSettings(self_calibrate=True, calibration_surface=True))["calibration_surface"] is True
    k = calibration_estimate(np.array([1.0, 1.0]), np.eye(2) * 1e-4, 0.99, 0.0)
    assert "surface_offsets" not in k and "visible surfaces" not in calibration_summary(k)


def test_a_run_self_calibrated_before_the_surface_offsets_reopens_without_them() -> None:
    from slam.pipeline import RunSettings, run_settings_from_dict

    made = asdict(RunSettings(backend=BackendSettings(self_calibrate=True)))
    assert run_settings_from_dict(made).backend.calibration_surface is True  # today's record: kept as written
    del made["backend"]["calibration_surface"]  # a settings.json or session written before they existed
    assert run_settings_from_dict(made).backend.calibration_surface is False


def test_run_solves_the_offsets_unless_told_not_to(small_run: dict[str, Path], tmp_path: Path) -> None:
    from app.cli import main
    from slam.io.formats import read_json

    for flags, expected in (([], True), (["--no-surface-offsets"], False)):
        out = tmp_path / f"run{len(flags)}"
        assert main(["run", str(small_run["seq"]), "--out", str(out), "--quiet", "--cache-dir", str(small_run["cache"]),
                     "--self-calibrate", *flags]) == 0
        backend = read_json(out / "settings.json")["backend"]
        assert backend["calibration_surface"] is expected
        assert ("surface_offsets" in backend["calibration_estimate"]) is expected
