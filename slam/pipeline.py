"""`slamscope run`: the whole pipeline over a sequence, written to a run folder atomically."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from slam.associate import AssociationSettings
from slam.backend import BackendSettings
from slam.detect import Detector, SimulatedDetector, SimulatedDetectorSettings
from slam.errors import InputError, warn
from slam.fileio import TumTrajectory, atomic_directory, format_tum_trajectory, to_json
from slam.geometry import Planarity, planarity, yaw_quat
from slam.metrics import TrajectoryError, ate, landmark_position_errors, rpe
from slam.pipeline import FrontEnd, Solution, default_cache_dir, run_frontend, save_records, solve
from slam.segment import EuclideanClusterSegmenter, ObservationSettings, SegmentationSettings
from slam.sources import Sequence, depth_scale_hint, open_sequence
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
    depth_scale: float | None = None  # depth PNG units per metre (None: the camera file's, else TUM's 5000)
    restamp: float | None = None  # Hz: stamp frame i at i / restamp (lists whose stamps are unusable)
    preset: str | None = None  # slam.presets: the bundle the settings started from


def open_run_sequence(path: str | Path, settings: RunSettings) -> Sequence:
    """The sequence read the way the run settings say (camera file, bag topics, depth scale,
    re-stamping): the one way a run, the app and the exports open a run's sequence."""
    return open_sequence(path, settings.camera_file, settings.topics, settings.depth_scale, settings.restamp)


def detector_name(sequence: Sequence, settings: RunSettings) -> str:
    """The detector the settings name for the sequence ('auto' resolved: simulated where the sequence
    has its world, else yolo)."""
    if settings.detector_name == "auto":
        return "simulated" if sequence.world is not None else "yolo"
    return settings.detector_name


def make_detector(sequence: Sequence, settings: RunSettings) -> Detector:
    """The detector by name: 'simulated' (needs a simulated sequence), 'yolo' (YOLOv3-tiny),
    'onnx:PATH' (a YOLOv5/YOLOv8 ONNX export, with --classes), or 'auto' (simulated where the
    sequence has its world, else yolo)."""
    name = detector_name(sequence, settings)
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


def frontend_for(sequence: Sequence, settings: RunSettings, cache_dir: Path | None, progress: bool,
                 report: Callable[[str, float], None] | None = None) -> FrontEnd:
    detector = make_detector(sequence, settings)
    segmenter = EuclideanClusterSegmenter(sequence.camera, settings.segmentation)
    return run_frontend(sequence, detector, segmenter, settings.observation, cache_dir, progress, report)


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
    return landmark_position_errors(solution.landmarks, world)


def camera_planarity(sequence: Sequence, solution: Solution) -> tuple[str, Planarity] | None:
    """How far the camera strays from the planar robot model, and from what: the ground truth's camera
    poses where the sequence has them, else the visual odometry's SE(3) estimate (relative to the
    first frame, taken as level); None with wheel odometry and no 3-D ground truth."""
    truth = getattr(sequence, "ground_truth_camera", None)  # TUM folders and archives keep it
    if truth is not None and len(truth):
        return "ground truth", planarity(truth.xyz, truth.quat)
    poses = np.array([r.camera_pose for r in solution.records if r.camera_pose is not None])
    if len(poses):
        return "visual odometry", planarity(poses[:, :3], poses[:, 3:])
    return None


def planarity_warning(sequence: Sequence, found: tuple[str, Planarity] | None) -> str | None:
    if found is None or found[1].holds:
        return None
    source, p = found
    return (f"{sequence.name}: the camera is not on a planar robot (from the {source}): it moves {p.height_offset:.2f} m "
            f"off its mean height, pitches up to {p.pitch:.0f} deg and rolls up to {p.roll:.0f} deg (the model allows "
            "0.3 m and 20 deg); the run goes on with the planar model, so expect larger errors")


def robustness_metrics(solution: Solution) -> dict:
    """What the run did about bad input: visual odometry failures (weak motion priors), observations
    rejected for their range, back-end repairs. Empty where nothing happened and there is no visual odometry."""
    out: dict = {}
    failed = [(r.index, r.odometry_failure) for r in solution.records if r.odometry_failure is not None]
    if any(r.camera_pose is not None for r in solution.records) or failed:
        reasons: dict[str, int] = {}
        for _, why in failed:
            kind = why.split(" (")[0]
            reasons[kind] = reasons.get(kind, 0) + 1
        out["visual_odometry"] = {"failures": len(failed), "frames": [i for i, _ in failed], "reasons": reasons}
    clusters = sum(c is not None for r in solution.records for c in r.clusters)
    rejected = clusters - sum(len(r.observations) for r in solution.records)
    if rejected:
        out["observations_rejected"] = rejected  # clusters at a range no camera measures
    if solution.repairs:
        out["backend_repairs"] = [r.as_dict() for r in solution.repairs]
    return out


def write_run(solution: Solution, sequence: Sequence, settings: RunSettings, out: Path, timing: dict,
              odometry_source: str = "wheel", warnings: list[str] | None = None) -> dict:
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
    metrics.update(robustness_metrics(solution))
    found = camera_planarity(sequence, solution)
    if found is not None:
        metrics["planarity"] = {"source": found[0], **found[1].as_dict()}
    if warnings:
        metrics["warnings"] = warnings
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
    sequence = open_run_sequence(sequence_path, settings)
    # Warned as soon as found (a long front-end follows) and kept in metrics.json.
    warnings = [warn(w) for w in [*getattr(sequence, "warnings", []), depth_scale_hint(sequence)] if w]
    cache_dir = (cache_dir or default_cache_dir()) if use_cache else None
    t0 = time.perf_counter()
    frontend = frontend_for(sequence, settings, cache_dir, progress)
    t1 = time.perf_counter()
    solution = solve(frontend, settings.association, settings.backend, progress)
    t2 = time.perf_counter()
    failed = [r.index for r in solution.records if r.odometry_failure is not None]
    if failed:
        shown = ", ".join(map(str, failed[:8])) + (", ..." if len(failed) > 8 else "")
        warnings.append(warn(f"{sequence.name}: visual odometry failed on {len(failed)} of {len(solution.records)} "
                             f"frames ({shown}); they have a weak motion prior"))
    warnings += [f"frame {r.frame}: the back-end found an indeterminate system near {r.variable}; {r.action}"
                 for r in solution.repairs]  # (warned by the back-end as it found them)
    planar = planarity_warning(sequence, camera_planarity(sequence, solution))
    if planar:
        warnings.append(warn(planar))
    timing = {"frontend_s": round(t1 - t0, 3), "backend_s": round(t2 - t1, 3)}
    metrics = write_run(solution, sequence, settings, Path(out), timing, frontend.odometry_source, warnings)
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
