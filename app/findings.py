"""What the page says about a solution beyond its trajectory: every association decision scored against
the simulator's truth (slam.eval.association), the run's warnings (what `slamscope run` prints and
keeps in metrics.json), the wheel or visual odometry's own error along the sequence (as metrics.json
aligns it), and each frame's step error (RPE over one frame: where the error grows, which the
whole-trajectory alignment does not move)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slam.core.geometry import between, wrap_angle
from slam.core.sequence import Sequence
from slam.core.types import Solution
from slam.eval.association import AssociationScore, Decision, decisions, has_truth, score
from slam.eval.metrics import aligned_poses, planar_alignment, position_errors
from slam.eval.report import reading_warnings, solution_warnings


@dataclass
class Findings:
    decisions: list[Decision]
    score: AssociationScore | None  # None: no truth (a real sequence)
    warnings: list[str]
    odometry_errors: np.ndarray | None  # per frame, metres, after the odometry's own alignment; None: no truth
    odometry_aligned: np.ndarray | None  # the odometry's poses in the ground truth's frame, by that alignment
    step_errors: np.ndarray | None  # per frame, metres: RPE of the step into the frame; None: no truth
    by_frame: dict[int, dict[int, Decision]] = field(default_factory=dict)  # frame -> detection -> decision

    def __post_init__(self) -> None:
        for d in self.decisions:
            self.by_frame.setdefault(d.frame, {})[d.detection] = d

    @property
    def wrong_frames(self) -> list[int]:
        return sorted({d.frame for d in self.decisions if d.wrong})

    @property
    def largest_step(self) -> int | None:
        e = self.step_errors
        return None if e is None or np.isnan(e).all() else int(np.nanargmax(e))


def findings(sequence: Sequence, solution: Solution, alignment: str, reading: bool = True) -> Findings:
    """The decisions scored against the truth, the run's warnings (`reading`: with the reading's too, which
    sample the sequence's frames), the odometry's and the steps' errors."""
    truth = has_truth(solution.records)
    found = decisions(solution.records) if truth else []
    gt = sequence.ground_truth
    odometry, errors, steps = None, None, None
    if gt is not None and len(gt) == len(solution.records):
        odometry = solution.odometry
        if alignment == "se2":  # its own fit, as metrics.json's odometry ATE is (a run from the true start has none)
            odometry = aligned_poses(odometry, *planar_alignment(odometry, gt))
        errors = position_errors(odometry[:, :2], gt[:, :2])
        steps = step_errors(solution.trajectory, gt)
    warnings = [*(reading_warnings(sequence) if reading else []), *solution_warnings(sequence, solution)]
    return Findings(found, score(found) if truth else None, warnings, errors, odometry, steps)


def step_errors(poses: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """Each frame's step error: the difference between the estimated and the true motion from the frame
    before, in metres (nan at the first frame and where the truth has none)."""
    out = np.full(len(poses), np.nan)
    if len(poses) < 2:
        return out
    est, true = between(poses[:-1], poses[1:]), between(gt[:-1], gt[1:])
    d = est - true
    d[:, 2] = wrap_angle(d[:, 2])
    out[1:] = np.hypot(d[:, 0], d[:, 1])
    return out
