"""`slamscope run`: its parser and what it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.argtypes import setting
from app.commands.common import override
from slam.core.errors import InputError
from slam.limits import ROBUST_KERNELS
from slam.presets import PRESETS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run semantic SLAM over a sequence")
    p.add_argument("sequence", type=Path)
    p.add_argument("--out", required=True, type=Path, help="run folder to write")
    p.add_argument("--detector", default="auto", help="auto (simulated for simulated sequences, else yolo), simulated, "
                   "yolo (YOLOv3-tiny) or onnx:PATH (a YOLOv5/YOLOv8 export; give --classes)")
    p.add_argument("--classes", help="class names of an ONNX detector, one a line")
    p.add_argument("--yolo-size", type=setting("yolo.input_size"),
                   help="YOLO input size in pixels (default 416; ONNX 640)")
    p.add_argument("--confidence", type=setting("yolo.confidence"), help="detection confidence threshold (default 0.25)")
    p.add_argument("--camera", type=Path, help="intrinsics file (JSON, an ORB-SLAM2 settings .yaml, or TUM's "
                   "'fx fy cx cy d0..d4')")
    p.add_argument("--depth-scale", type=setting("depth_scale"), metavar="N",
                   help="depth PNG units per metre (default: the camera "
                   "file's depth_scale / DepthMapFactor, else 5000 as TUM; RealSense: 1000)")
    p.add_argument("--restamp", type=setting("restamp"), metavar="HZ", help="stamp frame i at i / HZ seconds (for lists whose "
                   "timestamps are not increasing); ground truth and odometry files are then not used")
    p.add_argument("--topic", action="append", default=[], metavar="ROLE=TOPIC",
                   help="ROS bag topic for a role: rgb, depth, camera_info, odometry, tf (repeatable)")
    p.add_argument("--assoc-threshold", type=setting("association.threshold"), help="metres (default 1.0)")
    p.add_argument("--mahalanobis", action="store_true", help="gate associations by Mahalanobis distance")
    p.add_argument("--gate", type=setting("association.gate"),
                   help="chi-square gate of --mahalanobis (default 9.21: 99 %% for 2 dof)")
    p.add_argument("--robust", choices=ROBUST_KERNELS, help="kernel on landmark factors (default huber)")
    p.add_argument("--self-calibrate", action="store_true", default=None,
                   help="estimate the wheel odometry's distance and turn scales from the landmarks, jointly with the "
                   "trajectory (a calibration variable in the factor graph; beyond the paper)")
    p.add_argument("--calibration-sigma", type=setting("backend.calibration_sigma"),
                   help="with --self-calibrate: the prior's sigma on each scale (default 0.1: about 10 %% of a wheel error)")
    p.add_argument("--calibration-significance", type=setting("backend.calibration_significance"), metavar="P",
                   help="with --self-calibrate: apply the calibration only where it differs from none beyond chance at "
                   "this level (a chi-square test, 2 dof; default 0.99; 0 applies it always), else plain SLAM's answer")
    p.add_argument("--calibration-tolerance", type=setting("backend.calibration_tolerance"), metavar="E",
                   help="with --self-calibrate: the scale error the test allows for beyond the graph's covariance, on each "
                   "scale (default 0.0025: a quarter of a percent; the graph's covariance knows only the noise it is told of)")
    p.add_argument("--no-surface-offsets", dest="calibration_surface", action="store_false", default=None,
                   help="with --self-calibrate: no surface offset variables (by default each object class has one: how much "
                   "nearer than its centre the centroid of its visible surface lies, solved with the scales)")
    p.add_argument("--surface-sigma", type=setting("backend.calibration_surface_sigma"), metavar="M",
                   help="with --self-calibrate: the surface offsets' prior sigma (default 0.1 m)")
    p.add_argument("--calibration-kernel", choices=ROBUST_KERNELS,
                   help="with --self-calibrate: the landmark factors' kernel (default cauchy: a wrong cluster, "
                   "the wall behind a thin object, must not pull the wheels' scale)")
    p.add_argument("--miss-rate", type=setting("detector.miss_rate"), help="simulated detector: probability of missing an object")
    p.add_argument("--box-jitter", type=setting("detector.box_jitter"), help="simulated detector: box edge sigma, pixels")
    p.add_argument("--false-positives", type=setting("detector.false_positive_rate"),
                   help="simulated detector: expected false boxes per frame")
    p.add_argument("--label-confusion", type=setting("detector.label_confusion"),
                   help="simulated detector: probability of a wrong label")
    p.add_argument("--detector-seed", type=setting("detector.seed"), help="simulated detector: seed of its noise")
    p.add_argument("--cluster-tolerance", type=setting("segmentation.cluster_tolerance"),
                   help="metres between points of one cluster")
    p.add_argument("--align", choices=("none", "se2", "se3"), help="alignment for the ATE in metrics.json")
    p.add_argument("--preset", choices=PRESETS, help="paper: the paper's SLAM set-up (no robust kernel, a detector "
                   "missing 30 %% with 8 px box jitter); flags given with it override its values")
    p.add_argument("--cache-dir", type=Path, help="front-end cache (default ~/.cache/slamscope)")
    p.add_argument("--no-cache", action="store_true", help="do not read or write the front-end cache")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from slam.core.progress import SILENT, TERMINAL
    from slam.io.outputs import check_output
    from slam.io.runfolder import RUN
    from slam.pipeline import RunSettings, apply_run_preset, run

    check_output(args.out, RUN, [args.sequence])  # before the run, not after it
    topics = {}
    for item in args.topic:
        role, sep, topic = item.partition("=")
        if not sep or not topic:
            raise InputError(f"--topic {item!r}: expected ROLE=TOPIC, e.g. rgb=/camera/rgb/image_color")
        topics[role] = topic
    s = RunSettings(align=args.align, detector_name=args.detector, classes=args.classes, camera_file=args.camera,
                    topics=topics or None, depth_scale=args.depth_scale, restamp=args.restamp)
    if args.preset:
        apply_run_preset(s, args.preset)
    override(s, args, {"yolo_size": "yolo.input_size", "confidence": ("yolo.confidence", "detector.min_confidence"),
                       "assoc_threshold": "association.threshold", "gate": "association.gate",
                       "robust": "backend.robust", "self_calibrate": "backend.self_calibrate",
                       "calibration_sigma": "backend.calibration_sigma",
                       "calibration_significance": "backend.calibration_significance",
                       "calibration_tolerance": "backend.calibration_tolerance",
                       "calibration_kernel": "backend.calibration_kernel", "miss_rate": "detector.miss_rate",
                       "calibration_surface": "backend.calibration_surface",
                       "surface_sigma": "backend.calibration_surface_sigma",
                       "box_jitter": "detector.box_jitter",
                       "false_positives": "detector.false_positive_rate", "label_confusion": "detector.label_confusion",
                       "detector_seed": "detector.seed", "cluster_tolerance": "segmentation.cluster_tolerance"})
    s.association.mahalanobis = args.mahalanobis
    metrics, errors = run(args.sequence, args.out, s, cache_dir=args.cache_dir, use_cache=not args.no_cache,
                          progress=SILENT if args.quiet else TERMINAL)
    if metrics["odometry_source"] != "wheel":
        failures = metrics.get("visual_odometry", {}).get("failures", 0)
        print(f"odometry: {metrics['odometry_source']} (the sequence has no wheel odometry); visual odometry failures: "
              f"{failures} of {metrics['frames']} frames (a weak motion prior there)")
    print(f"{metrics['frames']} frames, {metrics['landmarks']} landmarks, {metrics['observations']} observations "
          f"(front-end {metrics['timing']['frontend_s']} s, back-end {metrics['timing']['backend_s']} s)")
    if s.backend.self_calibrate:
        from slam.backend.calibration import calibration_summary
        from slam.io.formats import read_json

        print(calibration_summary(read_json(args.out / "settings.json")["backend"]["calibration_estimate"],
                                  metrics.get("calibration_truth")))
    for name, err in errors.items():
        print(f"\n[{name}]\n{err.table()}")
    if "landmark_error" in metrics:
        lm = metrics["landmark_error"]
        print(f"\nlandmarks vs true objects: mean {lm['mean']:.3f} m, median {lm['median']:.3f} m "
              f"({lm['landmarks_scored']} landmarks seen 3+ times, {lm['true_objects']} objects)")
    print(f"\nwrote {args.out}")
    return 0
