"""The viewer's GUI: declared once (`ViewerGui`), each widget with its callback beside it calling one of
the viewer's `Actions`, filled from the state (`show_*`, texts from `app.viewer.panels`) and made to
show a reopened session (`show_state`)."""

from __future__ import annotations

import time
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

import numpy as np

import app.viewer.drawing as drawing
import app.viewer.panels as panels
from app.state import AppState
from app.tuning import Tuning
from app.viewer.frame_view import FrameView
from app.viewer.scene import LAYERS
from app.viewer.views import VIEWS
from slam.sim.simulate import simulated_wheels_calibration

if TYPE_CHECKING:
    from collections.abc import Callable, Iterator

    import viser

    from app.inspection import LandmarkHistory
    from app.tuning import Change
    from app.viewer.workers import PlayRate

NAVIGATION = {"largest-error": "Largest step error (RPE)", "new-landmark": "Next new landmark",
              "unclustered": "Next detection without cluster", "association-change": "Next changed association",
              "wrong-association": "Next wrong association (truth)", "bookmark": "Next bookmark",
              "ab-difference": "Next A/B difference"}


class PreparationGui:
    """What the page shows while `slamscope app` prepares what it opens (the demo's simulation, the
    front-end, the first solve), so that it answers at once: a line and a bar per step, updated as it
    goes (at most ~10 times a second: every frame would flood the page). Removed when the viewer's
    own GUI is up (`done`)."""

    STEPS = {"simulating": "simulating the demo sequence (once; later starts reuse it)",
             "front-end": "running the front-end (detection, segmentation; cached)", "solving": "solving (iSAM2)"}

    def __init__(self, server: viser.ViserServer, what: str, frames: int | None = None) -> None:
        self.server, self.frames, self.last = server, frames, 0.0
        self.started: dict[str, float] = {}  # step -> when it began (time.monotonic)
        with server.gui.add_folder("Preparing") as self.folder:
            self.text = server.gui.add_markdown(panels.preparation_line(what, None, 0.0, frames))
            self.bar = server.gui.add_progress_bar(0.0, animated=True)
        self.what = what
        self.gone = False

    def show(self, step: str, share: float) -> None:
        now = time.monotonic()
        self.started.setdefault(step, now)
        if self.gone or (share < 1 and share > 0 and now - self.last < 0.1):
            return  # (gone: the viewer's page says how far a start that goes on is)
        self.last = now
        self.text.content = panels.preparation_line(self.what, self.STEPS.get(step, step), share, self.frames,
                                                    counted=step in ("simulating", "front-end"))
        self.bar.value = 100.0 * share

    def timings(self) -> str:
        """How long each step took, in the order they came ("simulating 98.1 s, front-end 11.2 s, ...")."""
        steps = sorted(self.started.items(), key=lambda kv: kv[1])
        ends = [t for _, t in steps[1:]] + [time.monotonic()]
        return ", ".join(f"{step} {end - t:.1f} s" for (step, t), end in zip(steps, ends, strict=True))

    def done(self) -> None:
        """Away with the preparation; clients that opened the page during it are put at the viewer's start
        view (viser moves only new clients to the initial camera)."""
        self.gone = True
        self.folder.remove()
        camera = self.server.initial_camera
        for client in self.server.get_clients().values():
            with client.atomic():
                client.camera.look_at, client.camera.position = camera.look_at, camera.position


class Actions(Protocol):
    """What the GUI's widgets do (the viewer implements it; the GUI never imports the viewer)."""

    def show(self, frame: int, force: bool = False) -> None: ...
    def step(self, delta: int) -> None: ...
    def set_playing(self, on: bool) -> None: ...
    def navigate(self, kind: str) -> int | None: ...
    def add_bookmark(self, note: str) -> None: ...
    def pin(self) -> None: ...
    def unpin(self) -> None: ...
    def compare_run(self, path: str | Path) -> bool: ...
    def retune(self, values: dict[str, float | bool]) -> None: ...
    def choose_model(self, name: str) -> None: ...
    def set_layer(self, layer: str, on: bool) -> None: ...
    def set_view(self, view: str) -> None: ...
    def select_landmark(self, landmark: int | None) -> bool: ...
    def set_meta(self, title: str, description: str) -> None: ...
    def save_session(self, path: Path) -> object: ...
    def open_session(self, path: Path) -> object: ...
    def export_rerun(self, path: Path) -> None: ...
    def export_map(self, path: Path) -> None: ...
    def cancel_export(self) -> None: ...


