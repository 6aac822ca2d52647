"""The app's state in one place: the sequence, its cached front-end, the current and previous
solutions, the live parameters, the correction model, bookmarks and the current frame.

No viser here: the viewer draws what this holds, and the tests and the benchmark drive it directly.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from app.findings import Findings, findings
from app.memo import Kept
from app.navigator import association_differences
from app.solving import PREVIEW_AFTER_S, Solves
from app.tuning import Change, Tuning
from slam.core.errors import InputError
from slam.core.progress import SILENT, Progress
from slam.core.sequence import Sequence
from slam.core.types import FrontEnd, Landmark, Solution
from slam.eval.metrics import aligned_poses, landmark_object_distances, mean_error, planar_alignment, position_errors
from slam.eval.report import alignment_for
from slam.io.cache import default_cache_dir
from slam.io.runfolder import is_run_folder, sequence_location, stored_path
from slam.live import LiveFrontEnd
from slam.mapping import reproject_landmarks
from slam.pipeline import RunSettings, frontend_for, open_run_sequence, run_settings_from_dict, stored_run_settings

if TYPE_CHECKING:  # torch is imported only when a model is used
    from model.settings import Trained

@dataclass
class Bookmark:
    frame: int
    note: str = ""
    detection: int | None = None  # the detection of that frame the note is about (highlighted when it is shown)


@dataclass
class Pinned:
    """B: a solution kept beside the current one (A) to compare with. Either A's solution pinned as it
    was (`run` None; `settings` are the parameters it was solved with, so a session re-solves it), or a
    compare run's as that run wrote it (`run`, its folder; `settings`, the run's). Nothing here changes
    when A's sliders move: a re-solve makes a new Solution for A and leaves this one alone."""

    solution: Solution
    settings: RunSettings
    run: Path | None
    alignment: tuple[np.ndarray, np.ndarray]  # B's own SE(2) onto the ground truth (identity where none)
    errors: np.ndarray | None  # per-frame position error after that alignment

    @property
    def label(self) -> str:
        return f"run {self.run.name}" if self.run is not None else "pinned"

    @property
    def tuning(self) -> Tuning:
        return Tuning.from_settings(self.settings)


@dataclass
class MapAlong:
    """The map re-estimated along a trajectory (`slam.mapping.reproject_landmarks`, what `export-map`
    writes), beside the SLAM map: on simulated worlds each landmark's distance to its true object
    before (the SLAM map) and after (re-estimated), by landmark id, in the ground truth's frame."""

    landmarks: list[Landmark]  # in the solution's frame, as `Solution.landmarks`
    before: dict[int, float]  # id -> metres, the SLAM map's landmark (empty without a world)
    after: dict[int, float]  # id -> metres, the re-estimated landmark

    @property
    def scored(self) -> list[int]:
        """The landmarks scored on both sides: the means compare the same landmarks."""
        return [k for k in self.before if k in self.after]

    def mean(self, side: str) -> float | None:
        errors = getattr(self, side)
        return float(np.mean([errors[k] for k in self.scored])) if self.scored else None


