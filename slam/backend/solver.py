"""The exact solve of one front-end, again and again (the app's live values, a sweep): `Solver`.

Every answer is `solve`'s at the same settings, bit for bit (the one loop, associate_and_solve, with
the iSAM2 back-end), only found sooner:
* what each frame puts into the graph whatever its associations is made once (FrameFactors);
* a solve records, per frame, the association thresholds under which that frame decides as it did
  (NearestNeighbourAssociator's intervals), and keeps the loop's books and the back-end's state now
  and then (checkpoints). At another threshold every frame before the first one whose interval leaves
  it out decides alike, so the solve resumes from the last checkpoint at or before that frame; where
  no frame decides otherwise the answer is the last one (its settings saying the new threshold).
Resuming needs distance gating: with Mahalanobis gating every solve starts from the first frame.
With self-calibration the answer is guarded as `solve`'s is (slam.backend.calibration.guarded): where
the calibration is not beyond chance it is plain SLAM's, from a Solver of its own that resumes alike.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from slam.backend.associate import AssociationSettings, NearestNeighbourAssociator
from slam.backend.calibration import guarded
from slam.backend.factors import BackendSettings
from slam.backend.isam2 import FrameFactors, ISAM2Backend, ISAM2State
from slam.backend.solve import Books, associate_and_solve, confident
from slam.core.progress import SILENT, Progress
from slam.core.types import FrontEnd, Solution


@dataclass
class Checkpoint:
    books: Books  # the loop's, before `books.frame`
    backend: ISAM2State


@dataclass
class SolvedRun:
    """One finished solve: its answer, the back-end it ended with, and what a resume needs."""

    threshold: float
    solution: Solution
    backend: ISAM2Backend
    intervals: np.ndarray  # (frames, 2): per frame the thresholds [lo, hi) that give its decisions
    checkpoints: list[Checkpoint] = field(default_factory=list)
    resumed_from: int = 0  # the frame this solve began at (0: a full solve)


class Solver:
    """`solve(frontend, association, backend)` at any threshold, resumed where it can be (see the
    module's docstring). `every`, `budget_s`: a checkpoint at most `every` frames after the last
    (default: a twentieth of the sequence, 20 to 200 frames), and as soon as `budget_s` seconds went
    by since it (the later frames cost more), but never so often that the copies cost more than 5 %
    of the solve. Not thread-safe: one caller at a time."""

    def __init__(self, frontend: FrontEnd, association: AssociationSettings | None = None,
                 backend: BackendSettings | None = None, every: int | None = None, budget_s: float = 0.25) -> None:
        self.association = association or AssociationSettings()
        self.settings = backend or BackendSettings()
        self.source = frontend  # as given (`frontend`: the unconfident observations left out)
        self.frontend = confident(frontend, self.association.min_confidence)
        self.factors = FrameFactors(self.settings)
        self.resumable = not self.association.mahalanobis
        self.every = every or min(200, max(20, len(frontend.records) // 20))
        self.budget_s = budget_s
        self.last: SolvedRun | None = None
        # With self-calibration: plain SLAM's Solver, whose answer is given where the calibration is not
        # beyond chance (slam.backend.calibration.guarded), and the answer the last solve gave.
        self.plain: Solver | None = None
        self.answer: Solution | None = None

    @property
    def frames(self) -> int:
        return len(self.frontend.records)

    def first_change(self, threshold: float) -> int:
        """The first frame whose decisions differ at `threshold` from the last solve's (0 with none
        before, or where the solves cannot resume; `frames` where none differs)."""
        first = self._own_first_change(threshold)
        return min(first, self.plain.first_change(threshold)) if self._answered_by_plain() else first

    def start_frame(self, threshold: float) -> int:
        """The frame a solve at `threshold` would start from (`frames`: nothing to solve again)."""
        first = self.first_change(threshold)
        checkpoint = None if first == self.frames else self._checkpoint(first)
        return first if first == self.frames else checkpoint.books.frame if checkpoint is not None else 0

    def same_range(self) -> tuple[float, float]:
        """The thresholds [lo, hi) that give exactly the last solve's answer (nan, nan: none known)."""
        if self.last is None or not self.resumable or not self.frames:
            return np.nan, np.nan
        lo, hi = float(self.last.intervals[:, 0].max()), float(self.last.intervals[:, 1].min())
        if self._answered_by_plain():
            plain_lo, plain_hi = self.plain.same_range()
            lo, hi = max(lo, plain_lo), min(hi, plain_hi)
        return lo, hi

    def solve(self, threshold: float | None = None, progress: Progress = SILENT,
              pose_covariances: bool = True) -> Solution:
        """The exact solution at `threshold` (default: the association settings'). With
        `pose_covariances` False the poses' marginals may be left out (None), for `pose_covariances()`
        to add later (a quarter of a second on 4,600 frames)."""
        t = float(self.association.threshold if threshold is None else threshold)
        last, first = self.last, self._own_first_change(t)
        if last is not None and first == self.frames:
            self.last = replace(last, threshold=t, solution=_at_threshold(last.solution, t), resumed_from=first)
        else:
            self.last = self._solved(t, first, progress)
        self.answer = guarded(self.last.solution, lambda: self._plain().solve(t, progress, pose_covariances))
        if pose_covariances:
            self.pose_covariances()
        return self.answer

    def pose_covariances(self) -> np.ndarray | None:
        """The last answer's pose marginals, computed once and kept in it."""
        last = self.last
        assert last is not None and self.answer is not None, "solve first"
        if self._answered_by_plain():
            self.answer.pose_covariances = self.plain.pose_covariances()
        elif last.solution.pose_covariances is None and self.frames:
            last.solution.pose_covariances = last.backend.pose_covariances()
        return self.answer.pose_covariances

    def _answered_by_plain(self) -> bool:
        return self.plain is not None and self.answer is not None and self.last is not None \
            and self.answer is not self.last.solution

    def _own_first_change(self, threshold: float) -> int:
        """first_change of this Solver's own solves (with self-calibration, whatever plain SLAM's)."""
        last = self.last
        if last is None or not self.resumable:
            return 0
        lo, hi = last.intervals[:, 0], last.intervals[:, 1]
        outside = np.nonzero(~((lo <= threshold) & (threshold < hi)))[0]
        return int(outside[0]) if len(outside) else self.frames

    def _plain(self) -> Solver:
        if self.plain is None:
            self.plain = Solver(self.source, self.association, replace(self.settings, self_calibrate=False),
                                self.every, self.budget_s)
        return self.plain

    def _solved(self, t: float, first: int, progress: Progress) -> SolvedRun:
        """A solve at `t` from the last checkpoint at or before frame `first` (from the start where none)."""
        last, checkpoint = self.last, self._checkpoint(first)
        associator = NearestNeighbourAssociator(replace(self.association, threshold=t), record=self.resumable)
        backend = ISAM2Backend(self.settings, self.factors, pose_covariances=False)
        books, checkpoints, start = None, [], 0
        if checkpoint is not None and last is not None:
            books, start = checkpoint.books.copy(), checkpoint.books.frame
            backend.restore(checkpoint.backend)
            associator.intervals = [(float(lo), float(hi)) for lo, hi in last.intervals[:start]]
            checkpoints = [c for c in last.checkpoints if c.books.frame <= start]
        keep = self._keeper(backend, checkpoints) if self.resumable else None
        solution = associate_and_solve(self.frontend, associator, backend, progress, books, keep)
        intervals = np.array(associator.intervals or [], dtype=float).reshape(-1, 2)
        return SolvedRun(t, solution, backend, intervals, checkpoints, start)

    def _checkpoint(self, first: int) -> Checkpoint | None:
        """The last solve's latest checkpoint at or before frame `first`."""
        if self.last is None:
            return None
        return max((c for c in self.last.checkpoints if c.books.frame <= first), key=lambda c: c.books.frame, default=None)

    def _keeper(self, backend: ISAM2Backend, checkpoints: list[Checkpoint]):
        """The loop's before_frame: a checkpoint by the rule in the class's docstring."""
        since = [time.perf_counter(), 0.0]  # when the last checkpoint was made, and what it cost

        def keep(books: Books) -> None:
            last_frame = checkpoints[-1].books.frame if checkpoints else -self.every
            waited = time.perf_counter() - since[0]
            if books.frame - last_frame >= self.every or waited >= max(self.budget_s, 20 * since[1]):
                t0 = time.perf_counter()
                checkpoints.append(Checkpoint(books.copy(), backend.checkpoint()))
                since[:] = [time.perf_counter(), time.perf_counter() - t0]

        return keep


def _at_threshold(solution: Solution, threshold: float) -> Solution:
    """The same solution, its settings saying `threshold` (every frame decided alike there)."""
    associator = {**solution.settings["associator"], "threshold": threshold}
    return replace(solution, settings={**solution.settings, "associator": associator})
