"""The gain: the share of a network's correction that is applied, fitted on the validation
trajectories after training by the score every table uses (mean_ate). A network that never helped
there gets 0 and leaves the SLAM poses (on a calibration base, the calibrated ones) as they are."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np
from torch import nn

from model.settings import TrainSettings
from model.windows import Normaliser
from slam.core.geometry import wrap_angle
from slam.eval.metrics import position_errors

GAINS = tuple(round(g, 2) for g in np.linspace(0.0, 1.0, 11))

# A form's correction of a trajectory by a network (model.windowed.correct_windowed,
# model.stream.correct_stream): (network, settings, normaliser, SLAM poses, context=...) -> poses.
FormCorrection = Callable[..., np.ndarray]


def mean_ate(est: np.ndarray, gt: np.ndarray, start: int) -> float:
    """Mean ATE (no alignment: SLAM and ground truth share the world frame) from pose `start` on."""
    return float(position_errors(est[start:, :2], gt[start:, :2]).mean())


def blend(slam: np.ndarray, fixed: np.ndarray, gain: float) -> np.ndarray:
    """SLAM poses moved `gain` of the way to the network's poses (theta along the short way round)."""

    out = slam + gain * (fixed - slam)
    out[:, 2] = wrap_angle(slam[:, 2] + gain * wrap_angle(fixed[:, 2] - slam[:, 2]))
    return out


def fit_gain(model: nn.Module, settings: TrainSettings, norm: Normaliser, val_pairs,
             correct: FormCorrection) -> tuple[float, dict[str, float]]:
    """The share of the correction with the lowest mean ATE on the validation trajectories, and the
    mean ATE at each of GAINS."""
    start = settings.window - 1
    raw = [(p, correct(model, replace(settings, gain=1.0), norm, p.slam, context=p.context)) for p in val_pairs
           if len(p.slam) >= settings.window]
    if not raw:
        return 1.0, {}
    scores = {}
    for g in GAINS:
        if settings.base == "calibration":  # the gain scales the network's share, on top of the calibration
            fixed = [(p, correct(model, replace(settings, gain=g), norm, p.slam, context=p.context)) for p, _ in raw]
            scores[str(g)] = float(np.mean([mean_ate(f, p.ground_truth, start) for p, f in fixed]))
        else:
            scores[str(g)] = float(np.mean([mean_ate(blend(p.slam, f, g), p.ground_truth, start) for p, f in raw]))
    best = min(GAINS, key=lambda g: scores[str(g)])
    return float(best), scores
