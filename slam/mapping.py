"""Maps from a finished run folder (what `slamscope run` writes): the run read back, its
landmarks re-estimated along any of its trajectories, and a voxel-downsampled point cloud of the
depth frames seen from that trajectory. Pure geometry and files; no UI."""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d
from tqdm import tqdm

from slam.associate import observation_information
from slam.errors import InputError
from slam.fileio import TumTrajectory, atomic_directory, read_json, read_tum_trajectory, to_json
from slam.geometry import wrap_angle, yaw_poses
from slam.metrics import MIN_OBSERVATIONS, associate, landmark_position_errors
from slam.pipeline import load_records
from slam.run import open_run_sequence, run_settings_from_dict
from slam.segment import back_project
from slam.sources import Sequence
from slam.types import Camera, FrameRecord, Landmark

TRAJECTORIES = {"estimate": "estimate.txt", "odometry": "odometry.txt", "groundtruth": "groundtruth.txt",
                "corrected": "corrected.txt"}
STAMP_MATCH = 1e-3  # seconds: the run's files write stamps to the microsecond
# Metres and radians: a run's records hold the sequence's poses rounded to 1e-6; odometry noise and other
# trajectories differ by far more.
POSE_MATCH = 1e-4

# A fixed palette (tab10) so a label has the same colour in every export.
PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]


def label_colour(label: str) -> tuple[int, int, int]:
    return PALETTE[zlib.crc32(label.encode()) % len(PALETTE)]


@dataclass
class RunFolder:
    """A run folder read back: its records (one per frame), settings, metrics and final landmarks."""

    path: Path
    records: list[FrameRecord]
    settings: dict
    metrics: dict
    landmarks: list[Landmark]  # landmarks.json (the solution's), as written

    @property
    def stamps(self) -> np.ndarray:
        return np.array([r.stamp for r in self.records])

    def has(self, trajectory: str) -> bool:
        return (self.path / TRAJECTORIES[trajectory]).is_file()

    def trajectory(self, name: str) -> TumTrajectory:
        """One of the run's TUM files (base frame) as written."""
        if name not in TRAJECTORIES:
            raise InputError(f"unknown trajectory {name!r}; expected one of {', '.join(TRAJECTORIES)}")
        path = self.path / TRAJECTORIES[name]
        if not path.is_file():
            raise InputError(f"{self.path}: no {path.name}; the run has no {name} trajectory")
        return read_tum_trajectory(path)

    def poses(self, name: str) -> np.ndarray:
        """(N,3) planar base poses of a trajectory at the run's frames, nan where it has none."""
        return poses_at_frames(self.trajectory(name), self.stamps)

    @property
    def in_world_frame(self) -> bool:
        """Whether the run's own trajectories live in the world frame (a simulated run from its true start)."""
        return self.metrics.get("alignment") == "none"

    def sequence(self, override: Path | None = None) -> Sequence:
        """The sequence the run was made from (settings.json), or `override` where it has moved."""
        if override is None:
            where = self.settings.get("sequence")
            if not where or not Path(where).exists():
                raise InputError(f"{self.path}: its sequence {where!r} is not there (moved, or simulated in memory); "
                                 "pass --sequence PATH")
            override = Path(where)
        sequence = open_run_sequence(override, run_settings_from_dict(self.settings))
        self.check_sequence(sequence, override)
        return sequence

    def check_sequence(self, sequence: Sequence, where: Path) -> None:
        """Refuse a sequence the run was not made from, by the data itself: at every frame of the run the
        sequence's stamp, wheel odometry and ground truth must be what the run recorded. A moved or
        copied sequence passes; another simulation with the same frame times (every simulated sequence
        starts at t = 0, 30 Hz) differs in its odometry noise and trajectory, and is refused."""
        index = np.array([r.index for r in self.records])

        def refuse(frame: int, what: str) -> InputError:
            return InputError(f"{where}: does not match the run {self.path} (at its frame {frame} {what}); "
                              "expected the sequence the run was made from")

        if len(sequence) <= index.max():
            raise refuse(int(index.max()), f"the sequence has only {len(sequence)} frames")
        stamps = np.asarray(sequence.stamps)[index]
        off = np.abs(stamps - self.stamps) > STAMP_MATCH
        if off.any():
            k = int(np.argmax(off))
            raise refuse(int(index[k]), f"the sequence is at t = {stamps[k]:.6f}, the run at t = {self.stamps[k]:.6f}")
        # The pipeline uses the sequence's wheel odometry whenever it has one (visual odometry otherwise),
        # so a run's odometry is the sequence's, copied, at each frame.
        pairs = []
        if sequence.odometry is not None:
            pairs.append(("odometry", np.array([r.odometry for r in self.records]), np.asarray(sequence.odometry)[index]))
        if sequence.ground_truth is not None:
            ran = [k for k, r in enumerate(self.records) if r.ground_truth is not None]
            pairs.append(("ground truth", np.array([self.records[k].ground_truth for k in ran]).reshape(-1, 3),
                          np.asarray(sequence.ground_truth)[index[ran]]))
        for what, recorded, here in pairs:
            diff = np.abs(recorded - here)
            diff[:, 2] = np.abs(wrap_angle(recorded[:, 2] - here[:, 2]))
            off = ~(diff <= POSE_MATCH).all(axis=1)  # nan (no pose there in the sequence) is a mismatch too
            if off.any():
                k = int(np.argmax(off))
                frame = int(index[k]) if what == "odometry" else int(index[ran[k]])
                raise refuse(frame, f"its {what} is {_pose(here[k])}, the run's {_pose(recorded[k])}")