@dataclass
class AppState:
    """What the page shows, in one place (no viser here): the sequence and its settings, the cached
    front-end, the current solution and the one before the last change, the live values, the
    correction model, the pin (B), bookmarks and the current frame. Every cache is a declared field,
    keyed by the object it was made from (never an id, which a later object may reuse)."""

    sequence: Sequence
    settings: RunSettings
    cache_dir: Path | None = None
    frame: int = 0
    bookmarks: list[Bookmark] = field(default_factory=list)
    model_name: str = "none"  # "none", a shipped model's name, or a checkpoint path
    progress: Progress = field(default=SILENT, repr=False)  # hears the opening's front-end (the page shows it)
    # Given only by a start that steps the frames made so far (app.starting), with the solution so far (then
    # `grow`n); else the front-end pass's (cached) and the exact solve's.
    frontend: FrontEnd = field(default=None, repr=False)  # type: ignore[assignment]
    solution: Solution = field(default=None, repr=False)  # type: ignore[assignment]  # what the page shows
    exact: bool = field(init=False, default=True)  # whether `solution` is the exact one (`slamscope run`'s)
    previous: Solution | None = field(init=False, default=None)  # the exact solution before the last change
    solves: Solves = field(init=False, default_factory=Solves)  # the exact solutions, and the solver behind them
    corrected: np.ndarray | None = field(init=False, default=None)
    last_change: Change | None = field(init=False, default=None)
    model: Trained | None = field(init=False, default=None)
    live: LiveFrontEnd | None = field(init=False, default=None)  # what front-end changes re-run from
    pinned: Pinned | None = field(init=False, default=None)  # B, compared with the current solution (A)
    ground_truth: np.ndarray | None = field(init=False, default=None)
    alignment: str = field(init=False, default="none")  # the ATE's, as the run's metrics.json has it
    _align_cache: tuple[Solution, tuple[np.ndarray, np.ndarray]] | None = field(init=False, default=None, repr=False)
    _ab_cache: tuple[Solution, Pinned, dict[int, set[int]]] | None = field(init=False, default=None, repr=False)
    _corrected_map: tuple[np.ndarray, MapAlong] | None = field(init=False, default=None, repr=False)
    _change_cache: tuple[Solution, Solution, dict[int, set[int]]] | None = field(init=False, default=None, repr=False)
    _findings: list[tuple[Solution, bool, Findings]] = field(init=False, default_factory=list, repr=False)  # newest first
    _kept: Kept = field(init=False, default_factory=Kept, repr=False)  # what each frame's drawing asks again

    def __post_init__(self) -> None:
        if self.frontend is None:
            self.frontend = frontend_for(self.sequence, self.settings, self.cache_dir, self.progress)
        solved_here = self.solution is None  # else a start's solution so far: a preview
        if solved_here:
            self.progress.report("solving", 0.0)
            self.solution = self.solves.exact(self.frontend, self.settings)
        self.alignment = alignment_for(self.sequence, None, self.frontend.odometry_source)
        self.grow(self.frontend, self.solution, exact=solved_here)

    @property
    def complete(self) -> bool:
        """Whether every frame of the sequence is in (not while a start that steps the frames made so far goes on)."""
        return len(self.frontend.records) == len(self.sequence)

    def grow(self, frontend: FrontEnd, solution: Solution, exact: bool = False, sequence: Sequence | None = None) -> None:
        """More frames of a start that goes on: the front-end's records and the solution so far (a
        preview); `exact`: every frame, solved (`slamscope run`'s solution, kept with the exact ones);
        `sequence`: where the frames are now (a simulation's folder moved into place)."""
        self.sequence = sequence or self.sequence
        self.frontend, self.solution, self.exact, self.corrected = frontend, solution, exact, None
        truth = self.sequence.ground_truth
        self.ground_truth = None if truth is None else truth[:len(frontend.records)]
        if exact:
            self.solves.keep(frontend, self.settings, solution)

    @classmethod
    def open(cls, path: str | Path, settings: RunSettings | None = None, cache_dir: Path | None = None,
             progress: Progress = SILENT) -> AppState:
        """A sequence (folder, archive or bag) or a run folder (its settings and sequence); `progress` hears
        the front-end's."""
        sequence, settings = cls.target(path, settings)
        return cls(sequence, settings, cache_dir if cache_dir is not None else default_cache_dir(), progress=progress)

    @staticmethod
    def target(path: str | Path, settings: RunSettings | None = None) -> tuple[Sequence, RunSettings]:
        """What `open` opens at `path`: the sequence and its settings (a run folder's own)."""
        from slam.io.formats import read_json

        path = Path(path)
        if is_run_folder(path):
            saved = read_json(path / "settings.json")
            if not isinstance(saved.get("sequence"), str):
                raise InputError(f"{path / 'settings.json'}: expected the run's 'sequence'")
            settings = stored_run_settings(path, saved)
            path = stored_path(path, saved["sequence"])
            if not path.exists():
                raise InputError(f"{path}: the run's sequence is not there any more")
        settings = settings or RunSettings()
        return open_run_sequence(path, settings), settings

    # -- what is drawn ------------------------------------------------------------------------
    @property
    def tuning(self) -> Tuning:
        """The live parameters, read from the settings (their one home)."""
        return Tuning.from_settings(self.settings)

    @property
    def frames(self) -> int:
        return len(self.solution.records)

    def _alignment_of(self, trajectory: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """SE(2) that puts a SLAM estimate on the ground truth (identity for simulated runs)."""
        if self.alignment == "se2" and self.ground_truth is not None:
            return planar_alignment(trajectory, self.ground_truth)
        return np.eye(3), np.zeros(3)

    def _alignment(self) -> tuple[np.ndarray, np.ndarray]:
        """The current solution's alignment, kept while it is the current one."""
        # Keyed by the solution object itself: an id() could be reused by a later solution.
        if self._align_cache and self._align_cache[0] is self.solution:
            return self._align_cache[1]
        rt = self._alignment_of(self.solution.trajectory)
        self._align_cache = (self.solution, rt)
        return rt

    def aligned(self, poses: np.ndarray) -> np.ndarray:
        """Planar poses in the ground truth's frame (the SLAM estimate's alignment applied)."""
        return aligned_poses(poses, *self._alignment())

    def errors(self, poses: np.ndarray | None) -> np.ndarray | None:
        """Per-frame position error (m) against ground truth after the alignment; nan where none (read-only)."""
        return None if poses is None else self.kept(("errors", id(poses)), poses, lambda: self._errors(poses, self._alignment()))

    def kept(self, key: tuple, of: object, make: Callable[[], np.ndarray | None]) -> np.ndarray | None:
        """`make()`, made once while the solution and the alignment are the current ones (app.memo)."""
        return self._kept.get((self.solution, self.alignment), key, of, make)

    def _errors(self, poses: np.ndarray, alignment: tuple[np.ndarray, np.ndarray]) -> np.ndarray | None:
        if self.ground_truth is None:
            return None
        return position_errors(aligned_poses(poses, *alignment)[:, :2], self.ground_truth[:, :2])

    def mean_ate(self, poses: np.ndarray | None) -> float | None:
        return mean_error(self.errors(poses))

    def _mean_ate_of(self, solution: Solution) -> float | None:
        """A solution's mean ATE after its own alignment (what mean_ate says of it while it is the current one)."""
        return mean_error(self._errors(solution.trajectory, self._alignment_of(solution.trajectory)))

    # -- changes ------------------------------------------------------------------------------
    def live_frontend(self) -> LiveFrontEnd:
        """What front-end changes re-run from (slam.live): the front-end the state opened with, and per
        frame what the front-end's live values do not change, kept by one pass over the sequence on
        the first change (the viewer makes that pass on a thread of its own as soon as it opens)."""
        if self.live is None:
            self.live = LiveFrontEnd(self.sequence, self.settings, self.frontend, self.cache_dir)
        return self.live

    def retune(self, tuning: Tuning, progress: Progress = SILENT, shown: Callable[[Change], None] | None = None,
               lock: AbstractContextManager | None = None) -> Change:
        """Re-solve with new parameters from the cached front-end (segmentation re-run only when its own
        parameters changed), `progress` hearing how far it is, and settle on the exact solution:
        `slamscope run`'s at the same settings. Where that is not at hand at once, and `shown` listens,
        a preview (the batch re-solve along the last trajectory) is shown first (`shown` hears its
        Change, then the exact one's). `lock` is held while this state changes (the viewer's drawing
        lock), never while solving. The exact solution before the change is kept for comparison."""
        t0 = time.perf_counter()
        lock = lock or nullcontext()
        before = self.solution if self.exact else (self.previous or self.solution)
        rerun = any(getattr(tuning, k) != getattr(self.tuning, k) for k in Tuning.FRONTEND)
        live = self.live_frontend() if rerun else None  # made (if not yet) before the settings change
        settings = tuning.applied(self.settings)
        frontend = self._frontend_at(settings, live, progress) if live is not None else self.frontend
        solution = self.solves.known(frontend, settings)
        if solution is None and shown is not None and self.solves.expected_seconds(frontend, settings) > PREVIEW_AFTER_S:
            preview = self.solves.preview(frontend, settings, before.trajectory)
            shown(self._settled(lock, settings, frontend, before, preview, False, time.perf_counter() - t0, rerun))
        if solution is None:
            solution = self.solves.exact(frontend, settings, progress, pose_covariances=False)
        change = self._settled(lock, settings, frontend, before, solution, True, time.perf_counter() - t0, rerun)
        if shown is not None:
            shown(change)
        self.solves.complete(solution)  # the poses' marginals, once the answer is on the page
        return change

    def _settled(self, lock: AbstractContextManager, settings: RunSettings, frontend: FrontEnd, before: Solution,
                 solution: Solution, exact: bool, seconds: float, rerun: bool) -> Change:
        """The state at its new settings, showing `solution` (the exact one, or a preview); its Change."""
        with lock:
            self.settings, self.frontend = settings, frontend
            self.previous, self.solution, self.exact, self.corrected = before, solution, exact, None
            self.last_change = Change(self._mean_ate_of(before), self._mean_ate_of(solution), seconds, rerun,
                                      len(before.landmarks), len(solution.landmarks), exact,
                                      solution.settings.get("backend", {}).get("calibration_estimate"))
            return self.last_change

    def _frontend_at(self, settings: RunSettings, live: LiveFrontEnd, progress: Progress = SILENT) -> FrontEnd:
        """The front-end at `settings`: re-run from the live pass where it covers them, else computed (cached)."""
        return (live.rerun(settings, progress) if live.covers(settings)
                else frontend_for(self.sequence, settings, self.cache_dir))

    # -- A/B: a pinned solution (B) beside the current one (A) ---------------------------------
    def _pin(self, solution: Solution, settings: RunSettings, run: Path | None = None) -> Pinned:
        alignment = self._alignment_of(solution.trajectory)
        self.pinned = Pinned(solution, settings, run, alignment, self._errors(solution.trajectory, alignment))
        return self.pinned

    def pin(self) -> Pinned:
        """Keep the current solution as B (the sliders then change A only)."""
        return self._pin(self.solution, self.settings)

    def unpin(self) -> None:
        self.pinned = None

    def pin_settings(self, settings: RunSettings) -> Pinned:
        """B as the exact solution at `settings` (a saved pin reopened), over the front-end at its own values
        (re-run from the live pass where they differ from A's, as a slider change would)."""
        same = replace(settings, association=self.settings.association, backend=self.settings.backend) == self.settings
        frontend = self.frontend if same else self._frontend_at(settings, self.live_frontend())
        return self._pin(self.solves.exact(frontend, settings), settings)

    def compare_run(self, path: str | Path) -> Pinned:
        """A finished run folder as B, as it was written (records, estimate, landmarks). Refused, one
        InputError, unless it is a run over this very sequence (slam.mapping's check by stamps, odometry
        and ground truth, as export-map's --sequence) and all of it."""
        from slam.io.runfolder import open_run

        run = open_run(path)
        run.check_sequence(self.sequence, Path(sequence_location(self.sequence)))
        if len(run.records) != self.frames:
            raise InputError(f"{run.path}: the run has {len(run.records)} frames, this sequence {self.frames}; "
                             "expected a run over the whole sequence")
        solution = Solution(run.records, run.poses("estimate"), run.landmarks)
        return self._pin(solution, run_settings_from_dict(run.settings, run.path / "settings.json"), run.path.resolve())

    def changed_associations(self) -> dict[int, set[int]]:
        """Frame -> its detections whose landmark changed with the last live change (the navigator's
        comparison, landmarks matched by where they were made); kept per (before, after)."""
        if self.previous is None:
            return {}
        cached = self._change_cache
        if cached is None or cached[0] is not self.previous or cached[1] is not self.solution:
            cached = self._change_cache = (self.previous, self.solution,
                                           association_differences(self.previous.records, self.solution.records))
        return cached[2]

    def ab_differences(self) -> dict[int, set[int]]:
        """Frame -> its detections whose landmark differs between A and B (the navigator's comparison;
        landmarks matched by where they were made); empty with nothing pinned. Kept per (A, B)."""
        if self.pinned is None:
            return {}
        cached = self._ab_cache
        if cached is None or cached[0] is not self.solution or cached[1] is not self.pinned:
            cached = self._ab_cache = (self.solution, self.pinned,
                                       association_differences(self.pinned.solution.records, self.solution.records))
        return cached[2]

    def pinned_aligned(self, poses: np.ndarray) -> np.ndarray:
        """B's planar poses in the ground truth's frame, by B's own alignment (as A's are by A's)."""
        assert self.pinned is not None
        return aligned_poses(poses, *self.pinned.alignment)

    def set_model(self, name: str) -> None:
        """Use a correction model by name (see load_model); a bad one is refused here, with the model unchanged."""
        from model.correction import load_model

        model = load_model(name)
        self.model_name, self.model = name, model
        self.corrected = None

    @property
    def model_note(self) -> str | None:  # model.robot's line at the current settings (self-calibration changes it)
        from model.robot import sequence_note

        return None if self.model is None else sequence_note(self.model_name, self.model.metadata, self.sequence, self.settings)

    def correct(self) -> np.ndarray | None:
        """The LSTM-corrected poses of the current solution (computed once per solution and model); none
        before every frame is in (a model corrects whole trajectories)."""
        if self.model is None or not self.complete:
            return None
        if self.corrected is None:
            from model.correction import correct_solution

            self.corrected = correct_solution(self.model, self.solution)
        return self.corrected

    def map_along(self, poses: np.ndarray) -> MapAlong:
        """The landmarks re-estimated from the solution's observations seen from `poses` (one per frame,
        in the solution's frame), scored against the true objects where the world is known."""
        landmarks = reproject_landmarks(self.solution.records, poses)
        return MapAlong(landmarks, self._object_distances(self.solution.landmarks), self._object_distances(landmarks))

    def _object_distances(self, landmarks: list[Landmark]) -> dict[int, float]:
        # Scored where they are drawn: in the ground truth's frame (the identity on simulated wheel runs).
        if self.sequence.world is None:
            return {}
        placed = [replace(lm, position=self.aligned(np.array([[*lm.position, 0.0]]))[0, :2]) for lm in landmarks]
        return landmark_object_distances(placed, self.sequence.world)

    def corrected_map(self) -> MapAlong | None:
        """The map along the LSTM-corrected trajectory (the paper's closing use case), computed once per
        correction; None without a correction model."""
        corrected = self.correct()
        if corrected is None:
            return None
        cached = self._corrected_map
        if cached is None or cached[0] is not corrected:
            cached = self._corrected_map = (corrected, self.map_along(corrected))
        return cached[1]

    def findings(self, solution: Solution | None = None) -> Findings:
        """What the page says of a solution beyond its trajectory (app.findings): the current one's by
        default; kept for the last three (the current, the one before a change, B)."""
        solution = solution or self.solution
        for made_for, complete, found in self._findings:
            if made_for is solution and complete == self.complete:
                return found
        # A start that goes on has not written every frame yet: the reading's warnings (which sample the
        # sequence's frames) come once it is complete.
        found = findings(self.sequence, solution, self.alignment, reading=self.complete)
        self._findings = [(solution, self.complete, found), *self._findings[:2]]
        return found

    def clamp(self, frame: int) -> int:
        return int(min(max(frame, 0), self.frames - 1))
