"""One landmark looked at closely (the page's "Landmark" panel, a click on it in the room): every
observation of it (the pose that saw it and where that observation put it), its error over time,
the spread of its position as observations came in, and the true object it stands for. Pure
numpy over the state; everything in the frame the page draws in (the ground truth's)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from slam.backend.associate import observation_information

if TYPE_CHECKING:
    from app.state import AppState
    from slam.core.types import FrameRecord, Landmark


@dataclass
class LandmarkHistory:
    landmark: Landmark  # as the solution has it (its own frame)
    position: np.ndarray  # (2,) where the page draws it
    frames: np.ndarray  # (K,) the frames that observed it, in order
    poses: np.ndarray  # (K,3) the solution's poses at those frames, as drawn
    points: np.ndarray  # (K,2) where each observation put it, seen from that pose
    online: np.ndarray  # (K,2) the back-end's estimate of it right after each of those frames (nan where none)
    sigma2: np.ndarray  # (K,) 2-sigma (its longer axis) of the position its first k observations give
    true_object: dict | None  # the world object it stands for (None: no world, or no object of its label)
    seen_as: int  # how many of its observations the simulated detector drew from that object (0: by distance)

    @property
    def errors(self) -> np.ndarray | None:
        """The online estimate's distance to the true object after each observing frame (m)."""
        if self.true_object is None:
            return None
        return np.hypot(self.online[:, 0] - self.true_object["x"], self.online[:, 1] - self.true_object["y"])

    @property
    def error(self) -> float | None:
        """The final estimate's distance to the true object (m)."""
        if self.true_object is None:
            return None
        return float(np.hypot(self.position[0] - self.true_object["x"], self.position[1] - self.true_object["y"]))


def landmark_of(record: FrameRecord, detection: int) -> int | None:
    """The landmark detection `detection` of this frame was associated with (None: none)."""
    return next((a.landmark for a in record.associations if record.observations[a.observation].detection == detection),
                None)


def landmark_history(state: AppState, landmark_id: int) -> LandmarkHistory | None:
    """The history of landmark `landmark_id` in the current solution (None where it has no such landmark)."""
    solution = state.solution
    landmark = next((lm for lm in solution.landmarks if lm.id == landmark_id), None)
    if landmark is None:
        return None
    trajectory = solution.trajectory
    frames, points, online, instances, sigma2 = [], [], [], [], []
    info = np.zeros((2, 2))
    for r in solution.records:
        for a in r.associations:
            if a.landmark != landmark_id:
                continue
            o = r.observations[a.observation]
            pose = trajectory[r.index]
            frames.append(r.index)
            points.append(o.point_in(pose))
            online.append(r.landmarks.get(landmark_id, np.full(2, np.nan)))
            instances.append(r.detections[o.detection].instance)
            # The spread its first k observations leave, seen from the final trajectory (weighted least squares).
            info = info + observation_information(o, pose)
            sigma2.append(2.0 * float(np.sqrt(np.linalg.eigvalsh(np.linalg.inv(info))[-1])))
    poses = trajectory[frames] if frames else np.zeros((0, 3))
    in_view = state.aligned
    drawn = in_view(np.column_stack([np.array(points).reshape(-1, 2), np.zeros(len(points))]))[:, :2]
    online_view = in_view(np.column_stack([np.array(online).reshape(-1, 2), np.zeros(len(online))]))[:, :2]
    position = in_view(np.array([[*landmark.position, 0.0]]))[0, :2]
    obj, seen = _true_object(state.sequence.world, landmark.label, position, instances)
    return LandmarkHistory(landmark, position, np.array(frames, int), in_view(poses) if len(poses) else poses, drawn,
                           online_view, np.array(sigma2), obj, seen)


def _true_object(world: dict | None, label: str, position: np.ndarray, instances: list[int]) -> tuple[dict | None, int]:
    """The object most of its observations came from (the simulated detector knows), else the nearest
    object of its label (what `metrics.json`'s landmark error scores against); None without a world."""
    if not world:
        return None, 0
    objects = {o["id"]: o for o in world["objects"]}
    counted = Counter(k for k in instances if k in objects)
    if counted:
        k, n = counted.most_common(1)[0]
        return objects[k], n
    same = [o for o in world["objects"] if o["label"] == label]
    if not same:
        return None, 0
    return min(same, key=lambda o: np.hypot(o["x"] - position[0], o["y"] - position[1])), 0


class Selection:
    """The landmark looked at closely (`id`, None for none), its history kept while the solution stays."""

    def __init__(self) -> None:
        self.id: int | None = None
        self._kept: tuple | None = None  # (solution, id, its history)

    def history(self, state: AppState) -> LandmarkHistory | None:
        if self.id is None:
            return None
        kept = self._kept
        if kept is None or kept[0] is not state.solution or kept[1] != self.id:
            kept = self._kept = (state.solution, self.id, landmark_history(state, self.id))
        return kept[2]
