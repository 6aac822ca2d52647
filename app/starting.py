"""The app's start, frame by frame: a sequence is steppable as its front-end goes, not after it (and the
built-in demo as its simulation goes, app.demo).

`Start` makes each frame's front-end record (slam.frontend's FrontEndPass) and its step of the solve
(slam.backend's Incremental: the one loop, a record at a time) on a thread of its own, and grows the
app's state with them: the page steps the frames made so far, and its numbers are a preview (each
frame's estimate right after it, the landmarks as they are now) until every frame is in. Then the
front-end goes to the cache, the state holds the solve's `finish` (bit for bit `slamscope run`'s
solution: the same steps), and what front-end changes re-run from (slam.live) was kept on the way, so
the first cluster-tolerance change needs no pass of its own.
"""

from __future__ import annotations

import contextlib
import functools
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from dataclasses import replace
from pathlib import Path

from app.state import AppState
from slam.backend.associate import NearestNeighbourAssociator
from slam.backend.calibration import guarded
from slam.backend.isam2 import ISAM2Backend
from slam.backend.solve import Incremental, confident, confident_record, solve
from slam.core.progress import SILENT, Progress
from slam.core.sequence import Frame, Sequence
from slam.core.types import FrontEnd, Solution
from slam.frontend.detect import SimulatedDetector
from slam.frontend.frontend import FrontEndPass
from slam.live import FrameInputs, LiveFrontEnd, frame_inputs
from slam.pipeline import RunSettings, frontend_pass

Grown = Callable[[FrontEnd, Solution, bool, Sequence | None], None]  # AppState.grow's arguments


def decoded_once(frame: Frame) -> Frame:
    """The frame with each image decoded on first use and kept (the front-end and the live inputs read
    the same depth)."""
    instances = frame.load_instances
    return replace(frame, load_rgb=functools.cache(frame.load_rgb), load_depth=functools.cache(frame.load_depth),
                   load_instances=None if instances is None else functools.cache(instances))


class Start:
    """The app's state made frame by frame (see the module's docstring) on a thread of its own.

    `frames`: the frames as they come (a simulation's, frame 0 first); None: every frame of `sequence`,
    decoded ahead. `final()`: the sequence once every frame is made (a simulation's folder moved into
    place), else `sequence`. The state grows every `every_s` seconds; `attach` hands the growth to the
    viewer (which redraws under its lock) once it draws the state."""

    def __init__(self, sequence: Sequence, settings: RunSettings, cache_dir: Path | None,
                 frames: Iterable[Frame] | None = None, final: Callable[[], Sequence] | None = None,
                 every_s: float = 0.5, pass_: FrontEndPass | None = None) -> None:
        self.sequence, self.settings, self.cache_dir = sequence, settings, cache_dir
        self.pass_ = pass_ or frontend_pass(sequence, settings, cache_dir)
        self.frames, self.final, self.every_s = frames, final, every_s
        self.state: AppState | None = None
        self.first = threading.Event()  # the state has its first frame (or the start failed)
        self.done = threading.Event()  # every frame in and solved (or the start failed)
        self.error: BaseException | None = None
        self.made = 0  # frames in so far
        self.seconds: dict[str, float] = {}  # "first frame", "every frame": from the start
        self._grown: Grown | None = None
        self._lock = threading.RLock()
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._run, daemon=True, name="start")

    def start(self) -> Start:
        self._t0 = time.monotonic()
        self._thread.start()
        return self

    def first_state(self) -> AppState:
        """The state with its first frame (waits for it); the start's error if it failed before."""
        self.first.wait()
        if self.state is None:
            assert self.error is not None
            raise self.error
        return self.state

    def attach(self, grown: Grown) -> None:
        """From now on the state grows through `grown` (the viewer's)."""
        with self._lock:
            self._grown = grown

    @contextlib.contextmanager
    def paused(self) -> Iterator[None]:
        """The state does not grow inside (the viewer being made draws it): the start waits."""
        with self._lock:
            yield

    def _run(self) -> None:
        try:
            self._make()
        except BaseException as e:  # told where the start is waited for (the page shows the frames so far)
            self.error = e
            traceback.print_exc()
        finally:
            self.first.set()
            self.done.set()

    def _make(self) -> None:
        s, pass_ = self.settings, self.pass_
        segmenter, detector = pass_.segmenter, pass_.detector
        solving = Incremental(NearestNeighbourAssociator(s.association), ISAM2Backend(s.backend))
        simulated = detector if isinstance(detector, SimulatedDetector) else None
        records, inputs, shown = [], [], 0.0
        for frame, record in pass_.records(self._decoded()):
            records.append(record)
            inputs.append(frame_inputs(self.sequence, segmenter, frame, record.detections, simulated))
            solving.add(confident_record(record, s.association.min_confidence))
            self.made = len(records)
            if time.monotonic() - shown >= self.every_s or len(records) == 1:
                self._grow(FrontEnd(list(records), pass_.settings, ""), solving.so_far(), False)
                shown = time.monotonic()
        final = self.final() if self.final is not None else self.sequence
        if final is not self.sequence:  # the frames moved: drawn from where they are now at once
            self._grow(FrontEnd(list(records), pass_.settings, ""), solving.so_far(), False, final)
        frontend = pass_.saved(records, final)
        solution = solving.finish(confident(frontend, s.association.min_confidence))
        # As `solve` gives it: with self-calibration, plain SLAM's where the calibration is not beyond chance.
        solution = guarded(solution, lambda: solve(frontend, s.association, replace(s.backend, self_calibrate=False)))
        self._grow(frontend, solution, True, final, self._live(final, frontend, inputs))
        self.seconds["every frame"] = time.monotonic() - self._t0

    def _decoded(self) -> Iterator[Frame] | None:
        if self.frames is None:
            return None  # the pass's own frames, decoded ahead (each image handed out once decoded)
        return (decoded_once(f) for f in self.frames)

    def _live(self, sequence: Sequence, frontend: FrontEnd, inputs: list[FrameInputs]) -> LiveFrontEnd:
        live = LiveFrontEnd(sequence, self.settings, frontend, self.cache_dir)
        live.adopt(inputs)
        return live

    def _grow(self, frontend: FrontEnd, solution: Solution, exact: bool, sequence: Sequence | None = None,
              live: LiveFrontEnd | None = None) -> None:
        with self._lock:
            if self.state is None:
                self.state = AppState(sequence or self.sequence, self.settings, self.cache_dir, frontend=frontend,
                                      solution=solution)
                self.seconds["first frame"] = time.monotonic() - self._t0
                if not exact:
                    self.first.set()
                    return
            if live is not None:
                self.state.live = live
            if self._grown is not None:
                self._grown(frontend, solution, exact, sequence)
            else:
                self.state.grow(frontend, solution, exact, sequence)


def opened(path: str | Path, cache_dir: Path, progress: Progress = SILENT) -> tuple[AppState, Start | None]:
    """What the app opens at `path` (AppState.target): at once where its front-end is cached (or where its
    frames cannot be read beside the drawing: an archive's or a bag's one reader), else its first frame
    while a Start makes the rest."""
    sequence, settings = AppState.target(path)
    pass_ = frontend_pass(sequence, settings, cache_dir)
    if pass_.is_cached or not sequence.concurrent_reads:
        return AppState(sequence, settings, cache_dir, progress=progress), None
    start = Start(sequence, settings, cache_dir, pass_=pass_).start()
    return start.first_state(), start
