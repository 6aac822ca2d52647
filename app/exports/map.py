"""`slamscope export-map`: a run's map along one of its trajectories, fed the run and its sequence in
memory: DIR/map.ply (the depth cloud, slam.mapping.depth_cloud), DIR/landmarks.ply (the landmarks
re-estimated along it, slam.mapping.reproject_landmarks, coloured by label) and DIR/map.json.

Where the run has a ground truth in its own frame, map.json's "cloud_error" says how far the cloud is
from the one the same depth frames make along the ground truth (each point's distance to its nearest
neighbour there, averaged): for the estimate's cloud and, mapping along another trajectory (the
corrected one), for that one too. A doubled, bent wall in the estimate's cloud shows as a larger mean."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from app.style import label_colour
from slam.core.errors import InputError
from slam.core.progress import SILENT, Progress
from slam.core.sequence import Sequence
from slam.core.types import Landmark
from slam.eval.metrics import MIN_OBSERVATIONS, landmark_position_errors
from slam.io.formats import to_json
from slam.io.outputs import OutputKind, atomic_directory, check_output, register_output
from slam.io.runfolder import TRAJECTORIES, Run, open_run, poses_at_frames
from slam.limits import VOXEL
from slam.mapping import depth_cloud, reproject_landmarks
from slam.pipeline import run_sequence

if TYPE_CHECKING:
    import open3d as o3d

MAP = register_output(OutputKind("map", "a map export", ("map.json",)))


def export_run_map(rundir: Path, trajectory: str, out: Path, voxel: float = 0.05, every: int = 10,
                   model: str | Path | None = None, world: str = "paper-room", sequence_path: Path | None = None,
                   progress: Progress = SILENT, force: bool = False) -> MapResult:
    """`slamscope export-map`: a run folder's map along `trajectory`; "corrected" without the run's own
    corrected.txt corrects its estimate with `model` (default: the shipped model for `world`), refused
    for a run of another robot than the model learned unless `force` (model.robot)."""
    check_output(out, MAP, [rundir, sequence_path])
    run = open_run(rundir)
    poses, source, note = None, None, None
    if trajectory == "corrected" and not run.has("corrected"):
        poses, source, note = _corrected_poses(run, model, world, force, sequence_path)
    result = export_map(run, run_sequence(run, sequence_path), trajectory, out, voxel, every, poses, source, progress)
    result.note = note
    return result


def _corrected_poses(run: Run, model: str | Path | None, world: str, force: bool,
                     sequence: Path | None) -> tuple[np.ndarray, str, str | None]:
    """The run's estimate corrected by a model (model.correction.correct_run), at its frames, where
    they came from, and the robot check's line (model.correction.run_robot_check)."""
    from model.checkpoint import load_checkpoint
    from model.correction import correct_run, run_robot_check
    from model.shipped import model_path

    try:
        path = model_path(model or world)
    except InputError as e:
        raise InputError(f"{run.where}: no corrected.txt to map along, and {e} (or write corrected.txt with "
                         "'slamscope correct')") from None
    trained = load_checkpoint(path)
    note = run_robot_check(str(model or world) if path.name != Path(str(model or world)).name else path.name, trained, run,
                           force, sequence)
    fixed = correct_run(trained, run)
    return poses_at_frames(fixed, run.stamps), f"estimate.txt corrected by {path}", note


def map_entry(lm: Landmark) -> dict:
    """What map.json holds of a re-estimated landmark: its position with its height, x-y covariance and
    observations (as many digits as map.json has always had)."""
    return {"id": lm.id, "label": lm.label,
            "position": [round(float(v), 5) for v in (*lm.position, lm.height or 0.0)],
            "covariance": [[round(float(v), 8) for v in row] for row in lm.covariance],
            "observations": lm.observations}




