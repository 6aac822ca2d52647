"""The page's exports (a rerun recording, a map), from the app's current run in memory, on a thread of
their own: the page shows each one's progress, "Cancel export" stops it, and a cancelled or failed
export writes nothing (the exporters build their output beside it and move it into place at the end)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from app.exports.map import export_map
from app.exports.rerun import export_rerun
from app.viewer.workers import Cancelled, LatestWorker
from slam.core.errors import InputError
from slam.core.progress import SILENT, Progress
from slam.io.runfolder import Run

if TYPE_CHECKING:
    from app.state import AppState
    from app.viewer.gui import ViewerGui
    from app.viewer.reach import Reach


def run_of_state(state: AppState) -> Run:
    """The app's current run (as re-solved, with its correction) as the exporters take it, from memory."""
    return Run.of_solution(state.solution, {}, {"alignment": state.alignment}, state.correct())


def export_state_rerun(state: AppState, out: Path, every: int = 1, progress: Progress = SILENT) -> dict:
    """The app's current run as a rerun recording, through the same exporter as `slamscope export-rerun`."""
    return export_rerun(run_of_state(state), state.sequence, out, every, progress)


class PageExports:
    """The page's exports, one at a time on the export thread (a second asked for while one runs waits
    for it). `lock` is the viewer's: the run is taken under it, and an export of a sequence that may not
    be read beside the drawing (one reader: an archive, a bag) holds it while it reads."""

    def __init__(self, lock: threading.RLock, state: Callable[[], AppState], gui: ViewerGui, reach: Reach) -> None:
        self.lock, self.state, self.gui, self.reach = lock, state, gui, reach
        self.cancel = threading.Event()  # asks the running export to stop
        self.worker: LatestWorker[Callable[[], None]] = LatestWorker("export", lambda job: job(), self._failed)

    def _reached(self, path: Path, what: str) -> Path | None:
        """`path` if it lies under the page's folders (app.viewer.reach), else None, said in the page."""
        try:
            return self.reach.path(path, what)
        except InputError as e:
            self.gui.file_status.content = f"**not written:** {e}"
            return None

    def rerun(self, path: Path) -> None:
        if (path := self._reached(path, "rerun file")) is None:
            return
        with self.lock:
            state = self.state()
            run = run_of_state(state)
        self._start(f"rerun recording {path}", state, lambda progress: export_rerun(run, state.sequence, path, 1, progress),
                    lambda info: f"wrote {path} ({info['frames_logged']} frames, {info['bytes'] / 1e6:.1f} MB)")

    def map(self, path: Path) -> None:
        """The map along the corrected trajectory where there is a model, else the estimate, as `export-map`
        writes it; the clouds' distances to the ground truth's go to the corrected map's panel."""
        if (path := self._reached(path, "map folder")) is None:
            return
        with self.lock:
            state = self.state()
            run = run_of_state(state)
            trajectory = "corrected" if state.corrected is not None else "estimate"

        def said(result) -> str:
            self.gui.cloud_error = result.summary.get("cloud_error")
            self.gui.show_ate(self.state())
            return (f"wrote {path}: {len(result.landmarks)} landmarks along the {trajectory} trajectory, a cloud of "
                    f"{result.cloud_points} points")

        self._start(f"map {path}", state, lambda progress: export_map(run, state.sequence, trajectory, path,
                                                                        progress=progress), said)

    def stop(self) -> None:
        self.cancel.set()
        self.worker.stop()

    def _start(self, what: str, state: AppState, job: Callable[[Progress], object], said: Callable[[object], str]) -> None:
        beside = state.sequence.concurrent_reads

        def listen(step: str, share: float) -> None:
            if self.cancel.is_set():
                raise Cancelled(what)
            self.gui.show_export(what, share)

        def work() -> None:
            self.cancel.clear()
            self.gui.show_export(what, 0.0)
            said_line = f"**export failed:** {what}"
            try:
                if beside:
                    result = job(Progress(listen))
                else:
                    with self.lock:
                        result = job(Progress(listen))
            except Cancelled:
                said_line = f"cancelled: {what} (nothing written)"
            except (InputError, OSError) as e:
                said_line = f"**not written:** {e}"
            else:
                said_line = said(result)
            finally:
                # The bar goes before the line comes: whoever reads the line finds the export over.
                self.gui.show_export(None)
                self.gui.file_status.content = said_line

        self.worker.submit(work)

    def _failed(self, e: Exception) -> None:
        self.gui.show_export(None)
        self.gui.file_status.content = f"**export failed:** {type(e).__name__}: {e}"
