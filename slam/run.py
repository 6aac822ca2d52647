"""`slamscope run`: the whole pipeline over a sequence, written to a run folder atomically."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from slam.associate import AssociationSettings
from slam.backend import BackendSettings
from slam.detect import Detector, SimulatedDetector, SimulatedDetectorSettings
from slam.errors import InputError
from slam.fileio import TumTrajectory, atomic_directory, format_tum_trajectory, to_json
from slam.geometry import yaw_quat
from slam.metrics import TrajectoryError, ate, rpe
from slam.pipeline import FrontEnd, Solution, default_cache_dir, run_frontend, save_records, solve
from slam.segment import EuclideanClusterSegmenter, ObservationSettings, SegmentationSettings
from slam.sources import Sequence, open_sequence
from slam.yolo import YoloSettings


@dataclass
class RunSettings:
    detector: SimulatedDetectorSettings = field(default_factory=SimulatedDetectorSettings)
    segmentation: SegmentationSettings = field(default_factory=SegmentationSettings)
    observation: ObservationSettings = field(default_factory=ObservationSettings)
    association: AssociationSettings = field(default_factory=AssociationSettings)
    backend: BackendSettings = field(default_factory=BackendSettings)
    align: str | None = None  # None: "none" for simulated sequences (known start), else "se2"
    detector_name: str = "auto"
    yolo: YoloSettings = field(default_factory=YoloSettings)
    classes: str | None = None  # class names file for an ONNX detector
    camera_file: Path | None = None  # intrinsics that override the sequence's
    topics: dict[str, str] | None = None  # ROS bag topic names that override the TUM ones
    preset: str | None = None  # slam.presets: the bundle the settings started from


def make_detector(sequence: Sequence, settings: RunSettings, cache_dir: Path | None) -> Detector:
    """The detector by name: 'simulated' (needs a simulated sequence), 'yolo' (YOLOv3-tiny),
    'onnx:PATH' (a YOLOv5/YOLOv8 ONNX export, with --classes), or 'auto' (simulated where the
    sequence has its world, else yolo)."""
    name = settings.detector_name
    if name == "auto":
        name = "simulated" if sequence.world is not None else "yolo"
    if name == "simulated":
        if sequence.world is None:
            raise InputError(f"{sequence.name}: the simulated detector needs a simulated sequence (world.json); "
                             "use --detector yolo")
        labels = {int(o["id"]): str(o["label"]) for o in sequence.world["objects"]}
        return SimulatedDetector(labels, settings.detector)
    from slam.yolo import YoloDetector

    if name == "yolo":
        from slam.weights import weights_dir

        # Weights live in the user's cache whatever folder the front-end cache uses.
        return YoloDetector(weights_dir(default_cache_dir()), settings.yolo)
    if name.startswith("onnx:"):
        return YoloDetector.from_onnx(Path(name[5:]), settings.classes, settings.yolo)
    raise InputError(f"unknown detector {name!r}; expected auto, simulated, yolo or onnx:PATH")


def frontend_for(sequence: Sequence, settings: RunSettings, cache_dir: Path | None, progress: bool) -> FrontEnd:
    detector = make_detector(sequence, settings, cache_dir)
    segmenter = EuclideanClusterSegmenter(sequence.camera, settings.segmentation)
    return run_frontend(sequence, detector, segmenter, settings.observation, cache_dir, progress)


def planar_tum(stamps: np.ndarray, poses: np.ndarray) -> TumTrajectory:
    return TumTrajectory(stamps, np.column_stack([poses[:, :2], np.zeros(len(poses))]), yaw_quat(poses[:, 2]))


def ground_truth_tum(solution: Solution) -> TumTrajectory | None:
    """The ground truth at the frames that have one (base frame, z = 0), or None."""
    rows = [(r.stamp, r.ground_truth) for r in solution.records if r.ground_truth is not None]
    if not rows:
        return None
    return planar_tum(np.array([t for t, _ in rows]), np.array([g for _, g in rows]))


def trajectory_errors(solution: Solution, align: str) -> dict[str, TrajectoryError]:
    """ATE of odometry and SLAM against ground truth (base frame, x-y), where there is ground truth."""
    gt = ground_truth_tum(solution)
    if gt is None:
        return {}
    out = {}
    for name, poses in (("odometry", solution.odometry), ("slam", solution.trajectory)):
        out[name] = ate(gt.stamps, gt.xyz, solution.stamps, planar_tum(solution.stamps, poses).xyz, align)
    return out


def relative_errors(solution: Solution) -> dict[str, TrajectoryError]:
    """RPE (translation, one frame apart) of odometry and SLAM against ground truth."""
    gt = ground_truth_tum(solution)
    if gt is None or len(gt) < 2:
        return {}
    out = {}
    for name, poses in (("odometry", solution.odometry), ("slam", solution.trajectory)):
        est = planar_tum(solution.stamps, poses)
        out[name] = rpe(gt.stamps, gt.xyz, gt.quat, est.stamps, est.xyz, est.quat)
    return out


def landmark_errors(solution: Solution, world: dict | None) -> dict | None:
    """Simulated sequences: each landmark's distance to the nearest true object of its label."""
    from slam.mapping import landmark_position_errors

    return landmark_position_errors([(lm.label, lm.position, lm.observations) for lm in solution.landmarks], world)


