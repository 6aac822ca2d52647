"""Exports of a finished run: the rerun recording and the map along a chosen trajectory."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from conftest import assert_clean_error, slamscope

from slam.mapping import open_run, poses_at_frames, reproject_landmarks
from slam.metrics import landmark_position_errors
from slam.sources import open_sequence
from slam.types import Association, FrameRecord, Observation


def _frames_of(path: Path) -> dict[str, set[int]]:
    """Every entity of an .rrd file with the `frame` values it has data at (static entities: empty)."""
    from rerun.chunk import RrdReader

    out: dict[str, set[int]] = {}
    for chunk in RrdReader(path).stream():
        frames = out.setdefault(chunk.entity_path, set())
        if "frame" in chunk.timeline_names:
            frames.update(int(v) for v in chunk.to_record_batch().column("frame").to_pylist())
    return out


def test_export_rerun_holds_every_entity_at_the_logged_frames(drift_run: tuple[Path, dict], tmp_path: Path) -> None:
    run_dir, metrics = drift_run
    out = tmp_path / "sub" / "run.rrd"
    r = slamscope("export-rerun", str(run_dir), "--out", str(out), "--every", "10", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "logged 46 of 450 frames" in r.stdout
    assert [p.name for p in out.parent.iterdir()] == ["run.rrd"]  # no temporary file left beside it
    entities = _frames_of(out)
    expected = set(range(0, 450, 10)) | {449}
    per_frame = ["/world/robot", "/world/robot/camera/rgb", "/world/robot/camera/depth", "/world/robot/camera/detections",
                 "/world/robot/clusters", "/world/robot/centroids", "/world/robot/observations", "/world/landmarks",
                 "/world/trajectory/odometry", "/world/trajectory/estimate", "/world/trajectory/online",
                 "/world/trajectory/groundtruth"]
    for entity in per_frame:
        assert entities.get(entity) == expected, entity
    for entity in ("/world", "/world/robot/camera", "/world/truth/objects", "/world/truth/room"):
        assert entity in entities and not entities[entity], entity  # static
    assert "/world/trajectory/corrected" not in entities  # the run has no corrected.txt

    from rerun.chunk import RrdReader

    store = RrdReader(out).stream().collect()
    schema = store.schema()
    assert {"frame", "time"} <= {c.name for c in schema.index_columns()}
    assert "/world/robot/camera:Pinhole:image_from_camera" in schema.column_names()
    world = open_sequence(json.loads((run_dir / "settings.json").read_text())["sequence"]).world
    boxes = [c for c in store.stream() if c.entity_path == "/world/truth/objects"][0].to_record_batch()
    assert len(boxes.column("Boxes3D:centers")[0]) == len(world["objects"])
    landmarks = [c for c in store.stream() if c.entity_path == "/world/landmarks"]
    last = max(landmarks, key=lambda c: max(c.to_record_batch().column("frame").to_pylist()))
    batch = last.to_record_batch()
    final = batch.column("Points3D:positions")[int(np.argmax(batch.column("frame").to_pylist()))]
    assert len(final) == metrics["landmarks"]  # the map after the last frame holds every landmark


def test_export_rerun_refuses_what_is_not_a_run(drift_sequence: Path, tmp_path: Path) -> None:
    out = tmp_path / "x.rrd"
    assert_clean_error(slamscope("export-rerun", str(drift_sequence), "--out", str(out)), "not a run folder", "estimate.txt")
    assert_clean_error(slamscope("export-rerun", str(tmp_path / "none"), "--out", str(out)), "run folder not found")
    assert not out.exists()


def test_reprojection_recovers_a_point_seen_from_known_poses() -> None:
    point = np.array([2.0, 1.0])
    poses = np.array([[0.0, 0.0, 0.1], [1.0, -1.0, 1.2], [np.nan, np.nan, np.nan], [-1.0, 2.0, -0.5]])
    records = []
    for i, p in enumerate(poses):
        d = point - p[:2] if np.isfinite(p).all() else np.array([1.0, 0.0])
        rng, bearing = float(np.hypot(*d)), float(np.arctan2(d[1], d[0]) - (p[2] if np.isfinite(p).all() else 0.0))
        obs = Observation(0, "chair", rng, bearing, 0.05 * (i + 1), 0.02)
        records.append(FrameRecord(i, i / 30, np.zeros(3), [], [None], [obs], [Association(0, 7, i == 0, np.nan)]))
    (lm,) = reproject_landmarks(records, poses)
    assert lm.id == 7 and lm.label == "chair" and lm.observations == 3  # the frame without a pose is left out
    assert lm.first_frame == 0 and lm.height == 0.0  # no clusters: no height seen
    assert np.allclose(lm.position[:2], point, atol=1e-9)
    moved = reproject_landmarks(records, poses + np.array([0.5, 0.0, 0.0]))[0]  # a shifted trajectory moves the map
    assert np.allclose(moved.position[:2], point + [0.5, 0.0], atol=1e-9)


def test_landmarks_along_ground_truth_beat_those_along_drifting_odometry(drift_run: tuple[Path, dict]) -> None:
    run = open_run(drift_run[0])
    world = open_sequence(run.settings["sequence"]).world

    def error(trajectory: str) -> dict:
        return landmark_position_errors(reproject_landmarks(run.records, run.poses(trajectory)), world)

    gt, odometry, estimate = error("groundtruth"), error("odometry"), error("estimate")
    assert gt["median"] < 0.1
    assert gt["median"] < 0.5 * odometry["median"]
    assert estimate["median"] < odometry["median"]
    # Along the estimate, the re-estimated landmarks are close to the run's own (iSAM2 solved both).
    assert abs(estimate["median"] - drift_run[1]["landmark_error"]["median"]) < 0.05


def test_a_run_folder_reads_back_the_landmarks_it_wrote(drift_run: tuple[Path, dict], tmp_path: Path) -> None:
    """landmarks.json holds the solution's landmark records, and reads back as the same records: written
    again they are the same bytes; a damaged file is one InputError naming it."""
    from slam.errors import InputError
    from slam.fileio import to_json

    run = open_run(drift_run[0])
    written = (drift_run[0] / "landmarks.json").read_text()
    assert len(run.landmarks) == drift_run[1]["landmarks"] > 0
    assert to_json({"landmarks": [lm.as_dict() for lm in run.landmarks]}) == written
    assert all(lm.position.shape == (2,) and lm.covariance.shape == (2, 2) for lm in run.landmarks)
    copy = tmp_path / "run"
    shutil.copytree(drift_run[0], copy)
    (copy / "landmarks.json").write_text(json.dumps({"landmarks": [{"id": 0, "label": "chair"}]}))
    with pytest.raises(InputError, match="landmarks.json"):
        open_run(copy)


def test_poses_at_frames_leave_frames_without_a_pose_nan(drift_run: tuple[Path, dict]) -> None:
    run = open_run(drift_run[0])
    gt = run.trajectory("groundtruth")
    keep = np.ones(len(gt), bool)
    keep[5:9] = False
    from slam.fileio import TumTrajectory

    poses = poses_at_frames(TumTrajectory(gt.stamps[keep], gt.xyz[keep], gt.quat[keep]), run.stamps)
    assert np.isnan(poses[5:9]).all() and np.isfinite(poses[:5]).all() and np.isfinite(poses[9:]).all()


def test_export_map_writes_clouds_that_load_back(drift_run: tuple[Path, dict], tmp_path: Path) -> None:
    run_dir, _ = drift_run
    out = tmp_path / "map"
    r = slamscope("export-map", str(run_dir), "--trajectory", "groundtruth", "--out", str(out), "--every", "30",
                  "--voxel", "0.1", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "re-estimated along groundtruth" in r.stdout and "landmarks vs true objects" in r.stdout
    cloud = o3d.io.read_point_cloud(str(out / "map.ply"))
    assert len(cloud.points) > 1000 and cloud.has_colors()
    pts = np.asarray(cloud.points)
    bounds = json.loads((Path(json.loads((run_dir / "settings.json").read_text())["sequence"]) / "world.json")
                        .read_text())["bounds"]
    inside = ((pts[:, 0] > bounds[0] - 0.3) & (pts[:, 0] < bounds[2] + 0.3) & (pts[:, 1] > bounds[1] - 0.3)
              & (pts[:, 1] < bounds[3] + 0.3))
    assert inside.mean() > 0.99  # along the ground truth, the walls land where they are
    summary = json.loads((out / "map.json").read_text())
    landmarks = o3d.io.read_point_cloud(str(out / "landmarks.ply"))
    assert len(landmarks.points) == len(summary["landmarks"]) > 0
    assert summary["trajectory"] == "groundtruth" and summary["trajectory_source"] == "groundtruth.txt"
    assert summary["cloud"] == {"file": "map.ply", "points": len(pts), "frames": 15, "every": 30, "voxel": 0.1}
    first = summary["landmarks"][0]
    assert {"id", "label", "position", "observations", "estimate_position"} <= set(first) and len(first["position"]) == 3
    assert set(summary["landmark_error"]) >= {"estimate", "reprojected"}
    assert summary["landmark_error"]["reprojected"]["median"] < summary["landmark_error"]["estimate"]["median"]
    assert [p.name for p in tmp_path.iterdir()] == ["map"]  # written atomically: no partial folder left


def _tiny_model(folder: Path) -> Path:
    from model.dataset import TrajectoryPair
    from model.train import TrainSettings, save_checkpoint, train

    t = np.linspace(0, 2 * np.pi, 200)
    gt = np.column_stack([np.cos(t), np.sin(t), t + np.pi / 2])
    pairs = [TrajectoryPair(f"t{k}", t, gt + [0.1 * k, 0.0, 0.0], gt, {}) for k in range(2)]
    trained = train(pairs[:1], pairs[1:], TrainSettings(architecture="shallow", window=10, epochs=2, patience=2),
                    progress=False)
    save_checkpoint(trained, folder / "m.pt")
    return folder / "m.pt"


def test_corrected_map_needs_corrected_txt_or_a_model(drift_run: tuple[Path, dict], tmp_path: Path) -> None:
    run_dir, _ = drift_run
    out = tmp_path / "map"
    r = slamscope("export-map", str(run_dir), "--trajectory", "corrected", "--world", "nowhere", "--out", str(out))
    assert_clean_error(r, str(run_dir), "no corrected.txt", "--model")
    assert not out.exists()
    r = slamscope("export-map", str(run_dir), "--trajectory", "corrected", "--model", str(tmp_path / "none.pt"),
                  "--out", str(out))
    assert_clean_error(r, "none.pt", "not found")
    model = _tiny_model(tmp_path)
    r = slamscope("export-map", str(run_dir), "--trajectory", "corrected", "--model", str(model), "--out", str(out),
                  "--every", "90", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "m.pt" in json.loads((out / "map.json").read_text())["trajectory_source"]
    # A run folder with corrected.txt maps along it, no model needed; a moved sequence is found with --sequence.
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    shutil.copy(copy / "estimate.txt", copy / "corrected.txt")
    settings = json.loads((copy / "settings.json").read_text())
    sequence = settings["sequence"]
    (copy / "settings.json").write_text(json.dumps({**settings, "sequence": str(tmp_path / "gone")}))
    r = slamscope("export-map", str(copy), "--trajectory", "corrected", "--out", str(out), "--every", "90")
    assert_clean_error(r, "gone", "--sequence")
    r = slamscope("export-map", str(copy), "--trajectory", "corrected", "--out", str(out), "--every", "90",
                  "--sequence", sequence, "--quiet")
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "map.json").read_text())
    assert summary["trajectory_source"] == "corrected.txt"
    along_estimate = reproject_landmarks(open_run(run_dir).records, open_run(run_dir).poses("estimate"))
    assert np.allclose([lm["position"] for lm in summary["landmarks"]], [[*lm.position, lm.height] for lm in along_estimate],
                       atol=1e-4)


@pytest.mark.parametrize("args,needles", [
    (["--voxel", "0"], ["argument --voxel", "above 0"]),
    (["--every", "0"], ["argument --every", "at least 1"]),
])
def test_export_map_bad_options(drift_run: tuple[Path, dict], tmp_path: Path, args: list[str], needles: list[str]) -> None:
    assert_clean_error(slamscope("export-map", str(drift_run[0]), "--out", str(tmp_path / "m"), *args), *needles)
