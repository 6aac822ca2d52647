"""Windows of poses as in the paper's Fig. 4, and their normalisation to [0.05, 0.95].

A window is the current SLAM pose and the `window - 1` before it; its target is the ground truth
of the current pose.

Theta's wrap-around: inside each window every heading (inputs and target) is written as the
window's last SLAM heading plus the wrapped difference to it, so a turn through +-pi stays a small
step instead of a 2 pi jump, and all headings lie within (-2 pi, 2 pi], the fixed range theta is
normalised over. A prediction's heading is wrapped back to (-pi, pi].

Four encodings:
- "absolute" (the paper, kept as the reference): (x, y, theta) in the world; the output is the
  corrected pose, which the network must learn to reproduce from scratch.
- "relative" (ours): each pose of the window in the frame of its last pose, and the output is the
  correction (ground truth of the last pose in the last SLAM pose's frame); it does not depend on
  where the room is, so it can carry over to a world it was not trained in.
- "residual" (ours): the window centred on its last position (world-aligned, so headings and
  world-frame biases stay visible; where the room is does not), and the output is the correction
  in the world (ground truth - last SLAM pose), with a normaliser of its own, symmetric about zero
  (0.5 means "no correction"), from a network whose output layer starts at zero: it starts as the
  identity (SLAM's pose) instead of first having to learn to copy its input.
- "increments" (ours): the window is SLAM's last `window` per-frame motions, each in the frame of
  the pose it starts from, and the output is the correction to the last motion (true motion - SLAM's
  motion), zero-initialised as in "residual"; the corrected trajectory integrates the corrected
  motions from the first pose. A window of absolute poses cannot see the error that the whole drive
  so far has built up (a drift from a miscalibrated wheelbase is a function of every turn before),
  while this form corrects the motions that build it, and so each pose from every pose before it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam.core.errors import InputError
from slam.core.geometry import between, compose, wrap_angle

LOW, HIGH = 0.05, 0.95
ENCODINGS = ("absolute", "relative", "residual", "increments")
CORRECTION_ENCODINGS = ("residual", "increments")  # a zero-initialised correction, with a normaliser of its own
RESIDUAL_MARGIN = 1.5  # the correction's range: its largest training value times this
# What a corrector may read at each step besides SLAM's poses (the run's context, model.dataset.CONTEXT),
# and how many channels each adds: the wheel odometry's own motion of the frame (3, as `motions` writes
# it), how many landmarks the frame observed (1), iSAM2's marginal sigmas of x, y, theta (3). Only the
# correction encodings read it (their normaliser keeps the inputs' and the targets' ranges apart).
CONTEXT_WIDTHS = {"odometry": 3, "observed": 1, "marginal": 3}


def check_context(names: list[str] | tuple[str, ...]) -> None:
    """ValueError unless `names` are distinct context channels."""
    if any(c not in CONTEXT_WIDTHS for c in names) or len(set(names)) != len(names):
        raise ValueError(f"context inputs must be distinct ones of {', '.join(CONTEXT_WIDTHS)}, found {list(names)}")


def input_width(context: list[str] | tuple[str, ...]) -> int:
    """Channels per step of a network reading SLAM's pose or motion and `context`."""
    return 3 + sum(CONTEXT_WIDTHS[c] for c in context)


def context_track(n: int, context: dict | None, names: list[str] | tuple[str, ...]) -> np.ndarray | None:
    """(n, C) the `names` channels of a trajectory of n poses, from its context (None if no names)."""
    if not names:
        return None
    columns = []
    for name in names:
        if not context or name not in context:
            raise InputError(f"the model reads the run's {name} beside its poses, and this trajectory has none "
                             f"(it has {', '.join(sorted(context)) if context else 'no context'}); correct a run "
                             "whose context was recorded, or use a model without context inputs")
        values = np.asarray(context[name], dtype=np.float64)
        if len(values) != n:
            raise InputError(f"the run's {name} has {len(values)} rows for {n} poses")
        columns.append(motions(values) if name == "odometry" else values.reshape(n, -1))
    return np.concatenate(columns, axis=1)


