"""The whole pipeline on a simulated sequence: outputs, metrics, cache and re-solve."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from slam.backend.associate import AssociationSettings
from slam.backend.solve import associate_and_solve, solve
from slam.core.progress import SILENT
from slam.core.types import FrameRecord, FrontEnd, Observation
from slam.eval.metrics import ate
from slam.frontend.detect import SimulatedDetector
from slam.frontend.frontend import run_frontend
from slam.frontend.segment import EuclideanClusterSegmenter, ObservationSettings
from slam.io.formats import read_tum_trajectory
from slam.io.records import load_records
from slam.io.sources import open_sequence
from slam.pipeline import RunSettings, frontend_for


def test_run_folder_holds_every_output(drift_run: tuple[Path, dict]) -> None:
    out, metrics = drift_run
    for name in ("estimate.txt", "odometry.txt", "groundtruth.txt", "landmarks.json", "metrics.json", "settings.json",
                 "records/frames.jsonl", "records/clusters.npz"):
        assert (out / name).is_file(), name
    on_disk = json.loads((out / "metrics.json").read_text())
    assert on_disk["frames"] == 450 and on_disk["landmarks"] == len(json.loads((out / "landmarks.json").read_text())["landmarks"])
    for part in ("odometry", "slam"):
        assert {"ate_mean", "ate_rmse", "max", "median", "std"} <= set(on_disk[part])
    assert on_disk["alignment"] == "none"
    assert not list(out.parent.glob(".drift.partial-*"))


def test_slam_beats_drifting_odometry(drift_run: tuple[Path, dict]) -> None:
    _, metrics = drift_run
    assert metrics["slam"]["ate_mean"] < 0.7 * metrics["odometry"]["ate_mean"]
    assert 5 <= metrics["landmarks"] <= 80


def test_metrics_equal_evaluate_on_the_written_files(drift_run: tuple[Path, dict]) -> None:
    out, metrics = drift_run
    gt, est = read_tum_trajectory(out / "groundtruth.txt"), read_tum_trajectory(out / "estimate.txt")
    assert ate(gt.stamps, gt.xyz, est.stamps, est.xyz).stats.mean == pytest.approx(metrics["slam"]["ate_mean"], abs=1e-5)


def test_records_replay_what_happened(drift_run: tuple[Path, dict]) -> None:
    out, _ = drift_run
    records = load_records(out / "records")
    assert len(records) == 450
    landmark_ids = {lm["id"] for lm in json.loads((out / "landmarks.json").read_text())["landmarks"]}
    seen = set()
    for r in records:
        assert len(r.clusters) == len(r.detections)
        assert len(r.associations) == len(r.observations)
        for a in r.associations:
            assert a.new == (a.landmark not in seen)
            seen.add(a.landmark)
        for c in r.clusters:
            if c is not None:
                assert np.allclose(c.points.mean(axis=0), c.centroid, atol=1e-4)
    assert seen == landmark_ids
    est = read_tum_trajectory(out / "estimate.txt")
    assert np.allclose(records[-1].estimate[:2], est.xyz[-1, :2], atol=1e-5)


def test_cache_skips_the_front_end_and_resolve_changes_associations(drift_sequence: Path, tmp_path: Path) -> None:
    seq = open_sequence(drift_sequence)
    settings = RunSettings()
    first = frontend_for(seq, settings, tmp_path)

    class Exploding(SimulatedDetector):
        def detect(self, frame):  # the cache must answer, not this
            raise AssertionError("front-end ran again")

    labels = {int(o["id"]): o["label"] for o in seq.world["objects"]}
    again = run_frontend(seq, Exploding(labels, settings.detector), EuclideanClusterSegmenter(seq.camera, settings.segmentation),
                         ObservationSettings(), tmp_path)
    assert again.key == first.key and len(again.records) == len(first.records)
    assert [len(r.observations) for r in again.records] == [len(r.observations) for r in first.records]
    loose = solve(again, AssociationSettings(threshold=3.0))
    tight = solve(again, AssociationSettings(threshold=0.05))
    assert len(tight.landmarks) > len(loose.landmarks)
    # Another detector setting is another cache entry.
    settings.detector.miss_rate = 0.3
    other = frontend_for(seq, settings, tmp_path)
    assert other.key != first.key


def test_fast_resolve_tracks_the_incremental_solution(drift_sequence: Path, tmp_path: Path) -> None:
    from slam.backend.solve import resolve
    from slam.eval.report import trajectory_errors

    seq = open_sequence(drift_sequence)
    frontend = frontend_for(seq, RunSettings(), tmp_path, progress=SILENT)
    exact = solve(frontend)
    online = np.array([r.estimate for r in exact.records])
    for threshold in (0.5, 1.0, 2.0):
        settings = AssociationSettings(threshold=threshold)
        fast = resolve(frontend, online, settings, covariances=True)
        reference = solve(frontend, settings)
        fast_ate = trajectory_errors(fast, "none")["slam"].stats.mean
        exact_ate = trajectory_errors(reference, "none")["slam"].stats.mean
        assert fast_ate == pytest.approx(exact_ate, abs=0.03 + 0.2 * exact_ate)
        assert abs(len(fast.landmarks) - len(reference.landmarks)) <= max(3, 0.2 * len(reference.landmarks))
        assert all(np.all(np.linalg.eigvalsh(lm.covariance) > 0) for lm in fast.landmarks)


def test_detections_are_cached_apart_from_segmentation(drift_sequence: Path, tmp_path: Path) -> None:
    seq = open_sequence(drift_sequence)
    settings = RunSettings()
    first = frontend_for(seq, settings, tmp_path)
    assert len(list(tmp_path.glob("detections-*.jsonl"))) == 1
    labels = {int(o["id"]): o["label"] for o in seq.world["objects"]}

    class Exploding(SimulatedDetector):
        def detect(self, frame):
            raise AssertionError("detector ran again")

    settings.segmentation.cluster_tolerance = 0.05  # a new front-end key, the same detections
    other = run_frontend(seq, Exploding(labels, settings.detector), EuclideanClusterSegmenter(seq.camera, settings.segmentation),
                         ObservationSettings(), tmp_path)
    assert other.key != first.key
    assert [[d.as_dict() for d in r.detections] for r in other.records] == [[d.as_dict() for d in r.detections]
                                                                            for r in first.records]


def test_mahalanobis_gating_works_in_the_re_solve_as_in_the_incremental_solve(drift_sequence: Path, tmp_path: Path) -> None:
    from dataclasses import replace

    from app.state import AppState
    from slam.backend.associate import AssociationSettings
    from slam.pipeline import RunSettings

    settings = RunSettings(association=AssociationSettings(mahalanobis=True))
    state = AppState.open(drift_sequence, settings, cache_dir=tmp_path)
    landmarks = {}
    for gate in (1.0, 30.0):
        incremental = solve(state.frontend, replace(settings.association, gate=gate), settings.backend)
        state.retune(replace(state.tuning, gate=gate))  # as the app's gate slider does
        assert state.settings.association.gate == gate and state.settings.association.mahalanobis
        landmarks[gate] = (len(incremental.landmarks), len(state.solution.landmarks))
    # A tight gate makes new landmarks of what a loose one matches, in the re-solve as in iSAM2's solve
    # (before, the re-solve had no covariances and gated by the Euclidean threshold whatever the gate).
    (inc_tight, re_tight), (inc_loose, re_loose) = landmarks[1.0], landmarks[30.0]
    assert inc_tight > inc_loose and re_tight > re_loose, landmarks
    assert abs(re_tight - inc_tight) <= 0.35 * inc_tight and abs(re_loose - inc_loose) <= 0.35 * inc_loose + 2, landmarks


def _line_of_frames(n: int = 12) -> FrontEnd:
    """A robot driving along x past two bottles and a chair, seeing each every frame (exact odometry)."""
    objects = [("bottle", np.array([2.0, 1.0])), ("bottle", np.array([3.0, -1.0])), ("chair", np.array([4.0, 0.5]))]
    records = []
    for i in range(n):
        pose = np.array([0.1 * i, 0.0, 0.0])
        obs = []
        for k, (label, p) in enumerate(objects):
            dx, dy = p - pose[:2]
            obs.append(Observation(k, label, float(np.hypot(dx, dy)), float(np.arctan2(dy, dx)), 0.05, 0.02))
        records.append(FrameRecord(i, i / 30, pose, [], [], obs))
    return FrontEnd(records, {}, "line")


def test_the_loop_takes_any_associator_and_back_end() -> None:
    from slam.backend.associate import LandmarkMap, NearestNeighbourAssociator
    from slam.backend.base import AddedFrame, BackendResult

    class Gated:  # an Associator that asks for covariances and checks that it gets them
        needs_covariances = True

        def __init__(self) -> None:
            self.inner, self.calls = NearestNeighbourAssociator(), 0

        def associate(self, observations, pose, landmarks: LandmarkMap, next_id):
            self.calls += 1
            assert not landmarks.ids or landmarks.covariances.shape == (len(landmarks.ids), 2, 2)
            return self.inner.associate(observations, pose, landmarks, next_id)

        def settings_dict(self) -> dict:
            return {"name": "gated"}

    class DeadReckoning:  # a Backend: odometry as it is, each landmark where it was first seen
        def __init__(self) -> None:
            self.poses, self.points = [], {}

        def predict(self, record):
            return record.odometry

        def add(self, record, pose, associations):
            self.poses.append(pose)
            for a in associations:
                self.points.setdefault(a.landmark, record.observations[a.observation].point_in(pose))
            return AddedFrame(pose)

        def landmarks(self):
            return list(self.points), np.array(list(self.points.values())).reshape(-1, 2)

        def landmark_covariances(self):
            return np.tile(np.eye(2), (len(self.points), 1, 1))

        def finish(self):
            return BackendResult(np.array(self.poses), dict(self.points), {}, [])

        def settings_dict(self) -> dict:
            return {"name": "dead-reckoning"}

    frontend = _line_of_frames()
    associator = Gated()
    solution = associate_and_solve(frontend, associator, DeadReckoning())
    assert associator.calls == len(frontend.records)
    assert solution.settings == {"associator": {"name": "gated"}, "backend": {"name": "dead-reckoning"}}
    assert np.array_equal(solution.trajectory, solution.odometry)
    assert [(lm.id, lm.label, lm.observations, lm.first_frame) for lm in solution.landmarks] == \
        [(0, "bottle", 12, 0), (1, "bottle", 12, 0), (2, "chair", 12, 0)]
    assert all(np.isnan(lm.covariance).all() for lm in solution.landmarks)  # the back-end gave none
    assert [a.landmark for a in solution.records[5].associations] == [0, 1, 2]
    assert solution.records[5].landmarks[2] == pytest.approx([4.0, 0.5])


def test_both_back_ends_through_the_one_loop_see_the_same_landmarks() -> None:
    from slam.backend.solve import resolve

    frontend = _line_of_frames()
    for gating in (False, True):
        settings = AssociationSettings(mahalanobis=gating)
        incremental = solve(frontend, settings)
        batch = resolve(frontend, incremental.trajectory, settings, covariances=True)
        for s in (incremental, batch):
            assert [(lm.label, lm.observations) for lm in s.landmarks] == [("bottle", 12), ("bottle", 12), ("chair", 12)]
            assert all(len(r.associations) == 3 and set(r.landmarks) == {0, 1, 2} for r in s.records)
            assert np.abs(s.trajectory - s.odometry).max() < 1e-3
        assert incremental.settings["backend"]["name"] == "isam2" and batch.settings["backend"]["name"] == "batch-lm"
        assert incremental.pose_covariances.shape == (12, 3, 3) and batch.pose_covariances is None


def test_an_id_a_repair_dropped_is_not_handed_out_again() -> None:
    from slam.backend.solve import resolve

    def obs(rng: float, bearing: float, label: str, k: int = 0) -> Observation:
        return Observation(k, label, rng, bearing, 0.05, 0.02)

    odometry = [np.zeros(3), np.array([0.1, 0.0, 0.0]), np.array([0.2, 0.0, 0.0])]
    # Frame 1's cup at 0 m has no bearing (iSAM2 drops it, landmark 1); frame 2 makes a chair.
    seen = [[obs(2.0, 0.3, "bottle")], [obs(1.9, 0.31, "bottle"), obs(0.0, 0.0, "cup", 1)],
            [obs(1.8, 0.33, "bottle"), obs(1.0, 0.5, "chair", 1)]]
    frontend = FrontEnd([FrameRecord(i, i / 30, odometry[i], [], [], seen[i]) for i in range(3)], {}, "edge")
    # Before, solve gave the chair id 1 again and iSAM2 refused it ("key already exists").
    for solution in (solve(frontend), resolve(frontend, np.array(odometry))):
        assert [(lm.id, lm.label) for lm in solution.landmarks] == [(0, "bottle"), (2, "chair")]
        assert [[(a.landmark, a.new) for a in r.associations] for r in solution.records] == \
            [[(0, True)], [(0, False)], [(0, False), (2, True)]]
        assert [r.variable for r in solution.repairs] == ["l1"]
