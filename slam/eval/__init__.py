"""Evaluation: ATE and RPE as evo computes them, alignments, landmark errors against the true objects
(`slam.eval.metrics`), and what a run reports in metrics.json (`slam.eval.report`)."""

from slam.eval.metrics import ALIGNMENTS, TrajectoryError, ate, landmark_position_errors, rpe

__all__ = ["ALIGNMENTS", "TrajectoryError", "ate", "landmark_position_errors", "rpe"]
