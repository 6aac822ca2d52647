"""`slamscope app`: the viser debugger. Every change goes through `AppState`, and then `show()` draws
the frame inside one `server.atomic()` block, so a browser never sees half a frame.

Its parts: the GUI, declared once with each widget's callback beside it (`app.viewer.gui`, texts from
`app.viewer.panels`), calling this viewer's actions; the scene, one draw function per layer, each
drawn only when what it shows changed and toggled through its nodes' `.visible` (`app.viewer.scene`);
the live re-solve, the player, the frame reader and the exports, each on a thread of its own
(`app.viewer.workers`); the view presets (`app.viewer.views`); the landmark looked at closely
(`app.inspection`). A client that goes away mid-update is simply not sent to.
"""

from __future__ import annotations

import re
import threading
import time
import traceback
from dataclasses import replace
from pathlib import Path

import numpy as np
import viser

from app.inspection import Selection, landmark_of
from app.navigator import next_frame
from app.state import AppState, Bookmark
from app.tuning import Change, Tuning
from app.viewer.exporting import PageExports
from app.viewer.frame_view import FrameView
from app.viewer.gui import NAVIGATION, ViewerGui
from app.viewer.panels import bookmark_line, correction_line
from app.viewer.reach import Reach
from app.viewer.scene import LAYERS, OFF_BY_DEFAULT, Scene
from app.viewer.serving import open_server, server_url, session_meta
from app.viewer.session_files import SessionFiles
from app.viewer.sweep_panel import SweepPanel
from app.viewer.views import follow, picked, top_down
from app.viewer.workers import FrameReader, LatestWorker, Player, Superseded
from slam.core.errors import InputError
from slam.core.progress import Progress
from slam.core.sequence import Sequence
from slam.core.types import FrontEnd, Solution


