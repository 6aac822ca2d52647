"""Association rules and the iSAM2 back-end on small problems with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from slam.backend.associate import AssociationSettings, LandmarkMap, NearestNeighbourAssociator
from slam.backend.factors import BackendSettings
from slam.backend.isam2 import ISAM2Backend
from slam.core.geometry import between, compose
from slam.core.types import Association, Observation


def _obs(label: str, rng: float, bearing: float, k: int = 0) -> Observation:
    return Observation(k, label, rng, bearing, 0.05, 0.02)


def test_same_label_nearest_within_threshold_else_new() -> None:
    lm = LandmarkMap([0, 1, 2], ["bottle", "bottle", "tvmonitor"], np.array([[2.0, 0.0], [2.0, 0.6], [2.0, 0.1]]))
    assoc = NearestNeighbourAssociator(AssociationSettings(threshold=0.5))
    pose = np.zeros(3)
    out = assoc.associate([_obs("bottle", 2.0, 0.05), _obs("tvmonitor", 2.0, 0.05), _obs("chair", 2.0, 0.0),
                           _obs("bottle", 5.0, 0.0)], pose, lm, next_id=3)
    assert [(a.landmark, a.new) for a in out] == [(0, False), (2, False), (3, True), (4, True)]
    # A tighter threshold turns the match into a new landmark.
    tight = NearestNeighbourAssociator(AssociationSettings(threshold=0.05))
    assert tight.associate([_obs("bottle", 2.0, 0.05)], pose, lm, next_id=3)[0].new


def test_one_landmark_per_observation_in_a_frame() -> None:
    lm = LandmarkMap([0], ["bottle"], np.array([[2.0, 0.0]]))
    assoc = NearestNeighbourAssociator(AssociationSettings(threshold=1.0))
    out = assoc.associate([_obs("bottle", 2.3, 0.0), _obs("bottle", 2.05, 0.0)], np.zeros(3), lm, next_id=1)
    assert (out[1].landmark, out[1].new) == (0, False)  # the nearer one gets it
    assert out[0].new


def test_mahalanobis_gate_uses_the_covariances() -> None:
    lm = LandmarkMap([0], ["bottle"], np.array([[2.0, 0.0]]), covariances=np.array([np.eye(2) * 0.01]))
    gated = NearestNeighbourAssociator(AssociationSettings(threshold=10.0, mahalanobis=True))
    assert not gated.associate([_obs("bottle", 2.1, 0.0)], np.zeros(3), lm, 1)[0].new
    assert gated.associate([_obs("bottle", 2.9, 0.0)], np.zeros(3), lm, 1)[0].new
    lm.covariances = np.array([np.eye(2) * 1.0])  # an uncertain landmark admits it
    assert not gated.associate([_obs("bottle", 2.9, 0.0)], np.zeros(3), lm, 1)[0].new


def test_isam2_corrects_drifting_odometry_with_landmarks() -> None:
    rng = np.random.default_rng(0)
    truth = np.array([[0.05 * i, 0.0, 0.0] for i in range(120)])
    landmarks = np.array([[2.0, 1.0], [4.0, -1.0], [6.0, 1.5], [3.0, 2.0]])
    # Odometry that turns 0.3 degrees per frame too much: it curves away.
    odo = [truth[0]]
    for i in range(1, len(truth)):
        d = between(truth[i - 1], truth[i])[0]
        d[2] += 0.005
        odo.append(compose(odo[-1], d)[0])
    odo = np.array(odo)
    backend = ISAM2Backend(BackendSettings(robust="none"))
    estimate = None
    for i in range(len(truth)):
        obs, assoc = [], []
        for k, p in enumerate(landmarks):
            dx, dy = p - truth[i, :2]
            obs.append(Observation(k, "bottle", float(np.hypot(dx, dy)) + rng.normal(0, 0.01),
                                   float(np.arctan2(dy, dx)) + rng.normal(0, 0.005), 0.02, 0.01))
            assoc.append(Association(k, k, i == 0, np.nan))
        delta = None if i == 0 else between(odo[i - 1], odo[i])[0]
        guess = truth[0] if i == 0 else compose(estimate, delta)[0]
        estimate = backend.add_frame(delta, guess, obs, assoc)
    est = backend.trajectory()
    odo_err = np.linalg.norm(odo[:, :2] - truth[:, :2], axis=1).mean()
    slam_err = np.linalg.norm(est[:, :2] - truth[:, :2], axis=1).mean()
    assert odo_err > 0.3 and slam_err < 0.05
    assert np.allclose(backend.landmark_positions(), landmarks, atol=0.05)
    covs = backend.landmark_covariances()
    assert covs.shape == (4, 2, 2) and np.all(np.linalg.eigvalsh(covs) > 0)
    assert backend.pose_covariances(step=30).shape == (4, 3, 3)
    assert estimate == pytest.approx(est[-1], abs=1e-6)


def test_batch_back_end_maps_running_means_and_solves_at_the_end() -> None:
    from slam.backend.associate import observation_covariance
    from slam.backend.batch import BatchBackend
    from slam.core.types import FrameRecord

    poses = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.02], [0.2, 0.01, 0.04]])
    frames = [[_obs("bottle", 2.0, 0.30)], [_obs("bottle", 1.92, 0.31)], [_obs("bottle", 1.83, 0.30)]]
    backend = BatchBackend(poses, BackendSettings(measurement_scale=2.0), covariances=True)
    points, covs = [], []
    for i, obs in enumerate(frames):
        record = FrameRecord(i, i / 30, poses[i].copy(), [], [], obs)
        assert np.array_equal(backend.predict(record), poses[i])
        assert backend.add(record, poses[i], [Association(0, 7, i == 0, np.nan)]).estimate is None
        points.append(obs[0].point_in(poses[i]))
        covs.append(4.0 * observation_covariance(obs[0], poses[i]))
        ids, positions = backend.landmarks()
        assert ids == [7] and positions[0] == pytest.approx(np.mean(points, axis=0), abs=1e-12)
        assert backend.landmark_covariances()[0] == pytest.approx(np.sum(covs, axis=0) / len(covs) ** 2, abs=1e-15)
    result = backend.finish()
    assert result.trajectory.shape == (3, 3) and set(result.landmarks) == set(result.covariances) == {7}
    assert backend.settings_dict()["name"] == "batch-lm"


def test_isam2_back_end_predicts_from_its_last_estimate() -> None:
    from slam.core.types import FrameRecord

    backend = ISAM2Backend()
    odometry = [np.array([1.0, 2.0, 0.5]), np.array([1.1, 2.05, 0.55])]
    first = FrameRecord(0, 0.0, odometry[0], [], [], [])
    assert np.array_equal(backend.predict(first), odometry[0])
    estimate = backend.add(first, odometry[0], []).estimate
    second = FrameRecord(1, 1 / 30, odometry[1], [], [], [])
    assert backend.predict(second) == pytest.approx(compose(estimate, between(odometry[0], odometry[1])[0])[0])
