"""`FrameView`: what a frame's layers, images and panels are drawn from (the state at one frame, each
part worked out once, on first use)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Callable

    from app.inspection import LandmarkHistory, Selection
    from app.state import AppState
    from slam.core.types import FrameRecord, Landmark
    from slam.eval.association import Decision


@dataclass
class FrameView:
    """What the layers of frame `i` are drawn from, each part read once and only when a layer needs it."""

    state: AppState
    i: int
    read: Callable[[int], tuple[np.ndarray, np.ndarray]] | None = None  # decoded images (the viewer's, read ahead)
    selection: Selection | None = None  # the landmark looked at closely
    bookmarked: int | None = None  # the detection a bookmark of this frame is about

    @cached_property
    def record(self) -> FrameRecord:
        return self.state.solution.records[self.i]

    @cached_property
    def poses(self) -> dict[str, np.ndarray | None]:
        s = self.state
        # The odometry by its own alignment where the run is aligned (it starts in a frame of its own).
        odometry = (s.kept(("odometry",), None, lambda: s.aligned(s.solution.odometry)) if s.alignment == "none"
                    else s.findings().odometry_aligned)
        return {"odometry": odometry,
                "estimate": s.aligned(s.solution.trajectory),
                "corrected": None if s.corrected is None else s.aligned(s.corrected),
                "ground_truth": s.ground_truth}

    @property
    def pose(self) -> np.ndarray:
        return self.poses["estimate"][self.i]

    @cached_property
    def images(self) -> tuple[np.ndarray, np.ndarray]:
        if self.read is not None:
            return self.read(self.i)
        frame = self.state.sequence.frame(self.i)
        return frame.rgb(), frame.depth()

    @cached_property
    def landmarks(self) -> tuple[list[Landmark], np.ndarray]:
        """The landmarks made by this frame and their (K,2) places in the view."""
        made = [lm for lm in self.state.solution.landmarks if lm.first_frame <= self.i]
        return made, self.in_view(np.array([lm.position for lm in made]))

    @cached_property
    def all_landmarks(self) -> dict[int, np.ndarray]:
        """Every landmark of the solution, by id, at its place in the view."""
        landmarks = self.state.solution.landmarks
        return dict(zip((lm.id for lm in landmarks), self.in_view(np.array([lm.position for lm in landmarks])), strict=True))

    def in_view(self, xy: np.ndarray) -> np.ndarray:
        """(K,2) positions in the solution's frame to the view's (the ground truth's), in one go."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        return self.state.aligned(np.column_stack([xy, np.zeros(len(xy))]))[:, :2]

    @property
    def selected(self) -> int | None:
        return None if self.selection is None else self.selection.id

    @cached_property
    def history(self) -> LandmarkHistory | None:
        return None if self.selection is None else self.selection.history(self.state)

    @cached_property
    def pinned_record(self) -> FrameRecord | None:
        """B's record of this frame (None with nothing pinned)."""
        p = self.state.pinned
        return p.solution.records[self.i] if p is not None and self.i < len(p.solution.records) else None

    @cached_property
    def differs(self) -> set[int]:
        """This frame's detections whose landmark differs between A and B."""
        return self.state.ab_differences().get(self.i, set())

    @cached_property
    def decided(self) -> dict[int, Decision] | None:
        """This frame's association decisions scored against the truth, by detection (None: no truth)."""
        found = self.state.findings()
        return None if found.score is None else found.by_frame.get(self.i, {})

    @property
    def wrong(self) -> set[int]:
        """This frame's detections whose decision the truth says was wrong."""
        return {k for k, d in (self.decided or {}).items() if d.wrong}

    @cached_property
    def highlight(self) -> set[int]:
        """The detections a bookmark of this frame talks about: those whose cluster shows the true object its
        note names ("object N", as the shipped sessions' notes do)."""
        notes = " ".join(b.note for b in self.state.bookmarks if b.frame == self.i)
        objects = {int(n) for n in re.findall(r"\bobject (\d+)", notes)}
        return {k for k, c in enumerate(self.record.clusters) if c is not None and c.instance in objects}

    @cached_property
    def before(self) -> tuple[FrameRecord | None, set[int]]:
        """This frame's record before the last change, and its detections that went elsewhere since."""
        s = self.state
        if s.previous is None or self.i >= len(s.previous.records):
            return None, set()
        return s.previous.records[self.i], s.changed_associations().get(self.i, set())