class Viewer(SessionFiles):
    def __init__(self, state: AppState, source: str | dict, host: str = "127.0.0.1", port: int = 8080,
                 session_file: Path | None = None, layers: dict | None = None,
                 server: viser.ViserServer | None = None, reach: Reach | None = None) -> None:
        self.state = state
        self.source = source  # what was opened (a path, or the demo's spec), saved in sessions
        self.session_file = session_file
        # Every path the page types goes through it (by default: the working folder and the session's).
        self.reach = reach or Reach.of(Path.cwd(), session_file.parent if session_file else None)
        self.lock = threading.RLock()
        self.layers = {k: k not in OFF_BY_DEFAULT for k in LAYERS} | (layers or {})
        self.server = server or open_server(host, port)
        self.redraws = 0  # frames drawn (tests and the benchmark read it)
        self.title, self.description = session_meta(session_file)
        self.view = "free"  # the view preset (app.viewer.views.VIEWS)
        self.selection = Selection()  # the landmark looked at closely
        self.bookmarked: tuple[int, int] | None = None  # (frame, detection) of the bookmark shown
        self.reader = FrameReader(state.sequence)
        self.scene = Scene(self.server, self.layers)
        # A value already in force is dropped, unless only its preview is (its exact solve was given up).
        self.tuner = LatestWorker("tuning", self.apply_tuning, self._tuning_failed,
                                  stale=lambda t: t == self.state.tuning and self.state.exact)
        self.player = Player(self._play_step, lambda: self.state.frame, lambda: float(self.gui.speed.value),
                             lambda rate: self.gui.show_rate(rate), self.reader.ahead)
        self.gui = ViewerGui(self.server, state, self.layers, session_file, self, self.title, self.description)
        self.sweep = SweepPanel(self.server.gui, lambda: self.state, list(self.gui.sliders), self.set_value)
        self.exports = PageExports(self.lock, lambda: self.state, self.gui, self.reach)
        with self.server.atomic():
            self.scene.draw_static(state)
        self.show(state.frame)
        self.server.scene.on_click()(self._clicked)
        self.server.on_client_connect(self._client_view)
        for worker in (self.tuner, self.player, self.exports.worker):
            worker.start()
        self._prepare_live()

    @property
    def url(self) -> str:
        return server_url(self.server)

    # -- drawing ------------------------------------------------------------------------------
    def show(self, frame: int, force: bool = False) -> None:
        with self.lock:
            s = self.state
            frame = s.clamp(frame)
            if frame == s.frame and not force and self.redraws:
                return
            s.frame = frame
            try:
                marked = self.bookmarked[1] if self.bookmarked and self.bookmarked[0] == frame else None
                view = FrameView(s, frame, self.reader.read, self.selection, marked)
                with self.server.atomic():
                    self.gui.show_images(view)
                    self.scene.draw_frame(view)
                    self.gui.show_frame(view)
                    if self.view == "follow":
                        self._look(follow(view.pose))
                    if int(self.gui.frame_slider.value) != frame:
                        self.gui.frame_slider.value = frame
            except Exception:  # a drawing bug must not take the server down
                traceback.print_exc()
            self.redraws += 1

    def set_layer(self, layer: str, on: bool) -> None:
        """Show or hide one layer: its nodes' `.visible` (drawn at the current frame first when shown)."""
        with self.lock, self.server.atomic():
            self.scene.set(layer, on, FrameView(self.state, self.state.frame))

    # -- actions (also called by tests and the benchmark) ---------------------------------------
    def step(self, delta: int) -> None:
        """Move `delta` frames from the current one (read under the lock: key presses arrive together)."""
        with self.lock:
            self.show(self.state.frame + delta)
            self.reader.ahead(self.state.frame + delta)  # the next step's images, read meanwhile

    def set_view(self, view: str) -> None:
        """A view preset for every page: "top-down", "follow" (the robot, frame after frame) or "free"."""
        with self.lock:
            self.view = view
            for client in self.server.get_clients().values():
                self._client_view(client)

    def select_landmark(self, landmark: int | None) -> bool:
        """Look at one landmark closely (None: none): its observations in the room, its panel. False (and
        nothing selected) where the solution has no such landmark."""
        with self.lock:
            known = landmark is not None and any(lm.id == landmark for lm in self.state.solution.landmarks)
            self.selection.id = landmark if known else None
            self.gui.show_landmark(self.selection.history(self.state), landmark if not known else None)
            self.show(self.state.frame, force=True)
        return known or landmark is None

    def set_meta(self, title: str, description: str) -> None:
        """The session's title and description, as edited in the page (kept on save)."""
        self.title, self.description = title, description
        self.gui.show_meta(title, description)

    def navigate(self, kind: str) -> int | None:
        s = self.state
        with self.lock:
            found = s.findings()
            target = next_frame(kind, s.solution.records, s.frame,
                                previous=s.previous.records if s.previous else None,
                                errors=found.step_errors, bookmarks=[b.frame for b in s.bookmarks],
                                pinned=s.pinned.solution.records if s.pinned else None, wrong=found.wrong_frames)
        if target is None:
            self.gui.nav_status.content = f"_{NAVIGATION[kind]}: none in this run._"
            return None
        self.gui.nav_status.content = f"{NAVIGATION[kind]}: frame {target}"
        mark = next((b for b in s.bookmarks if b.frame == target), None) if kind == "bookmark" else None
        if mark is not None:
            self.show_bookmark(mark)
        else:
            self.show(target)
        return target

    def show_bookmark(self, mark: Bookmark) -> None:
        """A bookmark's frame with its note, and the detection it is about highlighted and its landmark selected."""
        with self.lock:
            record = self.state.solution.records[self.state.clamp(mark.frame)]
            self.bookmarked = (mark.frame, mark.detection) if mark.detection is not None else None
            landmark = landmark_of(record, mark.detection) if mark.detection is not None else None
            self.gui.nav_status.content = bookmark_line(mark, record)
            if landmark is not None:
                self.selection.id = landmark
                self.gui.show_landmark(self.selection.history(self.state))
            self.show(mark.frame, force=True)

    def add_bookmark(self, note: str) -> None:
        """Bookmark this frame; its detection is the one the note names ("detection 3"), else the selected
        landmark's in this frame, if any."""
        with self.lock:
            s = self.state
            record = s.solution.records[s.frame]
            named = re.search(r"detection\s*#?(\d+)", note)
            detection = int(named.group(1)) if named and int(named.group(1)) < len(record.detections) else None
            if detection is None and self.selection.id is not None:
                detection = next((o.detection for o in record.observations
                                  if landmark_of(record, o.detection) == self.selection.id), None)
            s.bookmarks = [b for b in s.bookmarks if b.frame != s.frame]
            s.bookmarks.append(Bookmark(s.frame, note, detection))
            s.bookmarks.sort(key=lambda b: b.frame)
            self.gui.show_bookmarks(s)

    def pin(self) -> None:
        """Keep the current solution as B, drawn as a ghost beside A, in the ATE plot and the frame table."""
        with self.lock:
            self.state.pin()
            self._show_ab()

    def unpin(self) -> None:
        with self.lock:
            self.state.unpin()
            self._show_ab()

    def compare_run(self, path: str | Path) -> bool:
        """A finished run folder of this sequence as B (refused, with the pin unchanged, on a bad one)."""
        if not str(path).strip():
            self.gui.ab_status.content = "**not compared:** give a run folder's path"
            return False
        try:
            with self.lock:
                self.state.compare_run(self.reach.path(path, "run folder"))
                self._show_ab()
        except InputError as e:
            self.gui.ab_status.content = f"**not compared:** {e}"
            return False
        return True

    def set_playing(self, on: bool) -> None:
        self.player.playing = on

    def retune(self, values: dict[str, float | bool]) -> None:
        """Re-solve with these live values (the sliders'), the others as they are."""
        self.request_tuning(replace(self.state.tuning, **values))

    def set_value(self, key: str, value: float) -> None:
        """One live value set (the sweep's pick): its slider moved, and the page re-solved."""
        slider = self.gui.sliders.get(key)
        if slider is not None:
            with self.gui.syncing_widgets():
                slider.max, slider.min = max(slider.max, value), min(slider.min, value)
                slider.value = value
        self.request_tuning(replace(self.state.tuning, **{key: value}))

    def request_tuning(self, tuning: Tuning) -> None:
        """Re-solve with `tuning` on the worker (which takes the latest one asked for)."""
        self.gui.tuning_started()
        self.tuner.submit(tuning)

    def apply_tuning(self, tuning: Tuning) -> None:
        """Re-solve and redraw: the preview first where the exact solution takes a while, then the exact
        one (the worker calls this; tests and the benchmark may too). Stepping goes on meanwhile: the
        lock is held only while the state changes and draws. A newer value waiting gives this one up."""
        heard = [None]

        def progress(what: str, share: float) -> None:
            if self.tuner.superseded():
                raise Superseded
            if (what, int(20 * share)) != heard[0]:  # every 5 %: the page is not flooded
                heard[0] = (what, int(20 * share))
                self.gui.show_progress(what, share)

        def shown(change: Change) -> None:
            with self.lock:
                self.scene.clear_labels()  # the re-solved map has other landmarks, at other places
                self.gui.show_tuning(change, self.state)
                self.sweep.show(self.state)
                self.show(self.state.frame, force=True)

        if not self.state.complete:  # a start still going: the change waits for every frame
            self.gui.tuning_status.content = "_the change applies once every frame is in…_"
            while not self.state.complete:
                time.sleep(0.1)
                if self.tuner.superseded():
                    raise Superseded
        self.state.retune(tuning, Progress(progress), shown, self.lock)
        self._update_correction()

    def grow(self, frontend: FrontEnd, solution: Solution, exact: bool = False, sequence: Sequence | None = None) -> None:
        """More frames of a start that goes on (app.starting; AppState.grow): the frame slider reaches them,
        the texts and the frame shown are redrawn; the last growth (`exact`) settles the solution."""
        with self.lock:
            self.state.grow(frontend, solution, exact, sequence)
            if sequence is not None and sequence is not self.reader.sequence:  # the frames moved into place
                self.reader.close()
                self.reader = FrameReader(sequence)
                self.player.ahead = self.reader.ahead
            self.gui.frame_slider.max = max(1, self.state.frames - 1)
            self.gui.show_ate(self.state)
            self.show(self.state.frame, force=True)
        if exact:
            self._update_correction()

    def choose_model(self, name: str) -> None:
        from model.shipped import shipped_models

        try:
            if name not in ("none", *shipped_models()):  # a checkpoint's path: only under the page's folders
                name = str(self.reach.path(name, "checkpoint"))
            with self.lock:
                self.state.set_model(name)
            self._update_correction()
        except InputError as e:
            self.state.set_model("none")
            self.gui.model_status.content = f"**{e}**"

    def export_rerun(self, path: Path) -> None:
        self.exports.rerun(path)

    def export_map(self, path: Path) -> None:
        self.exports.map(path)

    def cancel_export(self) -> None:
        self.exports.cancel.set()

    def close(self) -> None:
        self.tuner.stop()
        self.player.stop()
        self.exports.stop()
        self.reader.close()
        self.server.stop()

    # -- what the actions share -----------------------------------------------------------------
    def _update_correction(self) -> None:
        s = self.state
        try:
            with self.lock:
                t0 = time.perf_counter()
                fixed = s.correct()
                took = time.perf_counter() - t0
                self.gui.model_status.content = correction_line(s, fixed, took)
                # Under the lock: the summary's corrected map is re-estimated from this solution's records.
                self.gui.show_ate(s)
        except InputError as e:
            s.set_model("none")
            self.gui.model_status.content = f"**{e}**"
            return
        self.show(s.frame, force=True)

    def _show_ab(self) -> None:
        """B's summary, the ATE text and the frame (ghost, plot, table) after a pin changed (under the lock)."""
        self.gui.show_ate(self.state)
        self.show(self.state.frame, force=True)

    def _tuning_failed(self, e: Exception) -> None:
        self.gui.tuning_status.content = f"**re-solve failed:** {type(e).__name__}: {e}"

    def _play_step(self, frame: int) -> bool:
        """The player's step: frame `frame`, or the last one and False (play unticked) past it."""
        last = self.state.frames - 1
        self.show(min(frame, last))
        if frame >= last:
            self.gui.play.value = False
            return False
        return True

    def _look(self, pose, clients=None) -> None:
        for client in (clients or self.server.get_clients().values()):
            with client.atomic():
                client.camera.position, client.camera.look_at = pose.position, pose.look_at

    def _client_view(self, client: viser.ClientHandle) -> None:
        """Put a page at the view preset (a new page too: viser starts it at the initial camera)."""
        if self.view == "top-down":
            self._look(top_down(self.scene.centre, self.scene.size), [client])
        elif self.view == "follow":
            self._look(follow(FrameView(self.state, self.state.frame).pose), [client])

    def _clicked(self, event: viser.SceneClickEvent) -> None:
        """A click in the room selects the landmark its ray passes nearest (made by this frame)."""
        if event.ray_origin is None or event.ray_direction is None:
            return
        with self.lock:
            made, xy = FrameView(self.state, self.state.frame).landmarks
            landmark = picked(np.array(event.ray_origin), np.array(event.ray_direction), [lm.id for lm in made], xy)
        if landmark is not None:
            self.select_landmark(landmark)

    def _prepare_live(self) -> None:
        """The pass that front-end changes re-run from (seconds), made now on a thread of its own, so
        that the first change of cluster tolerance, miss rate or jitter takes as long as the next. Only
        where frames may be read beside the drawing (a TUM folder: a file each); an archive's or a bag's
        one reader makes it on the first change, under the lock, as the drawing's reads are."""
        if self.state.sequence.concurrent_reads and self.state.complete and self.state.live is None:
            threading.Thread(target=self.state.live_frontend().prepare, daemon=True, name="live-front-end").start()


def serve(state: AppState, source: str | dict, host: str, port: int, session_file: Path | None = None,
          layers: dict | None = None, server: viser.ViserServer | None = None, reach: Reach | None = None) -> Viewer:
    viewer = Viewer(state, source, host, port, session_file, layers, server, reach)
    viewer.gui.show_ate(state)
    viewer.gui.show_bookmarks(state)
    viewer._update_correction()
    return viewer
