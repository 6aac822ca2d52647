"""Where the page looks from, and which landmark labels it shows: pure geometry, no viser.

View presets: "free" (the camera is the user's), "top-down" (above the room's centre, looking down
on all of it) and "follow" (behind and above the robot, looking ahead of it, moved with every frame).

Labels: at the default zoom every landmark's label at once is a heap of text, so a frame labels only
the landmarks it is about: the selected one, those this frame observed, then the nearest to the
robot, and never two closer than `LABEL_SPACING` in the room (the first in that order wins).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

VIEWS = ("free", "top-down", "follow")
LABEL_SPACING = 0.8  # metres between two labels shown at once (a label is about that wide at the default zoom)
LABEL_RADIUS = 3.0  # metres: landmarks nearer the robot than this may be labelled
MAX_LABELS = 8


@dataclass(frozen=True)
class CameraPose:
    position: tuple[float, float, float]
    look_at: tuple[float, float, float]


def top_down(centre: tuple[float, float], size: float, fov: float = 1.3) -> CameraPose:
    """Above the centre, high enough for `size` metres to fit the view (a hair south of straight down:
    looking exactly along the up axis leaves the orbit controls no heading)."""
    height = 0.6 * size / np.tan(fov / 2) + 1.0
    return CameraPose((centre[0], centre[1] - 0.02 * height, height), (centre[0], centre[1], 0.0))


def follow(pose: np.ndarray, back: float = 2.6, up: float = 2.2, ahead: float = 1.5) -> CameraPose:
    """Behind and above the planar `pose` (x, y, theta), looking `ahead` metres in front of it."""
    x, y, th = (float(v) for v in pose[:3])
    c, s = np.cos(th), np.sin(th)
    return CameraPose((x - back * c, y - back * s, up), (x + ahead * c, y + ahead * s, 0.0))


def start_view(centre: tuple[float, float], size: float) -> CameraPose:
    """The page's first view: the whole area from the south, slightly tilted."""
    return CameraPose((centre[0], centre[1] - 0.6 * size, 0.9 * size), (centre[0], centre[1], 0.0))


def labelled(ids: list[int], xy: np.ndarray, robot: np.ndarray, observed: set[int], selected: int | None,
             spacing: float = LABEL_SPACING, radius: float = LABEL_RADIUS, most: int = MAX_LABELS) -> set[int]:
    """Which of the landmarks `ids` (at `xy`, (K,2)) carry a label: the selected one, then those observed
    at this frame, then those within `radius` of the robot, each group nearest first; one closer than
    `spacing` to a label already placed is left out, and at most `most` are shown."""
    if not ids:
        return set()
    dist = np.hypot(xy[:, 0] - robot[0], xy[:, 1] - robot[1])
    rank = [(0 if k == selected else 1 if k in observed else 2, d, n) for n, (k, d) in enumerate(zip(ids, dist, strict=True))
            if k == selected or k in observed or d <= radius]
    placed: list[int] = []
    for _, _, n in sorted(rank):
        if len(placed) >= most:
            break
        if all(np.hypot(*(xy[n] - xy[m])) >= spacing for m in placed):
            placed.append(n)
    return {ids[n] for n in placed}


def picked(origin: np.ndarray, direction: np.ndarray, ids: list[int], xy: np.ndarray, z: float = 0.02,
           within: float = 0.5) -> int | None:
    """The landmark a click's ray (from `origin` along `direction`) passes nearest, if within `within`
    metres of it at its height `z`; None where the ray passes none."""
    if not ids:
        return None
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    pts = np.column_stack([xy, np.full(len(xy), z)]) - np.asarray(origin, float)
    along = np.clip(pts @ d, 0.0, None)
    miss = np.linalg.norm(pts - along[:, None] * d, axis=1)
    best = int(np.argmin(miss))
    return ids[best] if miss[best] <= within else None