def _continuous(theta: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return ref + wrap_angle(theta - ref)


def window_indices(n: int, window: int, stride: int = 1) -> np.ndarray:
    """Index of the last pose of each window."""
    return np.arange(window - 1, n, stride)


def motions(poses: np.ndarray) -> np.ndarray:
    """(N, 3) per-frame motions: row k is pose k in the frame of pose k-1 (row 0 is no motion)."""
    out = np.zeros_like(poses)
    out[1:] = between(poses[:-1], poses[1:])
    return out


def integrate(first: np.ndarray, motion: np.ndarray) -> np.ndarray:
    """The poses that start at `first` and make `motion` (as `motions` writes them; row 0 unused)."""
    heading = first[2] + np.concatenate([[0.0], np.cumsum(motion[1:, 2])])
    c, s = np.cos(heading[:-1]), np.sin(heading[:-1])
    steps = np.stack([c * motion[1:, 0] - s * motion[1:, 1], s * motion[1:, 0] + c * motion[1:, 1]], axis=1)
    out = np.empty_like(motion)
    out[:, :2] = first[:2] + np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    out[:, 2] = wrap_angle(heading)
    return out


def motion_corrections(base: np.ndarray, gt: np.ndarray) -> np.ndarray:
    """(N, 3) what turns each of the `base` motions (SLAM's, or calibrated ones) into the true motion
    of the ground truth `gt`, theta wrapped (row 0, no motion, is zero)."""
    out = motions(gt) - base
    out[:, 2] = wrap_angle(out[:, 2])
    return out


def encode_inputs(slam: np.ndarray, window: int, encoding: str, ends: np.ndarray | None = None,
                  extra: np.ndarray | None = None) -> np.ndarray:
    """(M, window, 3 + C) windows ending at `ends` (default: every pose from window-1 on), each step
    with the `extra` (N, C) channels of its pose (context_track) after its own three."""
    ends = window_indices(len(slam), window) if ends is None else ends
    idx = ends[:, None] + np.arange(-window + 1, 1)[None, :]
    own = _encode_poses(slam, window, encoding, idx)
    return own if extra is None else np.concatenate([own, extra[idx]], axis=2)


def _encode_poses(slam: np.ndarray, window: int, encoding: str, idx: np.ndarray) -> np.ndarray:
    if encoding == "increments":
        return motions(slam)[idx]
    win = slam[idx].copy()  # (M, W, 3)
    last = win[:, -1:, :]
    if encoding in ("absolute", "residual"):
        win[:, :, 2] = _continuous(win[:, :, 2], last[:, :, 2])
        if encoding == "residual":
            win[:, :, :2] -= last[:, :, :2]
        return win
    rel = between(np.repeat(last[:, 0], window, axis=0), win.reshape(-1, 3)).reshape(win.shape)
    return rel


def encode_targets(slam: np.ndarray, gt: np.ndarray, window: int, encoding: str, ends: np.ndarray | None = None) -> np.ndarray:
    ends = window_indices(len(slam), window) if ends is None else ends
    last, truth = slam[ends], gt[ends]
    if encoding == "absolute":
        out = truth.copy()
        out[:, 2] = _continuous(truth[:, 2], last[:, 2])
        return out
    if encoding == "residual":
        out = truth - last
        out[:, 2] = wrap_angle(out[:, 2])
        return out
    if encoding == "increments":
        return motion_corrections(motions(slam), gt)[ends]
    return between(last, truth)


def decode_outputs(slam: np.ndarray, outputs: np.ndarray, window: int, encoding: str, ends: np.ndarray) -> np.ndarray:
    """Network outputs (denormalised) back to corrected world poses. For "increments", `ends` must be
    every pose from `window - 1` on (the poses before keep SLAM's motions)."""
    if encoding == "increments":
        if len(ends) != len(slam) - window + 1 or (len(ends) and ends[0] != window - 1):
            raise ValueError("the increments encoding decodes whole trajectories: ends must be every pose from window-1 on")
        motion = motions(slam)
        motion[ends] += outputs
        return integrate(slam[0], motion)[ends]
    if encoding in ("absolute", "residual"):
        out = outputs + slam[ends] if encoding == "residual" else outputs.copy()
        out[:, 2] = wrap_angle(out[:, 2])
        return out
    return compose(slam[ends], outputs)


@dataclass
class Normaliser:
    """Maps each of (x, y, theta), and each context channel after them, linearly from [lo, hi] to
    [0.05, 0.95]; kept in the model. The targets share it, except in the correction encodings, whose
    correction has [target_lo, target_hi]."""

    lo: np.ndarray
    hi: np.ndarray
    target_lo: np.ndarray | None = None
    target_hi: np.ndarray | None = None

    @classmethod
    def fit(cls, inputs: np.ndarray, targets: np.ndarray, encoding: str, margin: float = 0.1) -> Normaliser:
        own_targets = encoding in CORRECTION_ENCODINGS
        width = inputs.shape[-1]
        if width != 3 and not own_targets:
            raise ValueError(f"context inputs are for the correction encodings ({', '.join(CORRECTION_ENCODINGS)})")
        values = inputs.reshape(-1, width) if own_targets else np.concatenate([inputs.reshape(-1, 3), targets.reshape(-1, 3)])
        lo, hi = values.min(axis=0), values.max(axis=0)
        span = np.maximum(hi - lo, 1e-6)
        lo, hi = lo - margin * span, hi + margin * span
        if encoding in ("absolute", "residual"):
            lo[2], hi[2] = -2 * np.pi, 2 * np.pi  # see the module's note on theta
        if not own_targets:
            return cls(lo, hi)
        # Symmetric about zero, so that the zero-initialised output (0.5) is "no correction".
        reach = np.maximum(np.abs(targets.reshape(-1, 3)).max(axis=0) * RESIDUAL_MARGIN, 1e-3)
        return cls(lo, hi, -reach, reach)

    def forward(self, v: np.ndarray) -> np.ndarray:
        return LOW + (HIGH - LOW) * (v - self.lo) / (self.hi - self.lo)

    def inverse(self, v: np.ndarray) -> np.ndarray:
        return self.lo + (v - LOW) * (self.hi - self.lo) / (HIGH - LOW)

    def _target(self) -> tuple[np.ndarray, np.ndarray]:
        return (self.lo, self.hi) if self.target_lo is None else (self.target_lo, self.target_hi)

    def forward_target(self, v: np.ndarray) -> np.ndarray:
        lo, hi = self._target()
        return LOW + (HIGH - LOW) * (v - lo) / (hi - lo)

    def inverse_target(self, v: np.ndarray) -> np.ndarray:
        lo, hi = self._target()
        return lo + (v - LOW) * (hi - lo) / (HIGH - LOW)

    def target_units(self) -> np.ndarray:
        """Metres (radians for theta) per normalised unit of each target component."""
        lo, hi = self._target()
        return (hi - lo) / (HIGH - LOW)

    def as_dict(self) -> dict:
        d = {"lo": self.lo.tolist(), "hi": self.hi.tolist(), "range": [LOW, HIGH]}
        if self.target_lo is not None:
            d.update(target_lo=self.target_lo.tolist(), target_hi=self.target_hi.tolist())
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Normaliser:
        target = [np.array(d[k], float) if d.get(k) is not None else None for k in ("target_lo", "target_hi")]
        return cls(np.array(d["lo"], float), np.array(d["hi"], float), *target)