def write_ply(path: Path, points: np.ndarray, colours: np.ndarray) -> None:
    """A binary PLY of points (N,3) and their colours (N,3 in 0-1; none where empty), as open3d writes
    one, written by Python: an empty cloud (a run with no landmark) is a valid file too, and a full
    disk is one OSError (open3d's RPly printed a line per point and returned False)."""
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")] + ([("red", "u1"), ("green", "u1"), ("blue", "u1")]
                                                          if len(colours) else [])
    rows = np.zeros(len(points), dtype=fields)
    for k, axis in enumerate("xyz"):
        rows[axis] = points[:, k] if len(points) else []
    for k, channel in enumerate(("red", "green", "blue") if len(colours) else ()):
        rows[channel] = np.clip(np.rint(colours[:, k] * 255), 0, 255)
    types = {"<f8": "double", "u1": "uchar"}
    header = ["ply", "format binary_little_endian 1.0", "comment slamscope export-map", f"element vertex {len(points)}",
              *(f"property {types[t]} {name}" for name, t in fields), "end_header"]
    with open(path, "wb") as f:
        f.write(("\n".join(header) + "\n").encode())
        f.write(rows.tobytes())


@dataclass
class MapResult:
    trajectory: str
    landmarks: list[Landmark]
    cloud_points: int
    cloud_frames: int
    errors: dict  # "estimate" and "reprojected": landmark_position_errors, where the world is known
    summary: dict  # what map.json holds
    note: str | None = None  # the correction model's robot check (model.robot), where a model corrected it


def export_map(run: Run, sequence: Sequence, trajectory: str, out: Path, voxel: float = 0.05, every: int = 10,
               poses: np.ndarray | None = None, source: str | None = None, progress: Progress = SILENT) -> MapResult:
    """DIR/map.ply (the depth cloud), DIR/landmarks.ply and DIR/map.json along `trajectory`, atomically.

    `sequence` is the run's (pipeline.run_sequence checks it); `poses` (one per record) replace the run's
    own trajectory of that name (e.g. a correction made on the fly), with `source` saying where they
    came from."""
    if not VOXEL.holds(voxel):
        raise InputError(f"--voxel must be {VOXEL.expected}, found {voxel}")
    if every < 1:
        raise InputError(f"--every must be at least 1, found {every}")
    if poses is None:
        poses = run.poses(trajectory)
        source = TRAJECTORIES[trajectory]
    with_pose = np.isfinite(poses).all(axis=1)
    if not with_pose.any():
        raise InputError(f"{run.where}: the {trajectory} trajectory has no pose at any of the run's frames")
    landmarks = reproject_landmarks(run.records, poses)
    picked = [k for k in range(0, len(run.records), every) if with_pose[k]]
    references = _cloud_references(run, trajectory, poses, picked)
    parts = 1 + len(references)
    cloud = depth_cloud(sequence, [run.records[k].index for k in picked], poses[picked], voxel,
                        progress=_share_of(progress, 0, parts))
    errors = _landmark_errors(run, trajectory, landmarks, sequence.world)
    summary = _summary(run, trajectory, source, landmarks, errors, with_pose, len(cloud.points), len(picked), every, voxel)
    if references:
        summary["cloud_error"] = _cloud_error(sequence, run, trajectory, poses, cloud, picked, references, voxel, progress,
                                              parts)
    lm_points = np.array([[*lm.position, lm.height] for lm in landmarks], dtype=float).reshape(-1, 3)
    lm_colours = np.array([label_colour(lm.label) for lm in landmarks], dtype=float).reshape(-1, 3) / 255.0
    with atomic_directory(out, MAP, [run.path, sequence.path]) as tmp:
        write_ply(tmp / "map.ply", np.asarray(cloud.points), np.asarray(cloud.colors))
        write_ply(tmp / "landmarks.ply", lm_points, lm_colours)
        (tmp / "map.json").write_text(to_json(summary))
    return MapResult(trajectory, landmarks, len(cloud.points), len(picked), errors, summary)


