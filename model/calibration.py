"""The linear motion calibration: the true per-frame motion as one least-squares affine function of
SLAM's motion (dx, dy, dtheta in the frame the motion starts from) and of any context channels,
fitted on training trajectories. It is a baseline beside the networks in every table (a learned
corrector has to beat a calibration by linear regression), and the base that the stream form's
correction is added to (TrainSettings.base "calibration")."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model.windows import context_track, integrate, motions


def _design(motion: np.ndarray, extra: np.ndarray | None) -> np.ndarray:
    """Rows 1.. of a calibration's regressors: the motion, a constant, any context channels."""
    columns = [motion[1:], np.ones((len(motion) - 1, 1))]
    return np.concatenate(columns if extra is None else [*columns, extra[1:]], axis=1)


def fit_calibration(pairs, context: tuple[str, ...] | list[str] = ()) -> np.ndarray:
    """(4 + C, 3) least-squares affine map from SLAM's motions (and the `context` channels of each
    step, context_track) to the true ones over the pairs' motions (rows: dx, dy, dtheta, 1, context)."""
    rows = [_design(motions(p.slam), context_track(len(p.slam), p.context, context)) for p in pairs]
    if not sum(len(m) for m in rows):
        raise ValueError("no training trajectory has two poses")
    truth = np.concatenate([motions(p.ground_truth)[1:] for p in pairs])
    coefficients, *_ = np.linalg.lstsq(np.concatenate(rows), truth, rcond=None)
    return coefficients


def calibrate(motion: np.ndarray, coefficients: np.ndarray, extra: np.ndarray | None = None) -> np.ndarray:
    """`motions`' rows mapped by a calibration (row 0, no motion, stays as it is); `extra`: the
    context channels it was fitted with."""
    out = motion.copy()
    out[1:] = _design(motion, extra) @ coefficients
    return out


@dataclass
class MotionCalibration:
    """A fitted calibration as a corrector of its own: the corrected trajectory integrates the
    calibrated motions from the first pose."""

    coefficients: np.ndarray  # (4 + C, 3): rows for dx, dy, dtheta, a constant, then the context channels
    context: tuple[str, ...] = ()  # the run's context it reads too (model.windows.CONTEXT_WIDTHS)


def train_calibration(train_pairs, context: tuple[str, ...] = ()) -> MotionCalibration:
    return MotionCalibration(fit_calibration(train_pairs, context), tuple(context))


def correct_calibration(model: MotionCalibration, slam: np.ndarray, context: dict | None = None) -> np.ndarray:
    extra = context_track(len(slam), context, model.context)
    return integrate(slam[0], calibrate(motions(slam), model.coefficients, extra))
