"""Exports of a finished run: the rerun recording and the map along a chosen trajectory."""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from conftest import assert_clean_error, slamscope

from slam.core.progress import SILENT
from slam.core.types import Association, FrameRecord, Observation
from slam.eval.metrics import ate, landmark_position_errors
from slam.io.runfolder import open_run, poses_at_frames
from slam.io.sources import open_sequence
from slam.mapping import reproject_landmarks
from slam.pipeline import RunSettings, run

PER_FRAME = ["/world/robot", "/world/robot/camera/rgb", "/world/robot/camera/depth", "/world/robot/camera/detections",
             "/world/robot/clusters", "/world/robot/centroids", "/world/robot/observations", "/world/landmarks",
             "/world/trajectory/odometry", "/world/trajectory/estimate", "/world/trajectory/online",
             "/world/trajectory/groundtruth", "/ate/odometry", "/ate/estimate"]


def _frames_of(path: Path) -> dict[str, set[int]]:
    """Every entity of an .rrd file with the `frame` values it has data at (static entities: empty)."""
    from rerun.chunk import RrdReader

    out: dict[str, set[int]] = {}
    for chunk in RrdReader(path).stream():
        frames = out.setdefault(chunk.entity_path, set())
        if "frame" in chunk.timeline_names:
            frames.update(int(v) for v in chunk.to_record_batch().column("frame").to_pylist())
    return out


def _by_frame(path: Path, entity: str, column: str) -> dict[int, list]:
    """One component of an entity in an .rrd, frame by frame, as the rerun SDK reads the file back."""
    from rerun.chunk import RrdReader

    out: dict[int, list] = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == entity and "frame" in chunk.timeline_names:
            batch = chunk.to_record_batch()
            if column in batch.schema.names:
                out.update(zip(batch.column("frame").to_pylist(), batch.column(column).to_pylist(), strict=True))
    return out


