"""The composition root: the run settings (one typed settings object per stage, a preset applied to
them), the detector they name, and `run()`, the whole pipeline over a sequence written to a run
folder. The stages (slam.frontend, slam.backend) and the report (slam.eval) know nothing of it."""

from __future__ import annotations

import os
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

from slam.backend.associate import AssociationSettings
from slam.backend.factors import BackendSettings
from slam.backend.solve import solve
from slam.core.errors import InputError, warn
from slam.core.progress import SILENT, TERMINAL, Progress
from slam.core.sequence import Sequence
from slam.core.types import FrontEnd, Solution
from slam.eval.metrics import TrajectoryError
from slam.eval.report import (
    alignment_for,
    feasible_alignment,
    reading_warnings,
    run_metrics,
    solution_warnings,
    trajectory_errors,
)
from slam.frontend.detect import Detector, SimulatedDetector, SimulatedDetectorSettings
from slam.frontend.frontend import FrontEndPass, run_frontend
from slam.frontend.segment import EuclideanClusterSegmenter, ObservationSettings, SegmentationSettings
from slam.frontend.yolo import YoloSettings
from slam.io.cache import default_cache_dir
from slam.io.runfolder import Run, stored_path, write_run_folder
from slam.io.sources import open_sequence
from slam.limits import check_settings, settings_error
from slam.presets import PAPER_BACKEND, PAPER_DETECTOR, check_preset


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
    sequence = open_sequence(path, settings.camera_file, settings.topics, settings.depth_scale, settings.restamp)
    if len(sequence) < 2:  # one pose is no trajectory: nothing to solve, align or score
        raise InputError(f"{path}: has {len(sequence)} frame; expected a sequence of at least 2 frames")
    return sequence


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
    from slam.frontend.yolo import YoloDetector

    if name == "yolo":
        from slam.frontend.weights import weights_dir

        # Weights live in the user's cache whatever folder the front-end cache uses.
        return YoloDetector(weights_dir(default_cache_dir()), settings.yolo)
    if name.startswith("onnx:"):
        return YoloDetector.from_onnx(Path(name[5:]), settings.classes, settings.yolo)
    raise InputError(f"unknown detector {name!r}; expected auto, simulated, yolo or onnx:PATH")


def detector_confidence(sequence: Sequence, settings: RunSettings) -> float:
    """The confidence below which the detector the settings name reports nothing (each detector's
    settings keep their own threshold; `--confidence` sets both)."""
    return settings.detector.min_confidence if detector_name(sequence, settings) == "simulated" else settings.yolo.confidence


def frontend_for(sequence: Sequence, settings: RunSettings, cache_dir: Path | None,
                 progress: Progress = SILENT) -> FrontEnd:
    """The front-end pass the run settings describe (slam.frontend.run_frontend), cached in `cache_dir`."""
    return run_frontend(sequence, make_detector(sequence, settings), make_segmenter(sequence, settings),
                        settings.observation, cache_dir, progress)


def make_segmenter(sequence: Sequence, settings: RunSettings) -> EuclideanClusterSegmenter:
    """The segmenter the settings describe; a sequence with wheel odometry is a level robot's (its floor
    is the known mount's, SegmentationSettings.ground)."""
    return EuclideanClusterSegmenter(sequence.camera, settings.segmentation, level_robot=sequence.odometry is not None)


def frontend_pass(sequence: Sequence, settings: RunSettings, cache_dir: Path | None) -> FrontEndPass:
    """frontend_for's pass in its parts (slam.frontend.FrontEndPass), for a caller that takes the records as
    they come."""
    segmenter = EuclideanClusterSegmenter(sequence.camera, settings.segmentation)
    return FrontEndPass(sequence, make_detector(sequence, settings), segmenter, settings.observation, cache_dir)


