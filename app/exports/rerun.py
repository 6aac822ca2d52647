"""`slamscope export-rerun`: a finished run as a rerun recording (.rrd), frame by frame.

Entities (world frame, z up; the robot's base and camera under `world/robot`):
  world/truth/objects, world/truth/room      simulated sequences: the true objects and the walls (static)
  world/trajectory/{odometry,estimate,online,groundtruth,corrected}   line strips up to the frame: each
                                             logged frame holds the piece since the last one, and the
                                             blueprint shows every piece up to the time cursor
  world/landmarks                            the landmark map after the frame (online iSAM2 positions)
  world/landmarks_corrected                  runs with a corrected trajectory: the map re-estimated along it
                                             (slam.mapping.reproject_landmarks, what `export-map --trajectory
                                             corrected` writes), the landmarks made by the frame
  world/robot                                the base at the estimate's pose
  world/robot/camera                         the mount and the camera as a pinhole
  world/robot/camera/{rgb,depth,detections}  the images (JPEG; 16-bit PNG depth) and the detector's boxes
  world/robot/clusters, world/robot/centroids, world/robot/observations
  ate/{odometry,estimate,corrected}          runs with a ground truth: each pose's position error (m),
                                             slam.metrics.ate's with the run's own alignment
Timelines: `frame` (the sequence's frame index) and `time` (the frame stamps). The file carries a
blueprint: the 3-D map beside the RGB with the boxes, the depth and the ATE plot.
"""

from __future__ import annotations

from contextlib import closing
from datetime import timedelta
from pathlib import Path

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from app.style import TRAJECTORY_COLOURS, label_colour
from slam.core.camera import Camera
from slam.core.errors import InputError
from slam.core.geometry import MOUNT_FORWARD, MOUNT_HEIGHT, R_BASE_CAM, yaw_quat
from slam.core.progress import SILENT, Progress
from slam.core.sequence import Frame, Sequence
from slam.core.types import FrameRecord
from slam.eval.metrics import ate
from slam.io.formats import match_stamps
from slam.io.outputs import OutputKind, atomic_output_file, check_output, register_output, starts_with
from slam.io.prefetch import frames_ahead
from slam.io.runfolder import STAMP_MATCH, Run, open_run
from slam.mapping import reproject_landmarks
from slam.pipeline import run_sequence

RUN_TRAJECTORIES = ("odometry", "estimate", "groundtruth", "corrected")  # the run folder's files; "online" from its records
ATE_TRAJECTORIES = ("odometry", "estimate", "corrected")
EPOCH_STAMPS = 1e8  # stamps above this are Unix times (real sequences), below, seconds from the start
JPEG_QUALITY = 90
# Depth: the reading at the centre of each DEPTH_BLOCK x DEPTH_BLOCK block fills the block, rounded to
# the millimetre, as a 16-bit PNG. The image keeps the pinhole's size, so the viewer back-projects it
# with the camera's own intrinsics, and the repeated pixels cost little. Every pixel, losslessly, the
# depth costs ~200 KB a frame (the Kinect-like noise defeats PNG), 2 x 2 blocks ~70 KB, 4 x 4 blocks
# ~23 KB (150 simulated paper-room frames; bench/bench_rerun.py).
DEPTH_BLOCK = 4
# zlib's run-length strategy: the blocks' repeats are runs; ~4 % smaller and twice as fast as the
# default strategy (rerun's DepthImage.compress, which offers no other) on the same frames.
DEPTH_PNG = [cv2.IMWRITE_PNG_COMPRESSION, 6, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]
# The SDK batches rows into chunks by size only (not every 200 ms, the default, which would make the
# chunking, and the file's size, depend on how fast the frames are logged): fewer, larger chunks.
BATCHER = rr.ChunkBatcherConfig(flush_tick=timedelta(days=1), flush_num_bytes=1 << 20)
RERUN_APPLICATION_ID = "slamscope"
# An .rrd's first message holds its application id as a length-prefixed protobuf string.
RERUN_ID_BYTES = b"\n" + bytes([len(RERUN_APPLICATION_ID)]) + RERUN_APPLICATION_ID.encode()


