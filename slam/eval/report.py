"""What a run reports (metrics.json): the trajectories' ATE and RPE against the ground truth, the
landmarks' errors against the true objects, the association decisions scored against the truth
(slam.eval.association), what the run did about bad input, and how planar the camera moved."""

from __future__ import annotations

import numpy as np

from slam.core.geometry import Planarity, planarity
from slam.core.sequence import Sequence
from slam.core.trajectory import ground_truth_tum, planar_tum
from slam.core.types import Solution
from slam.eval.association import association_score
from slam.eval.metrics import TrajectoryError, ate, landmark_position_errors, rpe
from slam.io.sources import depth_scale_hint


def trajectory_errors(solution: Solution, align: str) -> dict[str, TrajectoryError]:
    """ATE of odometry and SLAM against ground truth (base frame, x-y), where there is ground truth."""
    gt = ground_truth_tum(solution.records)
    if gt is None:
        return {}
    out = {}
    for name, poses in (("odometry", solution.odometry), ("slam", solution.trajectory)):
        out[name] = ate(gt.stamps, gt.xyz, solution.stamps, planar_tum(solution.stamps, poses).xyz, align)
    return out


def relative_errors(solution: Solution) -> dict[str, TrajectoryError]:
    """RPE (translation, one frame apart) of odometry and SLAM against ground truth."""
    gt = ground_truth_tum(solution.records)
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
    truth = sequence.ground_truth_camera  # TUM folders and archives keep it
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


def alignment_for(sequence: Sequence, align: str | None, odometry_source: str) -> str:
    """The ATE's alignment: `align` where given; else none for simulated wheel odometry, which starts at
    the true first pose (the run lives in the world frame), and an SE(2) fit in the plane for anything
    else (visual odometry, a real robot's odom frame)."""
    known_start = sequence.world is not None and odometry_source == "wheel"
    return align or ("none" if known_start else "se2")


def feasible_alignment(solution: Solution, align: str) -> tuple[str, str | None]:
    """`align`, or "none" with the reason where the estimate's positions at the ground truth's frames
    cannot be aligned (a trajectory that never moved: visual odometry that failed on every frame)."""
    gt = ground_truth_tum(solution.records)
    if gt is None or align == "none":
        return align, None
    try:
        trajectory_errors(solution, align)
    except ValueError:
        return "none", (f"the estimate does not move (or too few of its poses have a ground truth), so the {align} "
                        "alignment is not possible; the ATE is reported without alignment")
    return align, None


def run_metrics(solution: Solution, sequence: Sequence, align: str, timing: dict, odometry_source: str = "wheel",
                warnings: list[str] | None = None) -> dict:
    """What metrics.json holds of a run: counts, the ATE and RPE of odometry and SLAM, the landmarks'
    errors (simulated runs in the world frame), with self-calibration the simulated wheels' true scales,
    robustness, planarity, warnings and timing."""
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
    scored = association_score(solution.records)
    if scored is not None:
        metrics["association"] = scored.as_dict()
    if "calibration_estimate" in solution.settings.get("backend", {}):
        from slam.sim.simulate import simulated_wheels_calibration

        truth = simulated_wheels_calibration(sequence)  # the simulator's, beside self-calibration's estimate
        if truth is not None:
            metrics["calibration_truth"] = truth
    metrics.update(robustness_metrics(solution))
    found = camera_planarity(sequence, solution)
    if found is not None:
        metrics["planarity"] = {"source": found[0], **found[1].as_dict()}
    if warnings:
        metrics["warnings"] = warnings
    metrics["timing"] = timing
    return metrics


def reading_warnings(sequence: Sequence) -> list[str]:
    """What reading the sequence found (its readers' warnings, a depth scale that looks wrong)."""
    return [w for w in [*sequence.warnings, depth_scale_hint(sequence)] if w]


def solution_warnings(sequence: Sequence, solution: Solution) -> list[str]:
    """What the solve found worth saying, in the order a run keeps them: visual odometry that failed,
    the back-end's repairs (each warned by the back-end as it found it), a camera that did not move
    as a planar robot."""
    out = []
    failed = [r.index for r in solution.records if r.odometry_failure is not None]
    if failed:
        shown = ", ".join(map(str, failed[:8])) + (", ..." if len(failed) > 8 else "")
        out.append(f"{sequence.name}: visual odometry failed on {len(failed)} of {len(solution.records)} "
                   f"frames ({shown}); they have a weak motion prior")
    out += [r.message for r in solution.repairs]
    planar = planarity_warning(sequence, camera_planarity(sequence, solution))
    if planar:
        out.append(planar)
    return out