class ViewerGui:
    """The page's widgets, each declared with what it does (its callback beside it, as in viser's
    examples); `syncing` is set while the GUI is made to show a reopened session, so that those updates
    are not taken for the user's."""

    def __init__(self, server: viser.ViserServer, s: AppState, layers: dict[str, bool], session_file: Path | None,
                 act: Actions, title: str = "", description: str = "") -> None:
        self.gui = server.gui
        self.syncing = False
        self.cloud_error: dict | None = None  # the last map export's clouds against the ground truth's
        self._export_told = 0.0  # when the export's progress was last shown (at most ~10 times a second)
        self.meta = self.gui.add_markdown(panels.meta_text(title, description))
        self._frame_folder(s, act)
        self._views_folders(s)
        self._landmark_folder(act)
        self._navigate_folder(act)
        self._tuning_folder(s, act)
        self._ab_folder(s, act)
        self._model_folders(s, act)
        self._layers_folder(layers, act)
        self._files_folder(session_file, title, description, act)
        self._commands(act)

    def _unless_syncing(self, action: Callable[[], object]) -> Callable[[object], None]:
        def handler(_: object) -> None:
            if not self.syncing:
                action()

        return handler

    def _frame_folder(self, s: AppState, act: Actions) -> None:
        gui = self.gui
        self.warnings = gui.add_markdown(panels.warnings_text(s))
        with gui.add_folder("Frame"):
            self.frame_slider = gui.add_slider("frame", 0, max(1, s.frames - 1), 1, s.frame, hint="N / P step, space plays")
            self.frame_slider.on_update(lambda _: act.show(int(self.frame_slider.value)))
            self.step_buttons = gui.add_button_group("step", ("◀ prev", "next ▶"))
            self.step_buttons.on_click(lambda _: act.step(1 if self.step_buttons.value.startswith("next") else -1))
            self.play = gui.add_checkbox("play", False)
            self.play.on_update(lambda _: act.set_playing(bool(self.play.value)))
            self.speed = gui.add_slider("speed (fps)", 1, 60, 1, 15)
            self.rate = gui.add_markdown("")
            self.view_buttons = gui.add_button_group("view", VIEWS)
            self.view_buttons.on_click(lambda _: act.set_view(self.view_buttons.value))
            self.status = gui.add_markdown("")

    def _views_folders(self, s: AppState) -> None:
        gui = self.gui
        with gui.add_folder("Images"):
            self.rgb_image = gui.add_image(np.zeros((48, 64, 3), np.uint8), label="RGB + detections", format="jpeg")
            self.depth_image = gui.add_image(np.zeros((48, 64, 3), np.uint8), label="depth", format="jpeg")
        with gui.add_folder("ATE along the sequence"):
            self.ate_plot = gui.add_uplot(panels.plot_data(s), panels.plot_series(), title="position error (m)",
                                          scales=panels.plot_scales(s), aspect=2.0)
            self.ate_text = gui.add_markdown("")
        with gui.add_folder("This frame"):
            self.table = gui.add_markdown("")
        with gui.add_folder("Legend", expand_by_default=False):
            self.legend = gui.add_markdown(panels.legend(s))

    def _landmark_folder(self, act: Actions) -> None:
        gui = self.gui
        with gui.add_folder("Landmark", expand_by_default=False):
            self.landmark_number = gui.add_number("landmark", -1, min=-1, step=1,
                                                  hint="click a landmark in the room, or give its number (-1: none)")
            self.landmark_number.on_update(self._unless_syncing(
                lambda: act.select_landmark(None if self.landmark_number.value < 0 else int(self.landmark_number.value))))
            self.landmark_text = gui.add_markdown(panels.landmark_text(None))
            self.landmark_plot = gui.add_uplot(panels.landmark_plot_data(None), panels.landmark_plot_series(),
                                               title="its error and 2-sigma after each observation (m)",
                                               scales={"x": {"time": False}}, aspect=2.0)

    def _navigate_folder(self, act: Actions) -> None:
        gui = self.gui
        with gui.add_folder("Navigate"):
            self.nav_buttons = {k: gui.add_button(label) for k, label in NAVIGATION.items()}
            for kind, button in self.nav_buttons.items():
                button.on_click(lambda _, k=kind: act.navigate(k))
            self.note = gui.add_text("note", "")
            self.bookmark_button = gui.add_button("Bookmark this frame")
            self.bookmark_button.on_click(lambda _: act.add_bookmark(self.note.value))
            self.bookmark_list = gui.add_markdown("")
            self.nav_status = gui.add_markdown("")

    def _tuning_folder(self, s: AppState, act: Actions) -> None:
        with self.gui.add_folder("Live tuning"):
            self.sliders = self._tuning_sliders(s)
            for slider in self.sliders.values():
                slider.on_update(self._unless_syncing(lambda: act.retune(self.slider_values())))
            self.self_calibrate = self.gui.add_checkbox("self-calibrate wheels", s.tuning.self_calibrate,
                                                        hint="solve the odometry's distance and turn scales from the landmarks")
            self.self_calibrate.on_update(self._unless_syncing(lambda: act.retune(self.slider_values())))
            self.tuning_status = self.gui.add_markdown("")
            self._tuning_table = ""  # the last change's table (progress lines go under it)

    def _ab_folder(self, s: AppState, act: Actions) -> None:
        gui = self.gui
        with gui.add_folder("A/B: two solutions"):
            self.pin_buttons = gui.add_button_group("B", ("Pin this solution as B", "Unpin"))
            self.pin_buttons.on_click(lambda _: act.pin() if self.pin_buttons.value.startswith("Pin") else act.unpin())
            self.compare_path = gui.add_text("compare run", "", hint="a run folder of this sequence ('slamscope run --out')")
            self.compare_button = gui.add_button("Open run folder as B")
            self.compare_button.on_click(lambda _: act.compare_run(self.compare_path.value.strip()))
            self.ab_status = gui.add_markdown(panels.ab_summary(s))

    def _model_folders(self, s: AppState, act: Actions) -> None:
        from model.shipped import shipped_models

        gui = self.gui
        with gui.add_folder("Correction model"):
            options = ["none", *shipped_models()]
            self.model_dropdown = gui.add_dropdown("model", options, initial_value=s.model_name if s.model_name in options
                                                   else "none")
            self.model_dropdown.on_update(self._unless_syncing(lambda: act.choose_model(self.model_dropdown.value)))
            self.model_path = gui.add_text("or checkpoint", "" if s.model_name in options else s.model_name)
            self.model_path.on_update(self._unless_syncing(
                lambda: act.choose_model(self.model_path.value.strip() or self.model_dropdown.value)))
            self.model_status = gui.add_markdown("")
        with gui.add_folder("Corrected map", expand_by_default=False):
            self.map_text = gui.add_markdown("")

    def _layers_folder(self, layers: dict[str, bool], act: Actions) -> None:
        with self.gui.add_folder("Layers", expand_by_default=False):
            self.layer_boxes = {k: self.gui.add_checkbox(k.replace("_", " "), layers[k]) for k in LAYERS}
            for k, box in self.layer_boxes.items():
                box.on_update(self._unless_syncing(lambda k=k, box=box: act.set_layer(k, bool(box.value))))

    def _files_folder(self, session_file: Path | None, title: str, description: str, act: Actions) -> None:
        gui = self.gui
        with gui.add_folder("Session and exports", expand_by_default=False):
            self.title = gui.add_text("title", title)
            self.description = gui.add_text("description", description, multiline=True)
            for field in (self.title, self.description):
                field.on_update(self._unless_syncing(lambda: act.set_meta(self.title.value, self.description.value)))
            self.session_path = gui.add_text("session file", str(session_file or Path("sessions") / "my-session.json"))
            self.save_button = gui.add_button("Save session")
            self.save_button.on_click(lambda _: act.save_session(Path(self.session_path.value)))
            self.open_button = gui.add_button("Open session")
            self.open_button.on_click(lambda _: act.open_session(Path(self.session_path.value)))
            self.export_path = gui.add_text("rerun file", "slamscope.rrd")
            self.export_button = gui.add_button("Export rerun recording")
            self.export_button.on_click(lambda _: act.export_rerun(Path(self.export_path.value)))
            self.map_path = gui.add_text("map folder", "slamscope-map")
            self.map_button = gui.add_button("Export map")
            self.map_button.on_click(lambda _: act.export_map(Path(self.map_path.value)))
            self.export_bar = gui.add_progress_bar(0.0, visible=False)
            self.cancel_button = gui.add_button("Cancel export", visible=False)
            self.cancel_button.on_click(lambda _: act.cancel_export())
            self.file_status = gui.add_markdown("")

    def _commands(self, act: Actions) -> None:
        # N / P rather than the arrows: a focused slider already steps on the arrows, and both would fire.
        self.gui.add_command("Next frame", hotkey="N").on_trigger(lambda _: act.step(1))
        self.gui.add_command("Previous frame", hotkey="P").on_trigger(lambda _: act.step(-1))
        self.gui.add_command("Play / pause", hotkey="space").on_trigger(
            lambda _: setattr(self.play, "value", not self.play.value))
        self.gui.add_command("Bookmark this frame", hotkey="B").on_trigger(lambda _: act.add_bookmark(self.note.value))

    def _tuning_sliders(self, s: AppState) -> dict:
        t, gui = s.tuning, self.gui

        def slider(key: str, label: str, step: float, hint: str | None = None):
            # The slider's range widened to hold a run's own value (viser refuses one outside it).
            lo, hi = Tuning.RANGES[key]
            value = getattr(t, key)
            return gui.add_slider(label, min(lo, value), max(hi, value), step, value, hint=hint)

        # A Mahalanobis run gates by chi-square, not by metres: its slider is the gate.
        gate = (("gate", slider("gate", "Mahalanobis gate (chi², 2 dof)", 0.25)) if s.settings.association.mahalanobis
                else ("threshold", slider("threshold", "association threshold (m)", 0.05)))
        sliders = {
            gate[0]: gate[1],
            "odometry_noise": slider("odometry_noise", "odometry noise ×", 0.1),
            "measurement_noise": slider("measurement_noise", "measurement noise ×", 0.1),
            "min_confidence": slider("min_confidence", "detection confidence", 0.05),
            "cluster_tolerance": slider("cluster_tolerance", "cluster tolerance (m)", 0.01, "re-runs segmentation (seconds)"),
        }
        if s.sequence.world is not None and s.settings.detector_name in ("auto", "simulated"):
            sliders["miss_rate"] = slider("miss_rate", "sim. miss rate", 0.05, "re-runs the simulated detector (seconds)")
            sliders["box_jitter"] = slider("box_jitter", "sim. box jitter (px)", 0.5)
        return sliders

    def slider_values(self) -> dict[str, float | bool]:
        """The live values the sliders (and the self-calibration's checkbox) show."""
        return {**{k: float(h.value) for k, h in self.sliders.items()}, "self_calibrate": bool(self.self_calibrate.value)}

    @contextmanager
    def syncing_widgets(self) -> Iterator[None]:
        """Widgets set by the program, not the user: their callbacks do nothing meanwhile."""
        self.syncing = True
        try:
            yield
        finally:
            self.syncing = False

    def show_state(self, s: AppState, saved_layers: dict, layers: dict[str, bool]) -> None:
        """The widgets set to a reopened session's state and layers (`layers`, the viewer's, updated too)."""
        with self.syncing_widgets():
            self.frame_slider.max = max(1, s.frames - 1)
            for k, handle in self.sliders.items():
                handle.value = getattr(s.tuning, k)
            self.self_calibrate.value = s.tuning.self_calibrate
            options = list(self.model_dropdown.options)
            self.model_dropdown.value = s.model_name if s.model_name in options else "none"
            self.model_path.value = "" if s.model_name in options else s.model_name
            for k, on in saved_layers.items():
                if k in self.layer_boxes:
                    layers[k] = bool(on)
                    self.layer_boxes[k].value = bool(on)

    # -- filled from the state -----------------------------------------------------------------
    def show_images(self, v: FrameView) -> None:
        rgb, depth = v.images
        self.rgb_image.image = drawing.annotated_rgb(rgb, v.record, v.wrong, highlight={v.bookmarked} - {None})
        self.depth_image.image = drawing.coloured_depth(depth[::2, ::2])  # half size: a glance, and a quarter of the cost

    def show_frame(self, v: FrameView) -> None:
        """The frame's table, the plot's marker and the status line."""
        before, changed = v.before
        self.table.content = drawing.frame_table(v.record, v.pinned_record, v.differs, before, changed, v.decided,
                                                 v.highlight)
        self.ate_plot.data = panels.plot_data(v.state)
        scales = panels.plot_scales(v.state)
        if scales != self.ate_plot.scales:  # (viser sends a dict whether or not it changed)
            self.ate_plot.scales = scales
        self.status.content = panels.status_line(v)

    def show_ate(self, s: AppState) -> None:
        self.ate_text.content = panels.ate_summary(s, self.cloud_error)
        self.warnings.content = panels.warnings_text(s)
        self.ab_status.content = panels.ab_summary(s)  # B's line holds A's ATE too
        self.map_text.content = panels.corrected_map_table(s)
        self.legend.content = panels.legend(s)  # the map's labels

    def show_rate(self, rate: PlayRate) -> None:
        self.rate.content = panels.rate_line(rate)

    def show_meta(self, title: str, description: str) -> None:
        self.meta.content = panels.meta_text(title, description)
        with self.syncing_widgets():
            self.title.value, self.description.value = title, description

    def show_landmark(self, h: LandmarkHistory | None, unknown: int | None = None) -> None:
        self.landmark_text.content = panels.landmark_text(h, unknown)
        self.landmark_plot.data = panels.landmark_plot_data(h)
        with self.syncing_widgets():
            self.landmark_number.value = -1 if h is None else h.landmark.id

    def show_export(self, what: str | None, share: float = 0.0) -> None:
        """An export's progress (None: none running); shown at most ~10 times a second."""
        now = time.monotonic()
        if what is not None and 0 < share < 1 and now - self._export_told < 0.1:
            return
        self._export_told = now
        self.export_bar.visible = self.cancel_button.visible = what is not None
        if what is not None:
            self.export_bar.value = 100.0 * share
            self.file_status.content = f"_writing the {what}: {100 * share:.0f} %_"

    def show_tuning(self, change: Change, s: AppState) -> None:
        truth = simulated_wheels_calibration(s.sequence) if change.calibration else None  # the simulator's, beside it
        self._tuning_table = panels.tuning_table(change, truth)
        self.tuning_status.content = self._tuning_table
        self.show_ate(s)

    def show_progress(self, what: str, share: float) -> None:
        """How far a change is, under the table of the preview where one is shown."""
        line = panels.tuning_progress(what, share)
        self.tuning_status.content = f"{self._tuning_table}\n\n{line}" if self._tuning_table else line

    def tuning_started(self) -> None:
        self._tuning_table = ""
        self.tuning_status.content = "_re-solving…_"

    def show_bookmarks(self, s: AppState) -> None:
        self.bookmark_list.content = panels.bookmark_list(s.bookmarks)