def run(sequence_path: str | Path, out: str | Path, settings: RunSettings | None = None,
        cache_dir: Path | None = None, use_cache: bool = True,
        progress: Progress = TERMINAL) -> tuple[dict, dict[str, TrajectoryError]]:
    """Front-end (cached unless use_cache is False), back-end, outputs; returns metrics and ATEs."""
    settings = settings or RunSettings()
    sequence = open_run_sequence(sequence_path, settings)
    # Warned as soon as found (a long front-end follows) and kept in metrics.json.
    warnings = [warn(w) for w in reading_warnings(sequence)]
    cache_dir = (cache_dir or default_cache_dir()) if use_cache else None
    t0 = time.perf_counter()
    frontend = frontend_for(sequence, settings, cache_dir, progress)
    t1 = time.perf_counter()
    solution = solve(frontend, settings.association, settings.backend, progress)
    t2 = time.perf_counter()
    repaired = {r.message for r in solution.repairs}  # warned as the back-end found them
    warnings += [w if w in repaired else warn(w) for w in solution_warnings(sequence, solution)]
    timing = {"frontend_s": round(t1 - t0, 3), "backend_s": round(t2 - t1, 3)}
    metrics = write_run(solution, sequence, settings, Path(out), timing, frontend.odometry_source, warnings)
    return metrics, trajectory_errors(solution, metrics["alignment"])


def write_run(solution: Solution, sequence: Sequence, settings: RunSettings, out: Path, timing: dict,
              odometry_source: str = "wheel", warnings: list[str] | None = None) -> dict:
    """A run folder of `solution` (slam.io.runfolder) with its report (slam.eval.report); the metrics."""
    align, why = feasible_alignment(solution, alignment_for(sequence, settings.align, odometry_source))
    if why:
        warnings = [*(warnings or []), warn(why)]
    metrics = run_metrics(solution, sequence, align, timing, odometry_source, warnings)
    stored = asdict(settings)
    if settings.camera_file is not None:  # absolute, as the sequence: the run opens from any working folder
        stored["camera_file"] = os.path.abspath(settings.camera_file)
    write_run_folder(out, solution, sequence, {**stored, **solution.settings}, metrics)
    return metrics


def run_sequence(run: Run, override: Path | None = None) -> Sequence:
    """The sequence a run folder was made from (its settings.json), or `override` where it has moved,
    read as the run's settings say and checked against the run's own data (Run.check_sequence)."""
    folder = run.path or Path.cwd()
    if override is None:
        where = run.settings.get("sequence")
        if not isinstance(where, str) or not where or not stored_path(folder, where).exists():
            raise InputError(f"{run.path}: its sequence {where!r} is not there (moved, or simulated in memory); "
                             "pass --sequence PATH")
        override = stored_path(folder, where)
    sequence = open_run_sequence(override, stored_run_settings(folder, run.settings))
    run.check_sequence(sequence, override)
    return sequence


def stored_run_settings(folder: Path, saved: dict) -> RunSettings:
    """The settings a run folder's settings.json holds (`saved`), checked, its camera file's path taken as
    the file stores it (slam.io.runfolder.stored_path)."""
    settings = run_settings_from_dict(saved, folder / "settings.json")
    if settings.camera_file is not None:
        settings.camera_file = stored_path(folder, str(settings.camera_file))
    return settings


def apply_run_preset(settings: RunSettings, name: str) -> RunSettings:
    """The preset's detector noise and back-end (slam.presets); flags given after it override single values."""
    check_preset(name)
    for key, value in PAPER_DETECTOR.items():
        setattr(settings.detector, key, value)
    for key, value in PAPER_BACKEND.items():
        setattr(settings.backend, key, value)
    settings.preset = name
    return settings


def run_settings_from_dict(d: dict, where: object = "the run settings", prefix: str = "") -> RunSettings:
    """The inverse of `asdict(RunSettings)`, as kept in a run's settings.json or a session, every value
    checked against slam.limits (a bad one is one InputError naming `where` and the key: the same
    rules as the command line's flags); keys it does not know (a newer writer's) are left out."""
    bad = settings_error(where)
    check_settings(d, bad, prefix)
    settings = RunSettings()
    for name in RunSettings.__dataclass_fields__:
        if name not in d:
            continue
        current = getattr(settings, name)
        value = d[name]
        if hasattr(current, "__dataclass_fields__") and isinstance(value, dict):
            known = {k: v for k, v in value.items() if k in current.__dataclass_fields__}
            if name == "backend" and known.get("self_calibrate"):  # self-calibrated before these existed: as it was made
                known.setdefault("calibration_tolerance", 0.0)
                known.setdefault("calibration_surface", False)
            setattr(settings, name, type(current)(**known))
        elif name == "camera_file":
            settings.camera_file = Path(value) if value else None
        else:
            setattr(settings, name, value)
    # The ranges across keys, of the values given with the defaults of those not given.
    check_settings({"observation": asdict(settings.observation)}, bad, prefix)
    return settings
