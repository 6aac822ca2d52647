"""What the association loop (slam.backend.solve.associate_and_solve) needs of a back-end: the
`Backend` protocol, and what its calls give back."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from slam.core.types import Association, FrameRecord, Repair


@dataclass
class AddedFrame:
    """What `Backend.add` did with a frame."""

    estimate: np.ndarray | None  # its pose right after it went in; None: the back-end estimates at the end only
    dropped: set[int] = field(default_factory=set)  # landmarks of its associations whose factors a repair took out
    removed: set[int] = field(default_factory=set)  # landmarks a repair left without any factor (gone from the map)


@dataclass
class BackendResult:
    """What `Backend.finish` gives: the estimate after the last frame."""

    trajectory: np.ndarray  # (N,3) every frame's pose
    landmarks: dict[int, np.ndarray]  # positions of the landmarks still in the graph
    covariances: dict[int, np.ndarray]  # their marginal covariances, where computed
    repairs: list[Repair]
    pose_covariances: np.ndarray | None = None  # (N,3,3) x, y, theta marginals, where computed


class Backend(Protocol):
    """What the association loop needs of a back-end. Per frame, in order: `predict` (the pose to
    associate the frame's observations at), then `add` (the frame with its associations at that
    pose). Between frames, `landmarks` and, for Mahalanobis gating, `landmark_covariances` are the map
    the next frame is associated against (the same order of landmarks in both). `finish` once, at
    the end."""

    def predict(self, record: FrameRecord) -> np.ndarray: ...
    def add(self, record: FrameRecord, pose: np.ndarray, associations: list[Association]) -> AddedFrame: ...
    def landmarks(self) -> tuple[list[int], np.ndarray]: ...
    def landmark_covariances(self) -> np.ndarray: ...
    def finish(self) -> BackendResult: ...
    def settings_dict(self) -> dict: ...