def _pose(p: np.ndarray) -> str:
    return f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})"


def open_run(path: str | Path) -> RunFolder:
    path = Path(path)
    if not path.is_dir():
        raise InputError(f"{path}: run folder not found")
    missing = [n for n in ("estimate.txt", "settings.json", "records/frames.jsonl", "records/clusters.npz")
               if not (path / n).is_file()]
    if missing:
        raise InputError(f"{path}: not a run folder (no {', '.join(missing)}); expected what 'slamscope run --out' writes")
    try:
        records = load_records(path / "records")
    except (OSError, ValueError, KeyError) as e:
        raise InputError(f"{path / 'records'}: cannot read the run's records ({type(e).__name__}: {e})") from None
    if not records:
        raise InputError(f"{path / 'records'}: the run has no frames")
    metrics = read_json(path / "metrics.json") if (path / "metrics.json").is_file() else {}
    landmarks = read_landmarks(path / "landmarks.json") if (path / "landmarks.json").is_file() else []
    return RunFolder(path, records, read_json(path / "settings.json"), metrics, landmarks)


def read_landmarks(path: Path) -> list[Landmark]:
    """A run's landmarks.json (what slam.run.write_run writes: Landmark.as_dict of each), or one InputError."""
    try:
        return [Landmark.from_dict(d) for d in read_json(path).get("landmarks", [])]
    except (AttributeError, KeyError, TypeError, ValueError) as e:
        raise InputError(f"{path}: expected a 'landmarks' list of id, label, position, covariance, observations "
                         f"and first_frame ({type(e).__name__}: {e})") from None


def poses_at_frames(traj: TumTrajectory, stamps: np.ndarray) -> np.ndarray:
    """Planar poses of a base-frame TUM trajectory at `stamps`, nan at the stamps it has no pose for."""
    out = np.full((len(stamps), 3), np.nan)
    i_frame, i_traj = associate(stamps, traj.stamps, STAMP_MATCH)
    out[i_frame] = yaw_poses(traj.xyz[i_traj], traj.quat[i_traj])
    return out


def map_entry(lm: Landmark) -> dict:
    """What map.json holds of a re-estimated landmark: its position with its height, x-y covariance and
    observations (as many digits as map.json has always had)."""
    return {"id": lm.id, "label": lm.label,
            "position": [round(float(v), 5) for v in (*lm.position, lm.height or 0.0)],
            "covariance": [[round(float(v), 8) for v in row] for row in lm.covariance],
            "observations": lm.observations}


