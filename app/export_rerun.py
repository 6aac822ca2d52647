"""`slamscope export-rerun`: a finished run as a rerun recording (.rrd), frame by frame.

Entities (world frame, z up; the robot's base and camera under `world/robot`):
  world/truth/objects, world/truth/room      simulated sequences: the true objects and the walls (static)
  world/trajectory/{odometry,estimate,online,groundtruth,corrected}   line strips up to the frame
  world/landmarks                            the landmark map after the frame (online iSAM2 positions)
  world/robot                                the base at the estimate's pose
  world/robot/camera                         the mount and the camera as a pinhole
  world/robot/camera/{rgb,depth,detections}  the images and the detector's boxes
  world/robot/clusters, world/robot/centroids, world/robot/observations
Timelines: `frame` (the sequence's frame index) and `time` (the frame stamps).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
from tqdm import tqdm

from slam.errors import InputError
from slam.fileio import RERUN_APPLICATION_ID, atomic_output_file, check_output
from slam.geometry import MOUNT_FORWARD, MOUNT_HEIGHT, R_BASE_CAM, yaw_quat
from slam.mapping import RunFolder, label_colour, open_run
from slam.types import Camera

TRAJECTORY_COLOURS = {"odometry": (230, 80, 60), "estimate": (40, 120, 230), "online": (140, 180, 250),
                      "groundtruth": (40, 180, 80), "corrected": (200, 60, 200)}
EPOCH_STAMPS = 1e8  # stamps above this are Unix times (real sequences), below, seconds from the start


def _planar_transform(pose: np.ndarray) -> rr.Transform3D:
    return rr.Transform3D(translation=[float(pose[0]), float(pose[1]), 0.0],
                          quaternion=rr.Quaternion(xyzw=yaw_quat(np.array([pose[2]]))[0]))


def _log_static(rec: rr.RecordingStream, camera: Camera, world: dict | None) -> None:
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    rec.log("world/robot/camera", rr.Transform3D(translation=[MOUNT_FORWARD, 0.0, MOUNT_HEIGHT], mat3x3=R_BASE_CAM),
            static=True)
    rec.log("world/robot/camera", rr.Pinhole(image_from_camera=camera.matrix, resolution=[camera.width, camera.height],
                                             camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.5), static=True)
    if world is None:
        return
    objects = world["objects"]
    if objects:
        rec.log("world/truth/objects", rr.Boxes3D(
            centers=[[o["x"], o["y"], o.get("elevation", 0.0) + o["size"][2] / 2] for o in objects],
            half_sizes=[[s / 2 for s in o["size"]] for o in objects],
            rotation_axis_angles=[rr.RotationAxisAngle(axis=[0, 0, 1], radians=o.get("yaw", 0.0) - np.pi / 2)
                                  for o in objects],
            colors=[label_colour(o["label"]) for o in objects], labels=[f"{o['label']} #{o['id']}" for o in objects]),
            static=True)
    if "bounds" in world:
        x0, y0, x1, y1 = world["bounds"]
        rec.log("world/truth/room", rr.LineStrips3D([[[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0], [x0, y0, 0]]],
                                                    colors=[(160, 160, 160)]), static=True)


def export_rerun(rundir: Path, out: Path, every: int = 1, sequence_path: Path | None = None,
                 progress: bool = True) -> dict:
    """Write the recording to a temporary file beside `out`, then rename it into place (it may
    replace only an earlier slamscope recording: see slam.fileio.check_output)."""
    if every < 1:
        raise InputError(f"--every must be at least 1, found {every}")
    inputs = [rundir, sequence_path]
    check_output(out, "recording", inputs)
    run = open_run(rundir)
    sequence = run.sequence(sequence_path)
    out = Path(out)
    with atomic_output_file(out, "recording", [*inputs, getattr(sequence, "path", None)]) as tmp:
        rec = rr.RecordingStream(RERUN_APPLICATION_ID)  # the id check_output recognises a recording of ours by
        try:
            rec.save(tmp)
            logged = _log_run(rec, run, sequence, every, progress)
            rec.flush()
        finally:
            rec.disconnect()
    return {"frames_logged": logged, "frames": len(run.records), "bytes": out.stat().st_size}


def _log_run(rec: rr.RecordingStream, run: RunFolder, sequence, every: int, progress: bool) -> int:
    camera = sequence.camera
    _log_static(rec, camera, sequence.world)
    # The trajectories as written (each with its own stamps: the ground truth may lack some frames).
    trajectories = {name: run.trajectory(name) for name in ("odometry", "estimate", "groundtruth", "corrected")
                    if run.has(name)}
    strips = {name: (t.stamps, t.xyz) for name, t in trajectories.items()}
    online = np.array([np.full(3, np.nan) if r.estimate is None else r.estimate for r in run.records])
    strips["online"] = (run.stamps, np.column_stack([online[:, :2], np.zeros(len(online))]))
    poses = run.poses("estimate")
    epoch = run.stamps[0] > EPOCH_STAMPS
    positions: dict[int, np.ndarray] = {}  # landmark id -> latest (x, y)
    heights: dict[int, tuple[float, int]] = {}  # landmark id -> (sum of cluster heights, count)
    labels: dict[int, str] = {}
    last = len(run.records) - 1
    logged = 0
    for k, r in enumerate(tqdm(run.records, desc="export-rerun", unit="frame", disable=not progress)):
        for a in r.associations:
            o = r.observations[a.observation]
            labels.setdefault(a.landmark, o.label)
            cluster = r.clusters[o.detection]
            if cluster is not None:
                s, n = heights.get(a.landmark, (0.0, 0))
                heights[a.landmark] = (s + float(cluster.centroid[2]), n + 1)
        positions.update({i: np.asarray(p) for i, p in r.landmarks.items()})
        if k % every and k != last:
            continue
        logged += 1
        rec.set_time("frame", sequence=r.index)
        if epoch:
            rec.set_time("time", timestamp=r.stamp)
        else:
            rec.set_time("time", duration=r.stamp)
        for name, (stamps, xyz) in strips.items():
            upto = xyz[: np.searchsorted(stamps, r.stamp + 1e-6, side="right")]
            upto = upto[np.isfinite(upto).all(axis=1)]
            rec.log(f"world/trajectory/{name}", rr.LineStrips3D([upto] if len(upto) > 1 else [],
                                                                colors=[TRAJECTORY_COLOURS[name]], radii=[0.01]))
        ids = sorted(positions)
        rec.log("world/landmarks", rr.Points3D(
            np.array([[*positions[i][:2], heights[i][0] / heights[i][1] if i in heights else 0.0] for i in ids]).reshape(-1, 3),
            colors=[label_colour(labels[i]) for i in ids], labels=[f"L{i} {labels[i]}" for i in ids], radii=[0.08]))
        if np.isfinite(poses[k]).all():
            rec.log("world/robot", _planar_transform(poses[k]))
        frame = sequence.frame(r.index)
        rec.log("world/robot/camera/rgb", rr.Image(frame.rgb()).compress(jpeg_quality=90))
        depth_mm = np.round(np.clip(frame.depth(), 0.0, 65.0) * 1000.0).astype(np.uint16)
        rec.log("world/robot/camera/depth", rr.DepthImage(depth_mm, meter=1000.0))
        dets = r.detections
        rec.log("world/robot/camera/detections", rr.Boxes2D(
            array=np.array([d.box for d in dets], dtype=np.float32).reshape(-1, 4), array_format=rr.Box2DFormat.XYXY,
            labels=[f"{d.label} {d.score:.2f}" for d in dets], colors=[label_colour(d.label) for d in dets]))
        clusters = [(d, c) for d, c in zip(dets, r.clusters, strict=True) if c is not None]
        rec.log("world/robot/clusters", rr.Points3D(
            np.concatenate([c.points for _, c in clusters]) if clusters else np.zeros((0, 3)),
            colors=np.concatenate([np.tile(label_colour(d.label), (len(c.points), 1)) for d, c in clusters])
            if clusters else np.zeros((0, 3), np.uint8), radii=[0.01]))
        rec.log("world/robot/centroids", rr.Points3D(
            np.array([c.centroid for _, c in clusters]).reshape(-1, 3), colors=[label_colour(d.label) for d, _ in clusters],
            labels=[d.label for d, _ in clusters], radii=[0.05]))
        assoc = {a.observation: a for a in r.associations}
        obs = r.observations
        rec.log("world/robot/observations", rr.Arrows3D(
            vectors=np.array([[o.range * np.cos(o.bearing), o.range * np.sin(o.bearing), 0.0] for o in obs]).reshape(-1, 3),
            colors=[label_colour(o.label) for o in obs], radii=[0.01],
            labels=[f"L{assoc[j].landmark}{' new' if assoc[j].new else ''}" if j in assoc else o.label
                    for j, o in enumerate(obs)]))
    return logged
