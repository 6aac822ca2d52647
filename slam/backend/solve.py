"""The one solve loop, `associate_and_solve(frontend, associator, backend)`, and its two uses:
iSAM2 frame by frame (`solve`, what `slamscope run` writes) and the batch re-solve from a given
trajectory (`resolve`)."""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from slam.backend.associate import AssociationSettings, Associator, LandmarkMap, NearestNeighbourAssociator
from slam.backend.base import Backend, BackendResult
from slam.backend.batch import BatchBackend
from slam.backend.calibration import guarded
from slam.backend.factors import BackendSettings
from slam.backend.isam2 import ISAM2Backend
from slam.core.progress import SILENT, Progress
from slam.core.types import Association, FrameRecord, FrontEnd, Landmark, Solution


def confident(frontend: FrontEnd, min_confidence: float) -> FrontEnd:
    """The front-end with the observations of detections below `min_confidence` left out."""
    if min_confidence <= 0:
        return frontend
    return FrontEnd([confident_record(r, min_confidence) for r in frontend.records], frontend.settings, frontend.key)


def confident_record(r: FrameRecord, min_confidence: float) -> FrameRecord:
    """One record with the observations of detections below `min_confidence` left out."""
    kept = [o for o in r.observations if r.detections[o.detection].score >= min_confidence]
    return r if len(kept) == len(r.observations) else replace(r, observations=kept)


Step = tuple[list[Association], np.ndarray | None, dict[int, np.ndarray]]  # a record's associations, estimate, landmarks


@dataclass
class Books:
    """The loop's own state before frame `frame`: the ids handed out, every landmark made (its record:
    label, observation count, first frame; positions are filled in at the end), the associator's view
    of the back-end's map and each frame's step so far. A solve may start from a copy of another's
    (slam.backend.solver), its back-end restored to the same frame."""

    frame: int = 0
    next_id: int = 0
    made: dict[int, Landmark] = field(default_factory=dict)  # by id, in the order made
    landmarks: LandmarkMap = field(default_factory=LandmarkMap)
    steps: list[Step] = field(default_factory=list)  # per record so far

    def copy(self) -> Books:
        """A copy that the loop going on changes nothing of (steps and maps are never changed in place)."""
        return Books(self.frame, self.next_id, {k: copy.copy(lm) for k, lm in self.made.items()}, self.landmarks,
                     list(self.steps))


def associate_and_solve(frontend: FrontEnd, associator: Associator, backend: Backend,
                        progress: Progress = SILENT, books: Books | None = None,
                        before_frame: Callable[[Books], None] | None = None) -> Solution:
    """Associate every record's observations and solve: the one loop behind `solve` and `resolve`.

    Frame by frame: the back-end says where the frame is (`predict`); the associator matches its
    observations there against the back-end's landmarks (with their covariances when it gates by
    them); the frame goes into the back-end with its associations, less those a repair took out of
    the graph. Here, and only here, are landmark ids handed out (never one twice), each landmark's
    record (slam.types.Landmark: label, observation count, first frame) made and kept. The
    associator's view of the landmarks (LandmarkMap) is refreshed from the back-end after a frame that
    associated something or a repair that removed a landmark of it.
    At the end (`finish`): the trajectory and the landmarks still in the graph; each record keeps
    the associations of those landmarks, and its estimate and landmark positions are the back-end's
    right after the frame where it gives them (iSAM2), else the final ones (the batch). Every
    observation in the records is used (`solve` and `resolve` first leave out the unconfident).
    `books`: start from these (a copy of another solve's at a frame; the back-end then restored to
    it); `before_frame`: called with the books before each frame (where a resumable solve keeps them)."""
    books = books if books is not None else Books()
    with progress.step("back-end", len(frontend.records)) as advance:
        if books.frame:
            advance(books.frame)
        for r in frontend.records[books.frame:]:
            if before_frame is not None:
                before_frame(books)
            _associated(r, associator, backend, books)
            advance()
    return _assembled(frontend, books.steps, books.made, backend.finish(), associator, backend)


def _associated(r: FrameRecord, associator: Associator, backend: Backend, books: Books) -> None:
    """One frame through the loop (see associate_and_solve), its step added to the books."""
    pose = backend.predict(r)
    landmarks = books.landmarks
    if associator.needs_covariances and landmarks.ids:
        landmarks.covariances = backend.landmark_covariances()
    assocs = associator.associate(r.observations, pose, landmarks, books.next_id)
    books.next_id = max((a.landmark + 1 for a in assocs if a.new), default=books.next_id)
    added = backend.add(r, pose, assocs)
    kept = [a for a in assocs if a.landmark not in added.dropped] if added.dropped else assocs
    made = books.made
    for a in kept:
        if a.new:
            made[a.landmark] = Landmark(a.landmark, r.observations[a.observation].label, np.full(2, np.nan),
                                        np.full((2, 2), np.nan), 0, r.index)
        made[a.landmark].observations += 1
    if kept or added.removed & set(landmarks.ids):
        ids, positions = backend.landmarks()
        landmarks = books.landmarks = (landmarks.moved(positions) if ids == landmarks.ids
                                       else LandmarkMap(ids, [made[k].label for k in ids], positions))
    seen = {}
    if added.estimate is not None:
        seen = {a.landmark: landmarks.positions[landmarks.rows[a.landmark]].copy() for a in kept}
    books.steps.append((kept, added.estimate, seen))
    books.frame += 1