@pytest.fixture(scope="module")
def short_run(short_sequence: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("run") / "short"
    metrics, _ = run(short_sequence, out, RunSettings(), cache_dir=tmp_path_factory.mktemp("cache"), progress=SILENT)
    return out, metrics


def test_export_rerun_holds_every_entity_at_the_logged_frames(drift_run: tuple[Path, dict], tmp_path: Path) -> None:
    run_dir, metrics = drift_run
    out = tmp_path / "sub" / "run.rrd"
    r = slamscope("export-rerun", str(run_dir), "--out", str(out), "--every", "10", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "logged 46 of 450 frames" in r.stdout
    assert [p.name for p in out.parent.iterdir()] == ["run.rrd"]  # no temporary file left beside it
    entities = _frames_of(out)
    expected = set(range(0, 450, 10)) | {449}
    for entity in PER_FRAME:
        assert entities.get(entity) == expected, entity
    for entity in ("/world", "/world/robot/camera", "/world/truth/objects", "/world/truth/room"):
        assert entity in entities and not entities[entity], entity  # static
    assert "/world/trajectory/corrected" not in entities and "/ate/corrected" not in entities  # no corrected.txt
    # Each logged frame holds the strip's piece since the last one (from its last point on): the pieces up
    # to a frame make the whole trajectory up to it, the frames between logged ones included.
    estimate = open_run(run_dir).trajectory("estimate").xyz
    assert len(estimate) == 450
    pieces = _by_frame(out, "/world/trajectory/estimate", "LineStrips3D:strips")
    assert sorted(pieces) == sorted(expected) and pieces[0] == []  # one point is no strip yet
    points = [pieces[10][0][0]]
    for frame in sorted(expected - {0}):
        (piece,) = pieces[frame]
        assert np.allclose(piece[0], points[-1])
        points += piece[1:]
        assert len(points) == frame + 1 and np.allclose(points, estimate[: frame + 1], atol=1e-5), frame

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


def test_export_rerun_is_small_passes_rerun_verify_and_opens_on_its_blueprint(short_run: tuple[Path, dict],
                                                                               tmp_path: Path) -> None:
    from PIL import Image
    from rerun.chunk import RrdReader

    from app.exports.rerun import DEPTH_BLOCK

    run_dir, metrics = short_run
    frames = metrics["frames"]
    # With a corrected trajectory (the shipped model's), as the app's export writes one.
    # (--force: the short run's robot is not the one the shipped model learned, which correct refuses otherwise)
    corrected = slamscope("correct", str(run_dir), "--out", str(run_dir / "corrected.txt"), "--force")  # its own odometry
    assert corrected.returncode == 0, corrected.stderr
    out = tmp_path / "run.rrd"
    r = slamscope("export-rerun", str(run_dir), "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    # rerun's own check: the file loads and every chunk is interpreted.
    rerun_cli = Path(sys.executable).with_name("rerun")
    assert rerun_cli.is_file(), f"rerun's command line is not at {rerun_cli}; install rerun-sdk into this environment"
    verify = subprocess.run([str(rerun_cli), "rrd", "verify", str(out)], capture_output=True, text=True, timeout=300)
    assert verify.returncode == 0, verify.stdout + verify.stderr
    # The encodings: at most 60 KB a frame (raw depth alone was 614 KB).
    assert out.stat().st_size / frames <= 60_000, out.stat().st_size / frames
    entities = _frames_of(out)
    for entity in [*PER_FRAME, "/world/trajectory/corrected", "/ate/corrected"]:
        assert entities.get(entity) == set(range(frames)), entity
    assert {m[0] for m in _by_frame(out, "/world/robot/camera/rgb", "EncodedImage:media_type").values()} == {"image/jpeg"}
    # Depth decodes to the sequence's reading at each block's centre, to the millimetre, filling its block.
    blobs = _by_frame(out, "/world/robot/camera/depth", "EncodedDepthImage:blob")
    sequence = open_sequence(json.loads((run_dir / "settings.json").read_text())["sequence"])
    c = DEPTH_BLOCK // 2
    for k in (0, frames // 2, frames - 1):
        png = np.array(Image.open(io.BytesIO(bytes(blobs[k][0]))))
        depth = sequence.frame(k).depth()
        assert png.shape == depth.shape and png.dtype == np.uint16
        kept = png[c::DEPTH_BLOCK, c::DEPTH_BLOCK]
        assert np.abs(kept / 1000.0 - np.clip(depth[c::DEPTH_BLOCK, c::DEPTH_BLOCK], 0, 65)).max() <= 0.0005 + 1e-6
        assert (np.repeat(np.repeat(kept, DEPTH_BLOCK, 0), DEPTH_BLOCK, 1) == png).all()
        assert (kept > 0).mean() > 0.25  # readings, not an empty image (beyond 5 m is none)
    # The plot's series are the run's own ATE (metrics.json's means, over every frame).
    for entity, key in (("/ate/estimate", "slam"), ("/ate/odometry", "odometry")):
        series = _by_frame(out, entity, "Scalars:scalars")
        assert np.mean([v[0] for v in series.values()]) == pytest.approx(metrics[key]["ate_mean"], abs=1e-5), entity
    truth, fixed = (open_run(run_dir).trajectory(n) for n in ("groundtruth", "corrected"))
    series = _by_frame(out, "/ate/corrected", "Scalars:scalars")
    assert np.mean([v[0] for v in series.values()]) == pytest.approx(
        ate(truth.stamps, truth.xyz, fixed.stamps, fixed.xyz, metrics["alignment"]).stats.mean, abs=1e-9)
    # The blueprint travels in the file: the 3-D map, the RGB with the boxes, the depth, the ATE plot.
    reader = RrdReader(out)
    (blueprint,) = reader.blueprints()
    assert reader.recordings()[0].application_id == blueprint.application_id == "slamscope"
    views, ranges = set(), {}
    for chunk in reader.stream(store=blueprint):
        batch = chunk.to_record_batch()
        if "ViewBlueprint:class_identifier" in batch.schema.names:
            views.add(tuple(batch.column(f"ViewBlueprint:{n}")[0][0].as_py()
                            for n in ("class_identifier", "display_name", "space_origin")))
        elif "ViewContents:query" in batch.schema.names:
            ranges.setdefault("queries", []).append(batch.column("ViewContents:query")[0].as_py())
        elif "VisibleTimeRanges:ranges" in batch.schema.names:
            ranges[chunk.entity_path.split("/overrides/")[1]] = batch.column("VisibleTimeRanges:ranges")[0].as_py()
    assert views == {("3D", "map", "world"), ("2D", "RGB and detections", "world/robot/camera"),
                     ("2D", "depth", "world/robot/camera"), ("TimeSeries", "position error (m)", "ate")}
    assert ["$origin/rgb", "$origin/detections"] in ranges.pop("queries")
    # Each trajectory is drawn up to the time cursor (start unbounded, end at the cursor) on both timelines.
    up_to_cursor = [{"timeline": t, "range": {"start": None, "end": 0}} for t in ("frame", "time")]
    assert ranges == {f"world/trajectory/{n}/visualizers": up_to_cursor
                      for n in ("odometry", "estimate", "groundtruth", "corrected", "online")}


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
    from slam.core.errors import InputError
    from slam.io.formats import to_json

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
    from slam.core.trajectory import TumTrajectory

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
    from model.checkpoint import save_checkpoint
    from model.dataset import TrajectoryPair
    from model.settings import TrainSettings
    from model.training import train
    from slam.core.progress import SILENT

    t = np.linspace(0, 2 * np.pi, 200)
    gt = np.column_stack([np.cos(t), np.sin(t), t + np.pi / 2])
    pairs = [TrajectoryPair(f"t{k}", t, gt + [0.1 * k, 0.0, 0.0], gt, {}) for k in range(2)]
    trained = train(pairs[:1], pairs[1:], TrainSettings(architecture="shallow", window=10, epochs=2, patience=2),
                    progress=SILENT)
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


def test_export_map_says_how_far_each_cloud_is_from_the_ground_truths(drift_run: tuple[Path, dict], tmp_path: Path) -> None:
    """Issue 18 §4: map.json's "cloud_error", the mean distance of the estimate's cloud and of the cloud
    along the mapped trajectory to the ground truth's cloud of the same depth frames. The drifting wheel
    odometry's walls land far from the true ones, SLAM's near them."""
    run_dir, _ = drift_run
    out = tmp_path / "map"
    r = slamscope("export-map", str(run_dir), "--trajectory", "odometry", "--out", str(out), "--every", "30",
                  "--voxel", "0.1", "--quiet")
    assert r.returncode == 0, r.stderr
    cloud = json.loads((out / "map.json").read_text())["cloud_error"]
    assert cloud["frames"] == 15 and set(cloud) >= {"estimate", "odometry"}
    assert 0 < cloud["estimate"] < cloud["odometry"], cloud
    assert f"estimate {cloud['estimate']:.3f} m" in r.stdout and f"odometry {cloud['odometry']:.3f} m" in r.stdout
    # Along the ground truth itself there is nothing to compare.
    r = slamscope("export-map", str(run_dir), "--trajectory", "groundtruth", "--out", str(out), "--every", "30", "--quiet")
    assert r.returncode == 0, r.stderr
    assert "cloud_error" not in json.loads((out / "map.json").read_text())


def test_a_recording_of_a_corrected_run_holds_the_corrected_map(drift_run: tuple[Path, dict], tmp_path: Path) -> None:
    """Issue 18 §4: beside the SLAM map, the map re-estimated along the corrected trajectory, each
    landmark from its first frame on (here corrected.txt is a copy of the estimate, so the two agree)."""
    run_dir, _ = drift_run
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    shutil.copy(copy / "estimate.txt", copy / "corrected.txt")
    out = tmp_path / "run.rrd"
    r = slamscope("export-rerun", str(copy), "--out", str(out), "--every", "50")
    assert r.returncode == 0, r.stderr
    frames = _frames_of(out)
    assert frames["/world/landmarks_corrected"] == frames["/world/landmarks"]
    again = reproject_landmarks(open_run(copy).records, open_run(copy).poses("corrected"))
    last = max(frames["/world/landmarks_corrected"])
    positions = _by_frame(out, "/world/landmarks_corrected", "Points3D:positions")[last]
    assert len(positions) == sum(lm.first_frame <= last for lm in again) > 0