def reproject_landmarks(records: list[FrameRecord], poses: np.ndarray) -> list[Landmark]:
    """Each landmark re-estimated from the observations the run associated with it, seen from
    `poses` (one per record, nan where none): the weighted least-squares point, each
    observation's point weighted by its information (range sigma along the ray, bearing sigma
    across it). With the poses fixed this is the landmark's own maximum-likelihood position; its
    covariance is that of x, y given the poses (the observations' sigmas only), its observations and
    first frame those at frames with a pose, its height the mean of its clusters' (0 where none)."""
    info: dict[int, np.ndarray] = {}
    vec: dict[int, np.ndarray] = {}
    heights: dict[int, list[float]] = {}
    labels: dict[int, str] = {}
    counts: dict[int, int] = {}
    first: dict[int, int] = {}
    for r, pose in zip(records, poses, strict=True):
        if not np.isfinite(pose).all():
            continue
        for a in r.associations:
            o = r.observations[a.observation]
            point = o.point_in(pose)
            lam = observation_information(o, pose)
            info[a.landmark] = info.get(a.landmark, np.zeros((2, 2))) + lam
            vec[a.landmark] = vec.get(a.landmark, np.zeros(2)) + lam @ point
            labels.setdefault(a.landmark, o.label)
            first.setdefault(a.landmark, r.index)
            counts[a.landmark] = counts.get(a.landmark, 0) + 1
            cluster = r.clusters[o.detection] if o.detection < len(r.clusters) else None
            heights.setdefault(a.landmark, [])
            if cluster is not None:
                heights[a.landmark].append(float(cluster.centroid[2]))
    out = []
    for k in sorted(info):
        cov = np.linalg.inv(info[k])
        xy = cov @ vec[k]
        z = float(np.mean(heights[k])) if heights[k] else 0.0
        out.append(Landmark(k, labels[k], xy, cov, counts[k], first[k], z))
    return out


def depth_points(depth: np.ndarray, camera: Camera, pose: np.ndarray, stride: int = 2,
                 max_range: float = 4.5) -> tuple[np.ndarray, np.ndarray]:
    """A depth frame back-projected through the camera and the mount into the world at the planar base
    `pose`: points (M,3), and which of the strided pixels (flattened, row-major) they came from."""
    rays = camera.normalized_grid()[::stride, ::stride].reshape(-1, 2)
    z = depth[::stride, ::stride].reshape(-1).astype(np.float64)
    valid = (z > 0) & (z < max_range)
    base = back_project(rays[valid], z[valid])
    c, s = np.cos(pose[2]), np.sin(pose[2])
    world = np.column_stack([pose[0] + c * base[:, 0] - s * base[:, 1], pose[1] + s * base[:, 0] + c * base[:, 1],
                             base[:, 2]])
    return world, valid


def depth_cloud(sequence: Sequence, indices: list[int], poses: np.ndarray, voxel: float = 0.05, stride: int = 2,
                max_range: float = 4.5, progress: bool = False) -> o3d.geometry.PointCloud:
    """The depth frames `indices` back-projected through the camera and the mount from the planar
    base `poses` (one per index), coloured by their RGB, voxel-downsampled (voxel metres)."""
    camera = sequence.camera
    merged = o3d.geometry.PointCloud()
    batch: list[tuple[np.ndarray, np.ndarray]] = []

    def flush() -> None:
        nonlocal merged
        if not batch:
            return
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.concatenate([p for p, _ in batch])))
        cloud.colors = o3d.utility.Vector3dVector(np.concatenate([c for _, c in batch]))
        merged = (merged + cloud.voxel_down_sample(voxel)).voxel_down_sample(voxel)
        batch.clear()

    for i, pose in tqdm(list(zip(indices, poses, strict=True)), desc="cloud", unit="frame", disable=not progress):
        frame = sequence.frame(i)
        depth = frame.depth()
        if depth.shape != (camera.height, camera.width):
            raise InputError(f"{frame.source}: frame {i}'s depth is {depth.shape[1]}x{depth.shape[0]}, the camera's "
                             f"{camera.width}x{camera.height}")
        world, valid = depth_points(depth, camera, pose, stride, max_range)
        colours = frame.rgb()[::stride, ::stride].reshape(-1, 3)[valid] / 255.0
        batch.append((world, colours))
        if len(batch) >= 10:
            flush()
    flush()
    return merged


