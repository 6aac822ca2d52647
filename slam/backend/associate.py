"""Data association as in the paper: same label, nearest landmark within a distance threshold,
otherwise a new landmark. Mahalanobis gating (chi-square) is an option."""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Protocol

import numpy as np

from slam.core.types import Association, Landmark, Observation

CHI2_2DOF_99 = 9.21


@dataclass
class LandmarkMap:
    """The associator's view of the back-end's current landmarks, as columns for matching them all at
    once: ids, labels, positions (K,2), covariances (K,2,2) or None. Made from the landmark records
    (`of`), or directly in tests."""

    ids: list[int] = field(default_factory=list)
    labels: list[str] = field(default_factory=list)
    positions: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    covariances: np.ndarray | None = None
    label_array: np.ndarray = field(init=False, repr=False)  # the labels as one array, to compare at once
    rows: dict[int, int] = field(init=False, repr=False)  # id -> its row

    def __post_init__(self) -> None:
        self.label_array = np.array(self.labels) if self.labels else np.array([], dtype=str)
        self.rows = {k: j for j, k in enumerate(self.ids)}

    def moved(self, positions: np.ndarray) -> LandmarkMap:
        """The same landmarks at other positions (this map unchanged)."""
        out = copy.copy(self)
        out.positions, out.covariances = positions, None
        return out

    @classmethod
    def of(cls, landmarks: Sequence[Landmark]) -> LandmarkMap:
        return cls([lm.id for lm in landmarks], [lm.label for lm in landmarks],
                   np.array([lm.position for lm in landmarks], dtype=float).reshape(-1, 2))


class Associator(Protocol):
    """What the association loop (slam.pipeline.associate_and_solve) needs of an associator: one
    Association per observation seen from `pose`, an existing landmark's id or a new one counted from
    `next_id`; and whether it gates by the landmarks' covariances (the loop then fills
    `landmarks.covariances` before each frame)."""

    def associate(self, observations: list[Observation], pose: np.ndarray, landmarks: LandmarkMap,
                  next_id: int) -> list[Association]: ...
    @property
    def needs_covariances(self) -> bool: ...
    def settings_dict(self) -> dict: ...


@dataclass
class AssociationSettings:
    threshold: float = 1.0  # metres between the observed point and the landmark (the one default)
    # Observations of boxes less confident than this are left out of association and the solve (the
    # app's live "detection confidence"; 0 keeps every observation the front-end made).
    min_confidence: float = 0.0
    mahalanobis: bool = False  # gate by Mahalanobis distance (needs landmark covariances)
    gate: float = CHI2_2DOF_99


def _along_the_ray(obs: Observation, pose: np.ndarray) -> tuple[np.ndarray, float, float]:
    """The rotation from the ray's frame (along, across) to the world, and the observed point's
    sigmas along the ray (range) and across it (bearing times range)."""
    a = pose[2] + obs.bearing
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]]), obs.sigma_range, max(obs.range, 1e-3) * obs.sigma_bearing


def observation_covariance(obs: Observation, pose: np.ndarray) -> np.ndarray:
    """2x2 covariance of the observed point in the world (range and bearing errors rotated)."""
    rot, along, across = _along_the_ray(obs, pose)
    return rot @ np.diag([along**2, across**2]) @ rot.T


def observation_information(obs: Observation, pose: np.ndarray) -> np.ndarray:
    """The inverse of observation_covariance, without inverting a matrix."""
    rot, along, across = _along_the_ray(obs, pose)
    return rot @ np.diag([1.0 / along**2, 1.0 / across**2]) @ rot.T


class NearestNeighbourAssociator:
    """Greedy nearest-first matching (see `associate`). With `record` (distance gating only), each call
    also notes the thresholds under which its decisions would have been the same (`intervals`): a
    solve at another threshold decides alike up to the first frame whose interval leaves it out, so
    it can resume there (slam.backend.solver)."""

    def __init__(self, settings: AssociationSettings | None = None, record: bool = False) -> None:
        self.settings = settings or AssociationSettings()
        # Per call, [lo, hi): every threshold t with lo <= t < hi gives the same associations.
        self.intervals: list[tuple[float, float]] | None = [] if record and not self.settings.mahalanobis else None

    @property
    def needs_covariances(self) -> bool:
        return self.settings.mahalanobis

    def settings_dict(self) -> dict:
        return {"name": "nearest", **asdict(self.settings)}

    def associate(self, observations: list[Observation], pose: np.ndarray, landmarks: LandmarkMap,
                  next_id: int) -> list[Association]:
        """Greedy nearest-first matching, one landmark per observation per frame."""
        candidates = self._candidates(observations, pose, landmarks)
        out: dict[int, Association] = {}
        taken: set[int] = set()
        threshold, gated = self.settings.threshold, not self.settings.mahalanobis
        lo, hi = -math.inf, math.inf  # the thresholds that give these decisions (recording)
        for score, oi, k in sorted(candidates):
            if gated and score > threshold:
                # Sorted: the rest lie beyond the threshold too. The first of them that greedy matching
                # would take (its observation free, its landmark not taken) is where the decisions
                # change upwards; those before it are refused at any threshold.
                if oi not in out and k not in taken:
                    hi = score
                    break
                continue
            if oi in out or k in taken:
                continue
            out[oi] = Association(oi, landmarks.ids[k], False, score)
            taken.add(k)
            lo = score  # below the last match taken, its observation would make a new landmark
        if self.intervals is not None:
            self.intervals.append((lo, hi))
        for oi in range(len(observations)):
            if oi not in out:
                out[oi] = Association(oi, next_id, True, float("nan"))
                next_id += 1
        return [out[oi] for oi in range(len(observations))]

    def _candidates(self, observations: list[Observation], pose: np.ndarray,
                    landmarks: LandmarkMap) -> list[tuple[float, int, int]]:
        """(score, observation, landmark row) of every same-label pair within the gate; recording, every
        same-label pair (its distance not NaN), whatever the threshold."""
        s = self.settings
        if not landmarks.ids:
            return []
        candidates: list[tuple[float, int, int]] = []
        labels, positions = landmarks.label_array, landmarks.positions
        for oi, obs in enumerate(observations):
            same = np.nonzero(labels == obs.label)[0]
            if len(same) == 0:
                continue
            point = obs.point_in(pose)
            if s.mahalanobis and landmarks.covariances is not None:
                diff = positions[same] - point
                cov = landmarks.covariances[same] + observation_covariance(obs, pose)
                score = np.einsum("ki,kij,kj->k", diff, np.linalg.inv(cov), diff)
                ok = score <= s.gate
            else:
                # np.linalg.norm's own arithmetic (the square root of the sum of squares), without its overhead.
                dx, dy = positions[same, 0] - point[0], positions[same, 1] - point[1]
                score = np.sqrt(dx * dx + dy * dy)
                ok = ~np.isnan(score) if self.intervals is not None else score <= s.threshold
            candidates += [(float(score[k]), oi, int(same[k])) for k in np.nonzero(ok)[0]]
        return candidates
