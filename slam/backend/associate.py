"""Data association as in the paper: same label, nearest landmark within a distance threshold,
otherwise a new landmark. Mahalanobis gating (chi-square) is an option."""

from __future__ import annotations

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
    def __init__(self, settings: AssociationSettings | None = None) -> None:
        self.settings = settings or AssociationSettings()

    @property
    def needs_covariances(self) -> bool:
        return self.settings.mahalanobis

    def settings_dict(self) -> dict:
        return {"name": "nearest", **asdict(self.settings)}

    def associate(self, observations: list[Observation], pose: np.ndarray, landmarks: LandmarkMap,
                  next_id: int) -> list[Association]:
        """Greedy nearest-first matching, one landmark per observation per frame."""
        s = self.settings
        candidates: list[tuple[float, int, int]] = []
        labels = np.array(landmarks.labels) if landmarks.labels else np.array([], dtype=str)
        for oi, obs in enumerate(observations):
            same = np.nonzero(labels == obs.label)[0]
            if len(same) == 0:
                continue
            point = obs.point_in(pose)
            diff = landmarks.positions[same] - point
            dist = np.linalg.norm(diff, axis=1)
            if s.mahalanobis and landmarks.covariances is not None:
                cov = landmarks.covariances[same] + observation_covariance(obs, pose)
                score = np.einsum("ki,kij,kj->k", diff, np.linalg.inv(cov), diff)
                ok = score <= s.gate
            else:
                score, ok = dist, dist <= s.threshold
            candidates += [(float(score[k]), oi, int(same[k])) for k in np.nonzero(ok)[0]]
        out: dict[int, Association] = {}
        taken: set[int] = set()
        for score, oi, k in sorted(candidates):
            if oi in out or k in taken:
                continue
            out[oi] = Association(oi, landmarks.ids[k], False, score)
            taken.add(k)
        for oi in range(len(observations)):
            if oi not in out:
                out[oi] = Association(oi, next_id, True, float("nan"))
                next_id += 1
        return [out[oi] for oi in range(len(observations))]