def _cloud_references(run: Run, trajectory: str, poses: np.ndarray, picked: list[int]) -> dict[str, np.ndarray]:
    """The poses of the clouds `cloud_error` compares, at the frames picked for the map where all of them
    have one: the ground truth's and, mapping along another trajectory, the estimate's. None where the
    run has no ground truth, maps along it, or its trajectories are not in the world frame."""
    if trajectory == "groundtruth" or not run.has("groundtruth") or not run.in_world_frame:
        return {}
    out = {"groundtruth": run.poses("groundtruth")}
    if trajectory != "estimate":
        out["estimate"] = run.poses("estimate")
    return out


def _share_of(progress: Progress, part: int, parts: int) -> Progress:
    """`progress` hearing one of `parts` clouds as that share of the whole export."""
    if progress.listener is None:
        return progress
    listener = progress.listener
    return Progress(lambda _, share: listener("export-map", (part + share) / parts), progress.bar, progress.unit)


def _cloud_error(sequence: Sequence, run: Run, trajectory: str, poses: np.ndarray, cloud: o3d.geometry.PointCloud,
                 picked: list[int], references: dict[str, np.ndarray], voxel: float, progress: Progress,
                 parts: int) -> dict:
    """Each cloud's mean distance (m) to the ground truth's cloud of the same depth frames (map.json's
    "cloud_error"): the map's frames where every compared trajectory has a pose."""
    common = [k for k in picked if all(np.isfinite(p[k]).all() for p in references.values())]
    clouds = {trajectory: cloud} if common == picked else {}
    wanted = {**({} if clouds else {trajectory: poses}), **references}
    for part, (name, along) in enumerate(wanted.items(), start=1):
        clouds[name] = depth_cloud(sequence, [run.records[k].index for k in common], along[common], voxel,
                                   progress=_share_of(progress, min(part, parts - 1), parts))
    truth = clouds.pop("groundtruth")
    out: dict = {"reference": "the cloud the same depth frames make along the ground truth", "frames": len(common)}
    for name in dict.fromkeys(("estimate", trajectory)):
        if len(clouds[name].points) and len(truth.points):
            out[name] = round(float(np.mean(clouds[name].compute_point_cloud_distance(truth))), 5)
    return out


def _landmark_errors(run: Run, trajectory: str, landmarks: list[Landmark], world: dict | None) -> dict:
    """The run's own landmarks' and the re-estimated ones' errors against the true objects, only where the
    positions are in the world frame: the ground truth always is; the run's own trajectories only when
    it started from the true pose (simulated wheel odometry)."""
    errors = {}
    if world is not None and run.in_world_frame:
        own = landmark_position_errors(run.landmarks, world)
        if own:
            errors["estimate"] = own
    if world is not None and (trajectory == "groundtruth" or run.in_world_frame):
        again = landmark_position_errors(landmarks, world)
        if again:
            errors["reprojected"] = again
    return errors


def _summary(run: Run, trajectory: str, source: str | None, landmarks: list[Landmark], errors: dict,
             with_pose: np.ndarray, points: int, frames: int, every: int, voxel: float) -> dict:
    """What map.json holds."""
    own_positions = {lm.id: lm.position.tolist() for lm in run.landmarks}
    summary = {"run": str(run.path), "trajectory": trajectory, "trajectory_source": source,
               "frame": "world" if trajectory == "groundtruth" or run.in_world_frame else f"the {trajectory} trajectory's own",
               "frames": len(run.records), "frames_with_pose": int(with_pose.sum()),
               "cloud": {"file": "map.ply", "points": points, "frames": frames, "every": every, "voxel": voxel},
               "landmarks_file": "landmarks.ply",
               "landmarks": [{**map_entry(lm), "estimate_position": own_positions.get(lm.id)} for lm in landmarks]}
    if errors:
        summary["landmark_error"] = {**errors, "min_observations": MIN_OBSERVATIONS}
    return summary