class Incremental:
    """The one loop a record at a time, as the records come (the app's start, while the front-end and the
    simulation go on): `add` each record in order (the unconfident observations already left out);
    `so_far` is the solution of the records added (a preview: each record's estimate right after its
    frame, the trajectory those estimates, the landmarks where the back-end has them now); `finish`
    gives what associate_and_solve would, bit for bit (the same steps)."""

    def __init__(self, associator: Associator, backend: Backend) -> None:
        self.associator, self.backend = associator, backend
        self.books = Books()
        self.records: list[FrameRecord] = []

    def add(self, record: FrameRecord) -> None:
        _associated(record, self.associator, self.backend, self.books)
        self.records.append(record)

    def so_far(self) -> Solution:
        books, view = self.books, self.books.landmarks
        records = [replace(r, associations=assocs, estimate=estimate, landmarks=seen)
                   for r, (assocs, estimate, seen) in zip(self.records, books.steps, strict=True)]
        trajectory = np.array([r.estimate for r in records], dtype=float).reshape(-1, 3)
        landmarks = [replace(books.made[k], position=view.positions[j]) for j, k in enumerate(view.ids)]
        return Solution(records, trajectory, landmarks, {"associator": self.associator.settings_dict(),
                                                         "backend": self.backend.settings_dict()})

    def finish(self, frontend: FrontEnd) -> Solution:
        """The whole solution, `frontend` holding the records added (and no other)."""
        assert len(frontend.records) == len(self.records), "finish takes the records added"
        return _assembled(frontend, self.books.steps, self.books.made, self.backend.finish(), self.associator,
                          self.backend)


def _assembled(frontend: FrontEnd, steps: list[Step], made: dict[int, Landmark], result: BackendResult,
               associator: Associator, backend: Backend) -> Solution:
    """The solution from the loop's books and the back-end's final estimate: each record keeps the
    associations of the landmarks still in the graph, its estimate and landmark positions the
    back-end's right after the frame where it gives them, else the final ones."""
    final = result.landmarks
    out = []
    for i, (r, (assocs, estimate, seen)) in enumerate(zip(frontend.records, steps, strict=True)):
        assocs = [a for a in assocs if a.landmark in final]  # a repair may have removed one since
        if estimate is None:
            estimate, seen = result.trajectory[i], {a.landmark: final[a.landmark] for a in assocs}
        out.append(replace(r, associations=assocs, estimate=estimate,
                           landmarks={k: v for k, v in seen.items() if k in final}))
    kept_landmarks = [lm for k, lm in made.items() if k in final]
    for lm in kept_landmarks:
        lm.position = final[lm.id]
        lm.covariance = result.covariances.get(lm.id, lm.covariance)  # else nan: the back-end gave none
    settings = {"associator": associator.settings_dict(), "backend": backend.settings_dict()}
    return Solution(out, result.trajectory, kept_landmarks, settings, result.pose_covariances, result.repairs)


def solve(frontend: FrontEnd, association: AssociationSettings | None = None,
          backend: BackendSettings | None = None, progress: Progress = SILENT,
          plain: Callable[[], Solution] | None = None) -> Solution:
    """Associate and solve frame by frame with iSAM2 (nearest-neighbour association at the odometry's
    prediction from the last estimate, against iSAM2's landmark estimates and, for Mahalanobis
    gating, their marginal covariances). Each record's estimate is iSAM2's right after the frame. With
    self-calibration, plain SLAM's answer where the calibration is not beyond chance (calibration.guarded);
    `plain`: that answer, where the caller makes it anyway (else it is solved here when needed)."""
    association = association or AssociationSettings()
    solution = associate_and_solve(confident(frontend, association.min_confidence),
                                   NearestNeighbourAssociator(association), ISAM2Backend(backend), progress)
    return guarded(solution, plain or (lambda: solve(frontend, association, replace(backend, self_calibrate=False),
                                                     progress)))


def resolve(frontend: FrontEnd, poses: np.ndarray, association: AssociationSettings | None = None,
            backend: BackendSettings | None = None, covariances: bool = False) -> Solution:
    """Fast re-solve for live tuning: re-associate every frame seen from `poses` (a previous
    solution's trajectory), then solve the whole graph in one batch (`BatchBackend`).

    Landmark positions during association are running means of their observed points. This is an
    approximation of `solve` (which re-associates against iSAM2's estimate as it goes); the tests
    check that both give close ATEs. Each record's `estimate` is the batch pose; `covariances`:
    the landmarks' marginal covariances (else NaN). With self-calibration, guarded as `solve` is.
    """
    association = association or AssociationSettings()
    frontend = confident(frontend, association.min_confidence)
    if len(poses) != len(frontend.records):
        raise ValueError(f"{len(poses)} poses for {len(frontend.records)} frames")
    solution = associate_and_solve(frontend, NearestNeighbourAssociator(association),
                                   BatchBackend(poses, backend, covariances))
    return guarded(solution, lambda: resolve(frontend, poses, association, replace(backend, self_calibrate=False),
                                             covariances))