@dataclass
class MapResult:
    trajectory: str
    landmarks: list[Landmark]
    cloud_points: int
    cloud_frames: int
    errors: dict  # "estimate" and "reprojected": landmark_position_errors, where the world is known
    summary: dict  # what map.json holds


def export_map(run: RunFolder, trajectory: str, out: Path, voxel: float = 0.05, every: int = 10,
               poses: np.ndarray | None = None, source: str | None = None, sequence_path: Path | None = None,
               progress: bool = False) -> MapResult:
    """DIR/map.ply (the depth cloud), DIR/landmarks.ply and DIR/map.json along `trajectory`, atomically.

    `poses` (one per record) replaces the run's own file for that trajectory (e.g. a correction made
    on the fly), with `source` saying where they came from."""
    if voxel <= 0:
        raise InputError(f"--voxel must be positive, found {voxel}")
    if every < 1:
        raise InputError(f"--every must be at least 1, found {every}")
    if poses is None:
        poses = run.poses(trajectory)
        source = TRAJECTORIES[trajectory]
    sequence = run.sequence(sequence_path)
    with_pose = np.isfinite(poses).all(axis=1)
    if not with_pose.any():
        raise InputError(f"{run.path}: the {trajectory} trajectory has no pose at any of the run's frames")
    landmarks = reproject_landmarks(run.records, poses)
    picked = [k for k in range(0, len(run.records), every) if with_pose[k]]
    cloud = depth_cloud(sequence, [run.records[k].index for k in picked], poses[picked], voxel, progress=progress)
    # Landmark errors only where the positions are in the world frame: the ground truth always is;
    # the run's own trajectories only when it started from the true pose (simulated wheel odometry).
    world = sequence.world
    errors = {}
    if world is not None and run.in_world_frame:
        own = landmark_position_errors(run.landmarks, world)
        if own:
            errors["estimate"] = own
    if world is not None and (trajectory == "groundtruth" or run.in_world_frame):
        again = landmark_position_errors(landmarks, world)
        if again:
            errors["reprojected"] = again
    own_positions = {lm.id: lm.position.tolist() for lm in run.landmarks}
    summary = {"run": str(run.path), "trajectory": trajectory, "trajectory_source": source,
               "frame": "world" if trajectory == "groundtruth" or run.in_world_frame else f"the {trajectory} trajectory's own",
               "frames": len(run.records), "frames_with_pose": int(with_pose.sum()),
               "cloud": {"file": "map.ply", "points": len(cloud.points), "frames": len(picked), "every": every,
                         "voxel": voxel},
               "landmarks_file": "landmarks.ply",
               "landmarks": [{**map_entry(lm), "estimate_position": own_positions.get(lm.id)} for lm in landmarks]}
    if errors:
        summary["landmark_error"] = {**errors, "min_observations": MIN_OBSERVATIONS}
    lm_cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(
        np.array([[*lm.position, lm.height] for lm in landmarks]).reshape(-1, 3)))
    lm_cloud.colors = o3d.utility.Vector3dVector(np.array([label_colour(lm.label) for lm in landmarks]).reshape(-1, 3) / 255.0)
    with atomic_directory(out, "map", [run.path, getattr(sequence, "path", None)]) as tmp:
        for name, pc in (("map.ply", cloud), ("landmarks.ply", lm_cloud)):
            if not o3d.io.write_point_cloud(str(tmp / name), pc):
                raise InputError(f"{out / name}: open3d could not write the point cloud")
        (tmp / "map.json").write_text(to_json(summary))
    return MapResult(trajectory, landmarks, len(cloud.points), len(picked), errors, summary)

