"""The whole pipeline on a simulated sequence: outputs, metrics, cache and re-solve."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from slam.associate import AssociationSettings
from slam.detect import SimulatedDetector
from slam.fileio import read_tum_trajectory
from slam.metrics import ate
from slam.pipeline import load_records, run_frontend, solve
from slam.run import RunSettings, frontend_for
from slam.segment import EuclideanClusterSegmenter, ObservationSettings
from slam.sources import open_sequence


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
    first = frontend_for(seq, settings, tmp_path, progress=False)

    class Exploding(SimulatedDetector):
        def detect(self, frame):  # the cache must answer, not this
            raise AssertionError("front-end ran again")

    labels = {int(o["id"]): o["label"] for o in seq.world["objects"]}
    again = run_frontend(seq, Exploding(labels, settings.detector), EuclideanClusterSegmenter(seq.camera, settings.segmentation),
                         ObservationSettings(), tmp_path, progress=False)
    assert again.key == first.key and len(again.records) == len(first.records)
    assert [len(r.observations) for r in again.records] == [len(r.observations) for r in first.records]
    loose = solve(again, AssociationSettings(threshold=3.0))
    tight = solve(again, AssociationSettings(threshold=0.05))
    assert len(tight.landmarks) > len(loose.landmarks)
    # Another detector setting is another cache entry.
    settings.detector.miss_rate = 0.3
    other = frontend_for(seq, settings, tmp_path, progress=False)
    assert other.key != first.key


def test_fast_resolve_tracks_the_incremental_solution(drift_sequence: Path, tmp_path: Path) -> None:
    from slam.pipeline import resolve
    from slam.run import trajectory_errors

    seq = open_sequence(drift_sequence)
    frontend = frontend_for(seq, RunSettings(), tmp_path, progress=False)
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
    first = frontend_for(seq, settings, tmp_path, progress=False)
    assert len(list(tmp_path.glob("detections-*.jsonl"))) == 1
    labels = {int(o["id"]): o["label"] for o in seq.world["objects"]}

    class Exploding(SimulatedDetector):
        def detect(self, frame):
            raise AssertionError("detector ran again")

    settings.segmentation.cluster_tolerance = 0.05  # a new front-end key, the same detections
    other = run_frontend(seq, Exploding(labels, settings.detector), EuclideanClusterSegmenter(seq.camera, settings.segmentation),
                         ObservationSettings(), tmp_path, progress=False)
    assert other.key != first.key
    assert [[d.as_dict() for d in r.detections] for r in other.records] == [[d.as_dict() for d in r.detections]
                                                                            for r in first.records]


def test_mahalanobis_gating_works_in_the_re_solve_as_in_the_incremental_solve(drift_sequence: Path, tmp_path: Path) -> None:
    from dataclasses import replace

    from app.state import AppState
    from slam.associate import AssociationSettings
    from slam.run import RunSettings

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