def _planar_transform(pose: np.ndarray) -> rr.Transform3D:
    return rr.Transform3D(translation=[float(pose[0]), float(pose[1]), 0.0],
                          quaternion=rr.Quaternion(xyzw=yaw_quat(np.array([pose[2]]))[0]))


def _log_static(rec: rr.RecordingStream, camera: Camera, world: dict | None) -> None:
    """What does not change: the axes, the camera's mount and pinhole, the true objects and the room."""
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


def blueprint(trajectories: list[str]) -> rrb.Blueprint:
    """The layout the recording opens on: the 3-D map (each trajectory drawn up to the time cursor)
    beside the RGB with the detector's boxes, the depth and the ATE plot."""
    upto = [rrb.VisibleTimeRange(timeline, start=rrb.TimeRangeBoundary.infinite(),
                                 end=rrb.TimeRangeBoundary.cursor_relative()) for timeline in ("frame", "time")]
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(name="map", origin="world",
                              overrides={f"world/trajectory/{name}": upto for name in trajectories}),
            rrb.Vertical(
                rrb.Spatial2DView(name="RGB and detections", origin="world/robot/camera",
                                  contents=["$origin/rgb", "$origin/detections"]),
                rrb.Spatial2DView(name="depth", origin="world/robot/camera", contents=["$origin/depth"]),
                rrb.TimeSeriesView(name="position error (m)", origin="ate"),
            ),
            column_shares=[3, 2],
        ),
        rrb.TimePanel(timeline="frame", fps=30.0),  # frames are 30 Hz in every sequence slamscope reads
        collapse_panels=True,
    )


RECORDING = register_output(OutputKind("recording", "a slamscope rerun recording", is_file=True,
                                       recognise=starts_with(b"RRF2", RERUN_ID_BYTES)))


def export_run_recording(rundir: Path, out: Path, every: int = 1, sequence_path: Path | None = None,
                         progress: Progress = SILENT) -> dict:
    """`slamscope export-rerun`: a run folder (read back) and the sequence it was made from, recorded."""
    if every < 1:
        raise InputError(f"--every must be at least 1, found {every}")
    inputs = [rundir, sequence_path]
    check_output(out, RECORDING, inputs)
    run = open_run(rundir)
    return export_rerun(run, run_sequence(run, sequence_path), out, every, progress, inputs)


def export_rerun(run: Run, sequence: Sequence, out: Path, every: int = 1, progress: Progress = SILENT,
                 inputs: list[Path | None] | None = None) -> dict:
    """Write the recording of `run` (in memory: read from its folder, or the app's own solution) to a
    temporary file beside `out`, then rename it into place (it may replace only an earlier slamscope
    recording: see slam.io.outputs.check_output)."""
    out = Path(out)
    with atomic_output_file(out, RECORDING, [*(inputs or []), sequence.path]) as tmp:
        # The application id is what RECORDING recognises a recording of ours by.
        rec = rr.RecordingStream(RERUN_APPLICATION_ID, batcher_config=BATCHER)
        try:
            # Encoded in memory and written by Python, not by rerun's file sink: on a full disk that sink's
            # thread died with lines of its own, and the flush raised or blocked, deaf to SIGTERM. The
            # recording is read once, whole (a stream read in pieces holds a manifest per piece).
            stream = rr.binary_stream(recording=rec)
            rec.send_blueprint(blueprint(_trajectory_names(run)), make_active=False, make_default=True)
            logged = _Recorder(rec, run, sequence).log(every, progress)
            rec.flush()
            data = stream.read() or b""
        finally:
            rec.disconnect()
        with open(tmp, "wb") as f:
            f.write(data)
    return {"frames_logged": logged, "frames": len(run.records), "bytes": out.stat().st_size}