def write_run(solution: Solution, sequence: Sequence, settings: RunSettings, out: Path, timing: dict,
              odometry_source: str = "wheel") -> dict:
    # Simulated wheel odometry starts at the true first pose, so the run lives in the world frame;
    # anything else (visual odometry, a real robot's odom frame) is aligned in the plane first.
    known_start = sequence.world is not None and odometry_source == "wheel"
    align = settings.align or ("none" if known_start else "se2")
    errors = trajectory_errors(solution, align)
    metrics: dict = {"frames": len(solution.records), "landmarks": len(solution.landmarks),
                     "observations": sum(len(r.observations) for r in solution.records),
                     "new_landmarks_per_frame": len(solution.landmarks) / max(1, len(solution.records)),
                     "alignment": align, "frame": "robot base, x-y plane", "odometry_source": odometry_source}
    for name, err in errors.items():
        metrics[name] = {"ate_mean": err.stats.mean, "ate_rmse": err.stats.rmse, **err.summary()}
    for name, err in relative_errors(solution).items():
        metrics[name]["rpe"] = {"delta_frames": 1, **err.stats.as_dict()}
    lm_err = landmark_errors(solution, sequence.world) if align == "none" else None
    if lm_err:
        metrics["landmark_error"] = lm_err
    metrics["timing"] = timing
    with atomic_directory(out, "run", [getattr(sequence, "path", None)]) as tmp:
        stamps = solution.stamps
        (tmp / "estimate.txt").write_text(format_tum_trajectory(planar_tum(stamps, solution.trajectory),
                                                                "slamscope iSAM2 estimate: robot base in the world"))
        (tmp / "odometry.txt").write_text(format_tum_trajectory(planar_tum(stamps, solution.odometry),
                                                                "odometry used by the run: robot base"))
        gt = ground_truth_tum(solution)
        if gt is not None:
            (tmp / "groundtruth.txt").write_text(format_tum_trajectory(gt, "ground truth at the frames: robot base in the world"))
        (tmp / "landmarks.json").write_text(to_json({"landmarks": [lm.as_dict() for lm in solution.landmarks]}))
        save_records(solution.records, tmp / "records")
        if solution.pose_covariances is not None:
            np.save(tmp / "pose_covariances.npy", solution.pose_covariances)
        (tmp / "settings.json").write_text(to_json({"sequence": str(getattr(sequence, "path", sequence.name)),
                                                    **asdict(settings), **solution.settings}))
        (tmp / "metrics.json").write_text(to_json(metrics))
    return metrics


def run(sequence_path: str | Path, out: str | Path, settings: RunSettings | None = None,
        cache_dir: Path | None = None, use_cache: bool = True,
        progress: bool = True) -> tuple[dict, dict[str, TrajectoryError]]:
    """Front-end (cached unless use_cache is False), back-end, outputs; returns metrics and ATEs."""
    settings = settings or RunSettings()
    sequence = open_sequence(sequence_path, settings.camera_file, settings.topics)
    cache_dir = (cache_dir or default_cache_dir()) if use_cache else None
    t0 = time.perf_counter()
    frontend = frontend_for(sequence, settings, cache_dir, progress)
    t1 = time.perf_counter()
    solution = solve(frontend, settings.association, settings.backend, progress)
    t2 = time.perf_counter()
    timing = {"frontend_s": round(t1 - t0, 3), "backend_s": round(t2 - t1, 3)}
    metrics = write_run(solution, sequence, settings, Path(out), timing, frontend.odometry_source)
    return metrics, trajectory_errors(solution, metrics["alignment"])




def run_settings_from_dict(d: dict) -> RunSettings:
    """The inverse of `asdict(RunSettings)`, as kept in a run's settings.json or a session; keys it
    does not know (a newer writer's) are left out."""
    settings = RunSettings()
    for name in RunSettings.__dataclass_fields__:
        if name not in d:
            continue
        current = getattr(settings, name)
        value = d[name]
        if hasattr(current, "__dataclass_fields__") and isinstance(value, dict):
            known = {k: v for k, v in value.items() if k in current.__dataclass_fields__}
            setattr(settings, name, type(current)(**known))
        elif name == "camera_file":
            settings.camera_file = Path(value) if value else None
        else:
            setattr(settings, name, value)
    return settings
