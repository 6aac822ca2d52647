"""What training minimises: the paper's mean absolute error on the normalised outputs, the correction
encodings' weighted L1 in metres, and the stream form's drift along a chunk."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from model.windows import CORRECTION_ENCODINGS, HIGH, LOW, Normaliser

# Metres per radian of heading error in the loss. ATE scores x and y only, so a pose's own heading
# weighs little; a motion's heading error turns every later step of the drive, so there it weighs
# about as much as the distance still to drive (a few metres in a room).
THETA_LEVER = {"residual": 0.1, "increments": 3.0}


class WeightedL1(nn.Module):
    """Mean absolute error with a weight per output: the correction encodings' loss in metres (x, y) and
    THETA_LEVER metres per radian (theta), whatever the normaliser's ranges; over the steps of `mask`
    where one is given (the stream form's real motions)."""

    def __init__(self, weights: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("weights", weights)

    def forward(self, prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        error = (prediction - target).abs() * self.weights
        return (error if mask is None else error[mask]).mean()


def training_loss(encoding: str, norm: Normaliser, dev: torch.device) -> nn.Module:
    """The paper's mean absolute error on the normalised outputs, or (a correction encoding) one in metres."""
    if encoding not in CORRECTION_ENCODINGS:
        return nn.L1Loss()
    # The mean of |dx|, |dy| (m) and THETA_LEVER |dtheta| (m per rad), whatever the normaliser's ranges.
    weights = norm.target_units() * np.array([1.0, 1.0, THETA_LEVER[encoding]])
    return WeightedL1(torch.as_tensor(weights, dtype=torch.float32, device=dev))


class DriftLoss(nn.Module):
    """The mean ATE of a chunk as the correction makes it: the SLAM motions plus the (denormalised)
    corrections, integrated from the true pose before the chunk; plus THETA_LEVER metres per radian of
    heading error. A bias in the correction grows along the chunk, while the motions' random part
    averages out, so the systematic error is what this loss sees."""

    def __init__(self, norm: Normaliser) -> None:
        super().__init__()
        lo, hi = (torch.as_tensor(v, dtype=torch.float32) for v in (norm.target_lo, norm.target_hi))
        self.register_buffer("scale", (hi - lo) / (HIGH - LOW))
        self.register_buffer("offset", lo - LOW * (hi - lo) / (HIGH - LOW))
        self.lever = THETA_LEVER["increments"]

    def forward(self, out: torch.Tensor, motion: torch.Tensor, truth: torch.Tensor, before: torch.Tensor,
                mask: torch.Tensor) -> torch.Tensor:
        m = motion + out * self.scale + self.offset
        heading = before[:, None, 2] + torch.cumsum(m[..., 2], dim=1)
        previous = torch.cat([before[:, None, 2], heading[:, :-1]], dim=1)
        c, s = torch.cos(previous), torch.sin(previous)
        steps = torch.stack([c * m[..., 0] - s * m[..., 1], s * m[..., 0] + c * m[..., 1]], dim=-1)
        position = before[:, None, :2] + torch.cumsum(steps, dim=1)
        error = torch.linalg.vector_norm(position - truth[..., :2], dim=-1)
        turn = heading - truth[..., 2]
        error = error + self.lever * torch.atan2(torch.sin(turn), torch.cos(turn)).abs()
        return error[mask].mean()