def _trajectory_names(run: Run) -> list[str]:
    return [name for name in RUN_TRAJECTORIES if run.has(name)] + ["online"]


def encoded_depth(depth: np.ndarray, block: int = DEPTH_BLOCK) -> rr.EncodedDepthImage:
    """Depth (metres, H x W) as the recording holds it: see DEPTH_BLOCK."""
    h, w = depth.shape
    mm = np.round(np.clip(depth, 0.0, 65.0) * 1000.0).astype(np.uint16)
    # Each pixel takes its block's centre reading (a last, partial block's clamped into the image).
    rows, cols = (np.minimum(np.arange(n) // block * block + block // 2, n - 1) for n in (h, w))
    filled = mm[np.ix_(rows, cols)]
    ok, png = cv2.imencode(".png", np.ascontiguousarray(filled), DEPTH_PNG)
    if not ok:
        raise RuntimeError(f"OpenCV could not encode a {w} x {h} depth image as PNG")
    return rr.EncodedDepthImage(blob=png.tobytes(), media_type="image/png", meter=1000.0)


def _position_errors(run: Run) -> dict[str, np.ndarray]:
    """Each trajectory's position error at the run's frames (nan where none), as metrics.json's ATE
    computes it (slam.metrics.ate, the run's alignment); none without a ground truth."""
    if not run.has("groundtruth"):
        return {}
    truth = run.trajectory("groundtruth")
    align = run.metrics.get("alignment", "none")
    out = {}
    for name in ATE_TRAJECTORIES:
        if not run.has(name):
            continue
        t = run.trajectory(name)
        try:
            err = ate(truth.stamps, truth.xyz, t.stamps, t.xyz, align)
        except ValueError:  # no stamps in common, or too few to align: no plot of this one
            continue
        series = np.full(len(run.records), np.nan)
        i_frame, i_err = match_stamps(run.stamps, err.stamps, STAMP_MATCH)
        series[i_frame] = err.errors[i_err]
        out[name] = series
    return out


class _Recorder:
    """One run logged frame by frame: the trajectories as pieces since the last logged frame, the ATE
    series, the landmark map, the robot, its images and what the front-end made of them."""

    def __init__(self, rec: rr.RecordingStream, run: Run, sequence: Sequence) -> None:
        self.rec, self.run, self.sequence = rec, run, sequence
        # The trajectories as written (each with its own stamps: the ground truth may lack some frames).
        self.strips = {name: (t.stamps, t.xyz) for name, t in
                       ((name, run.trajectory(name)) for name in RUN_TRAJECTORIES if run.has(name))}
        online = np.array([np.full(3, np.nan) if r.estimate is None else r.estimate for r in run.records])
        self.strips["online"] = (run.stamps, np.column_stack([online[:, :2], np.zeros(len(online))]))
        # Where each strip's last logged piece ended: its next piece starts there (a strip re-logged whole
        # at every frame grows the file with the square of the frames).
        self.done = dict.fromkeys(self.strips, 0)
        self.last_point: dict[str, np.ndarray] = {}
        self.errors = _position_errors(run)
        self.poses = run.poses("estimate")
        self.positions: dict[int, np.ndarray] = {}  # landmark id -> latest (x, y)
        self.heights: dict[int, tuple[float, int]] = {}  # landmark id -> (sum of cluster heights, count)
        self.labels: dict[int, str] = {}
        # The corrected map: every landmark re-estimated along the corrected trajectory, shown from its first frame.
        self.corrected_map = reproject_landmarks(run.records, run.poses("corrected")) if run.has("corrected") else []

    def log(self, every: int, progress: Progress) -> int:
        """Every `every`-th frame (and the last) logged; how many were."""
        run, rec = self.run, self.rec
        _log_static(rec, self.sequence.camera, self.sequence.world)
        for name in self.errors:
            rec.log(f"ate/{name}", rr.SeriesLines(colors=[TRAJECTORY_COLOURS[name]], names=[name]), static=True)
        epoch = run.stamps[0] > EPOCH_STAMPS
        last = len(run.records) - 1
        logged_at = [k for k in range(len(run.records)) if k % every == 0 or k == last]
        chosen = set(logged_at)
        # The logged frames' images decode on two threads ahead of their turn (OpenCV releases the GIL).
        wanted = [run.records[k].index for k in logged_at]
        with closing(frames_ahead(self.sequence, lambda _: ("rgb", "depth"), wanted)) as frames, \
                progress.step("export-rerun", len(run.records)) as advance:
            for k, r in enumerate(run.records):
                self._landmarks_seen(r)
                advance()
                if k not in chosen:
                    continue
                rec.set_time("frame", sequence=r.index)
                if epoch:
                    rec.set_time("time", timestamp=r.stamp)
                else:
                    rec.set_time("time", duration=r.stamp)
                self._trajectories(k, r.stamp)
                self._frame(k, r, next(frames))
        return len(logged_at)

    def _landmarks_seen(self, r: FrameRecord) -> None:
        for a in r.associations:
            o = r.observations[a.observation]
            self.labels.setdefault(a.landmark, o.label)
            cluster = r.clusters[o.detection]
            if cluster is not None:
                s, n = self.heights.get(a.landmark, (0.0, 0))
                self.heights[a.landmark] = (s + float(cluster.centroid[2]), n + 1)
        self.positions.update({i: np.asarray(p) for i, p in r.landmarks.items()})

    def _trajectories(self, k: int, stamp: float) -> None:
        for name, (stamps, xyz) in self.strips.items():
            upto = int(np.searchsorted(stamps, stamp + 1e-6, side="right"))
            piece = xyz[self.done[name]:upto]
            piece = piece[np.isfinite(piece).all(axis=1)]
            if name in self.last_point:
                piece = np.vstack([self.last_point[name], piece])
            if len(piece):
                self.last_point[name] = piece[-1]
            self.done[name] = max(self.done[name], upto)
            self.rec.log(f"world/trajectory/{name}", rr.LineStrips3D([piece] if len(piece) > 1 else [],
                                                                     colors=[TRAJECTORY_COLOURS[name]], radii=[0.01]))
        for name, series in self.errors.items():
            if np.isfinite(series[k]):
                self.rec.log(f"ate/{name}", rr.Scalars(series[k]))

    def _frame(self, k: int, r: FrameRecord, frame: Frame) -> None:
        rec, ids, heights, labels = self.rec, sorted(self.positions), self.heights, self.labels
        xyz = [[*self.positions[i][:2], heights[i][0] / heights[i][1] if i in heights else 0.0] for i in ids]
        rec.log("world/landmarks", rr.Points3D(
            np.array(xyz).reshape(-1, 3),
            colors=[label_colour(labels[i]) for i in ids], labels=[f"L{i} {labels[i]}" for i in ids], radii=[0.08]))
        if self.corrected_map:
            made = [lm for lm in self.corrected_map if lm.first_frame <= r.index]
            rec.log("world/landmarks_corrected", rr.Points3D(
                np.array([[*lm.position, lm.height or 0.0] for lm in made]).reshape(-1, 3),
                colors=[TRAJECTORY_COLOURS["corrected"]], labels=[f"L{lm.id} {lm.label} (corrected)" for lm in made],
                radii=[0.06]))
        if np.isfinite(self.poses[k]).all():
            rec.log("world/robot", _planar_transform(self.poses[k]))
        rec.log("world/robot/camera/rgb", rr.Image(frame.rgb()).compress(jpeg_quality=JPEG_QUALITY))
        rec.log("world/robot/camera/depth", encoded_depth(frame.depth()))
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
