"""`slamscope app`: the viser debugger. The GUI is declared once in `_build_gui`; every change goes
through `AppState` and then `show()` redraws the frame inside one `server.atomic()` block, so a
browser never sees half a frame.

Live tuning runs on a worker thread that always takes the latest slider values (dragging a slider
queues one re-solve, not fifty), and a client that goes away mid-update is simply not sent to.
"""

from __future__ import annotations

import threading
import time
import traceback
from dataclasses import replace
from pathlib import Path

import numpy as np
import viser
import viser.uplot as uplot

from app import drawing
from app.navigator import next_frame
from app.session import Session, session_of, write_session
from app.state import AppState, Bookmark, Tuning
from slam.errors import InputError
from slam.geometry import matrix_to_quat
from slam.mapping import label_colour

COLOURS = {"odometry": (200, 60, 60), "estimate": (30, 110, 230), "corrected": (20, 170, 60), "ground_truth": (20, 20, 20)}
LAYERS = ("odometry", "estimate", "corrected", "corrections", "ground_truth", "point_cloud", "clusters", "landmarks", "ellipses",
          "rays", "true_objects", "camera")
NAVIGATION = {"largest-error": "Largest error", "new-landmark": "Next new landmark",
              "unclustered": "Next detection without cluster", "association-change": "Next changed association",
              "bookmark": "Next bookmark"}


class Viewer:
    def __init__(self, state: AppState, source: str | dict, host: str = "127.0.0.1", port: int = 8080,
                 session_file: Path | None = None, layers: dict | None = None) -> None:
        self.state = state
        self.source = source  # what was opened (a path, or the demo's spec), saved in sessions
        self.session_file = session_file
        self.lock = threading.RLock()
        self.layers = {k: True for k in LAYERS} | {"point_cloud": True, "ellipses": True} | (layers or {})
        self.server = viser.ViserServer(host=host, port=port, label="slamscope", verbose=False)
        self.server.scene.set_up_direction("+z")
        self._pending: Tuning | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._playing = False
        self.redraws = 0  # frames drawn (tests and the benchmark read it)
        self._labels_drawn: set[int] = set()
        self._syncing = False  # set while the GUI is made to show a reopened session
        self._build_gui()
        self._draw_static()
        self.show(state.frame)
        threading.Thread(target=self._tuning_worker, daemon=True, name="tuning").start()
        threading.Thread(target=self._player, daemon=True, name="player").start()
        self._prepare_live()

    @property
    def url(self) -> str:
        host = self.server.get_host()
        return f"http://{'127.0.0.1' if host in ('0.0.0.0', '') else host}:{self.server.get_port()}"

    # -- GUI ----------------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui, s = self.server.gui, self.state
        n = s.frames
        with gui.add_folder("Frame"):
            self.frame_slider = gui.add_slider("frame", 0, max(1, n - 1), 1, s.frame, hint="N / P step, space plays")
            self.step_buttons = gui.add_button_group("step", ("◀ prev", "next ▶"))
            self.play = gui.add_checkbox("play", False)
            self.speed = gui.add_slider("speed (fps)", 1, 60, 1, 15)
            self.status = gui.add_markdown("")
        with gui.add_folder("Images"):
            self.rgb_image = gui.add_image(np.zeros((48, 64, 3), np.uint8), label="RGB + detections", format="jpeg")
            self.depth_image = gui.add_image(np.zeros((48, 64, 3), np.uint8), label="depth", format="jpeg")
        with gui.add_folder("ATE along the sequence"):
            self.ate_plot = gui.add_uplot(self._plot_data(), self._plot_series(), title="position error (m)",
                                          scales=self._plot_scales(), aspect=2.0)
            self.ate_text = gui.add_markdown("")
        with gui.add_folder("This frame"):
            self.table = gui.add_markdown("")
        with gui.add_folder("Navigate"):
            self.nav_buttons = {k: gui.add_button(label) for k, label in NAVIGATION.items()}
            self.note = gui.add_text("note", "")
            self.bookmark_button = gui.add_button("Bookmark this frame")
            self.bookmark_list = gui.add_markdown("")
            self.nav_status = gui.add_markdown("")
        with gui.add_folder("Live tuning"):
            t = s.tuning

            def slider(key: str, label: str, step: float, hint: str | None = None):
                # The slider's range widened to hold a run's own value (viser refuses one outside it).
                lo, hi = Tuning.RANGES[key]
                value = getattr(t, key)
                return gui.add_slider(label, min(lo, value), max(hi, value), step, value, hint=hint)

            mahalanobis = s.settings.association.mahalanobis
            # A Mahalanobis run gates by chi-square, not by metres: its slider is the gate.
            gate = ("gate", slider("gate", "Mahalanobis gate (chi², 2 dof)", 0.25)) if mahalanobis else (
                "threshold", slider("threshold", "association threshold (m)", 0.05))
            self.sliders = {
                gate[0]: gate[1],
                "odometry_noise": slider("odometry_noise", "odometry noise ×", 0.1),
                "measurement_noise": slider("measurement_noise", "measurement noise ×", 0.1),
                "min_confidence": slider("min_confidence", "detection confidence", 0.05),
                "cluster_tolerance": slider("cluster_tolerance", "cluster tolerance (m)", 0.01,
                                            "re-runs segmentation (seconds)"),
            }
            if s.sequence.world is not None and s.settings.detector_name in ("auto", "simulated"):
                self.sliders["miss_rate"] = slider("miss_rate", "sim. miss rate", 0.05, "re-runs the simulated detector "
                                                   "(seconds)")
                self.sliders["box_jitter"] = slider("box_jitter", "sim. box jitter (px)", 0.5)
            self.tuning_status = gui.add_markdown("")
        with gui.add_folder("Correction model"):
            from model.shipped import shipped_models

            options = ["none", *shipped_models()]
            initial = s.model_name if s.model_name in options else "none"
            self.model_dropdown = gui.add_dropdown("model", options, initial_value=initial)
            self.model_path = gui.add_text("or checkpoint", "" if s.model_name in options else s.model_name)
            self.model_status = gui.add_markdown("")
        with gui.add_folder("Layers", expand_by_default=False):
            self.layer_boxes = {k: gui.add_checkbox(k.replace("_", " "), self.layers[k]) for k in LAYERS}
        with gui.add_folder("Session and exports", expand_by_default=False):
            default = self.session_file or Path("sessions") / "my-session.json"
            self.session_path = gui.add_text("session file", str(default))
            self.save_button = gui.add_button("Save session")
            self.open_button = gui.add_button("Open session")
            self.export_path = gui.add_text("rerun file", "slamscope.rrd")
            self.export_button = gui.add_button("Export rerun recording")
            self.file_status = gui.add_markdown("")
        self._wire()

    def _wire(self) -> None:
        self.frame_slider.on_update(lambda _: self.show(int(self.frame_slider.value)))

        def step(_: object) -> None:
            self.step(1 if self.step_buttons.value.startswith("next") else -1)

        self.step_buttons.on_click(step)
        self.play.on_update(lambda _: setattr(self, "_playing", bool(self.play.value)))
        for kind, button in self.nav_buttons.items():
            button.on_click(lambda _, k=kind: self.navigate(k))
        self.bookmark_button.on_click(lambda _: self.add_bookmark(self.note.value))
        for slider in self.sliders.values():
            slider.on_update(lambda _: None if self._syncing else self.request_tuning(self._slider_tuning()))
        self.model_dropdown.on_update(lambda _: None if self._syncing else self.choose_model(self.model_dropdown.value))
        self.model_path.on_update(
            lambda _: None if self._syncing else self.choose_model(self.model_path.value.strip() or self.model_dropdown.value))
        for k, box in self.layer_boxes.items():
            box.on_update(lambda _, k=k: None if self._syncing else self.set_layer(k, bool(self.layer_boxes[k].value)))
        self.save_button.on_click(lambda _: self.save_session(Path(self.session_path.value)))
        self.open_button.on_click(lambda _: self.open_session(Path(self.session_path.value)))
        self.export_button.on_click(lambda _: self.export_rerun(Path(self.export_path.value)))
        gui = self.server.gui
        # N / P rather than the arrows: a focused slider already steps on the arrows, and both would fire.
        gui.add_command("Next frame", hotkey="N").on_trigger(lambda _: self.step(1))
        gui.add_command("Previous frame", hotkey="P").on_trigger(lambda _: self.step(-1))
        gui.add_command("Play / pause", hotkey="space").on_trigger(lambda _: setattr(self.play, "value", not self.play.value))
        gui.add_command("Bookmark this frame", hotkey="B").on_trigger(lambda _: self.add_bookmark(self.note.value))

    def _slider_tuning(self) -> Tuning:
        return replace(self.state.tuning, **{k: float(h.value) for k, h in self.sliders.items()})

    # -- actions (also called by tests and the benchmark) ---------------------------------------
    def step(self, delta: int) -> None:
        """Move `delta` frames from the current one (read under the lock: key presses arrive together)."""
        with self.lock:
            self.show(self.state.frame + delta)

    def navigate(self, kind: str) -> int | None:
        s = self.state
        with self.lock:
            target = next_frame(kind, s.solution.records, s.frame,
                                previous=s.previous.records if s.previous else None,
                                errors=s.errors(s.solution.trajectory), bookmarks=[b.frame for b in s.bookmarks])
        if target is None:
            self.nav_status.content = f"_{NAVIGATION[kind]}: none in this run._"
            return None
        self.nav_status.content = f"{NAVIGATION[kind]}: frame {target}"
        self.show(target)
        return target

    def add_bookmark(self, note: str) -> None:
        with self.lock:
            self.state.bookmarks = [b for b in self.state.bookmarks if b.frame != self.state.frame]
            self.state.bookmarks.append(Bookmark(self.state.frame, note))
            self.state.bookmarks.sort(key=lambda b: b.frame)
            self._draw_bookmarks()

    def request_tuning(self, tuning: Tuning) -> None:
        self._pending = tuning
        self.tuning_status.content = "_re-solving…_"
        self._wake.set()

    def apply_tuning(self, tuning: Tuning) -> None:
        """Re-solve now and redraw (the worker calls this; tests and the benchmark may too)."""
        with self.lock:
            change = self.state.retune(tuning, self._tuning_progress)
            self._clear_labels()  # the re-solved map has other landmarks, at other places
            self._draw_tuning(change)
            self.show(self.state.frame, force=True)
        self._update_correction()

    def _tuning_progress(self, what: str, share: float) -> None:
        # After the front-end's last step comes the back-end's solve.
        done = what == "re-segmenting" and share >= 1
        self.tuning_status.content = "_re-solving…_" if done else f"_{what}: {100 * share:.0f} %_"

    def _prepare_live(self) -> None:
        """The pass that front-end changes re-run from (seconds), made now on a thread of its own, so
        that the first change of cluster tolerance, miss rate or jitter takes as long as the next. Only
        where frames may be read beside the drawing (a TUM folder: a file each); an archive's or a bag's
        one reader makes it on the first change, under the lock, as the drawing's reads are."""
        if getattr(self.state.sequence, "concurrent_reads", False):
            threading.Thread(target=self.state.live_frontend().prepare, daemon=True, name="live-front-end").start()

    def choose_model(self, name: str) -> None:
        try:
            with self.lock:
                self.state.set_model(name)
            self._update_correction()
        except InputError as e:
            self.state.set_model("none")
            self.model_status.content = f"**{e}**"

    def set_layer(self, layer: str, on: bool) -> None:
        self.layers[layer] = on
        self.show(self.state.frame, force=True)

    def save_session(self, path: Path) -> Session | None:
        try:
            with self.lock:
                session = session_of(self.state, self.source, self.layers)
                write_session(session, path)
        except (InputError, OSError) as e:
            self.file_status.content = f"**not saved:** {e}"
            return None
        self.file_status.content = f"saved {path}"
        return session

    def open_session(self, path: Path) -> Session | None:
        """Reopen a saved session in this server: its sequence, parameters, model, bookmarks and frame."""
        from app.session import open_session

        self.file_status.content = f"_opening {path}…_"
        try:
            state, session = open_session(path, cache_dir=self.state.cache_dir)
        except (InputError, OSError) as e:
            self.file_status.content = f"**not opened:** {e}"
            return None
        with self.lock:
            self.state, self.source, self.session_file = state, session.sequence, path
            self._syncing = True
            try:
                self.frame_slider.max = max(1, state.frames - 1)
                for k, handle in self.sliders.items():
                    handle.value = getattr(state.tuning, k)
                options = list(self.model_dropdown.options)
                self.model_dropdown.value = state.model_name if state.model_name in options else "none"
                self.model_path.value = "" if state.model_name in options else state.model_name
                for k, on in session.layers.items():
                    if k in self.layer_boxes:
                        self.layers[k] = bool(on)
                        self.layer_boxes[k].value = bool(on)
            finally:
                self._syncing = False
            self._clear_labels()
            self._draw_static()
            self._draw_bookmarks()
            self._draw_ate_text()
            self.tuning_status.content = ""
            self.show(state.frame, force=True)
        self._update_correction()
        self._prepare_live()
        self.file_status.content = f"opened {path}"
        return session

    def export_rerun(self, path: Path) -> dict | None:
        try:
            with self.lock:
                info = export_state_rerun(self.state, path)
            self.file_status.content = f"wrote {path} ({info['frames_logged']} frames, {info['bytes'] / 1e6:.1f} MB)"
            return info
        except (InputError, OSError) as e:
            self.file_status.content = f"**not written:** {e}"
            return None

    # -- workers ------------------------------------------------------------------------------
    def _tuning_worker(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(0.5)
            self._wake.clear()
            tuning, self._pending = self._pending, None
            if tuning is None or tuning == self.state.tuning:
                continue
            try:
                self.apply_tuning(tuning)
            except Exception as e:  # keep serving; say what failed
                self.tuning_status.content = f"**re-solve failed:** {type(e).__name__}: {e}"
                traceback.print_exc()

    def _player(self) -> None:
        while not self._stop.is_set():
            if self._playing:
                t0 = time.perf_counter()
                nxt = self.state.frame + 1
                if nxt >= self.state.frames:
                    self.play.value = False
                    self._playing = False
                else:
                    self.show(nxt)
                time.sleep(max(0.0, 1.0 / float(self.speed.value) - (time.perf_counter() - t0)))
            else:
                time.sleep(0.05)

    def close(self) -> None:
        self._stop.set()
        self._wake.set()
        self.server.stop()

    # -- drawing ------------------------------------------------------------------------------
    def show(self, frame: int, force: bool = False) -> None:
        with self.lock:
            s = self.state
            frame = s.clamp(frame)
            if frame == s.frame and not force and self.redraws:
                return
            s.frame = frame
            try:
                with self.server.atomic():
                    self._draw_frame(frame)
                if int(self.frame_slider.value) != frame:
                    self.frame_slider.value = frame
            except Exception:  # a drawing bug must not take the server down
                traceback.print_exc()
            self.redraws += 1

    def _poses(self) -> dict[str, np.ndarray | None]:
        s = self.state
        return {"odometry": s.aligned(s.solution.odometry) if s.alignment == "none" else None,
                "estimate": s.aligned(s.solution.trajectory),
                "corrected": None if s.corrected is None else s.aligned(s.corrected),
                "ground_truth": s.ground_truth}

    def _draw_static(self) -> None:
        scene = self.server.scene
        world = self.state.sequence.world
        if world and len(world.get("bounds", ())) == 4:  # worlds store [x0, y0, x1, y1]
            x0, y0, x1, y1 = world["bounds"]
        else:  # the area the robot drove, with a margin
            path = self.state.aligned(self.state.solution.trajectory)[:, :2]
            (x0, y0), (x1, y1) = path.min(axis=0) - 2.0, path.max(axis=0) + 2.0
        centre, size = ((x0 + x1) / 2, (y0 + y1) / 2), max(x1 - x0, y1 - y0)
        scene.add_grid("/grid", width=x1 - x0, height=y1 - y0, position=(*centre, 0.0), cell_size=0.5, section_size=1.0)
        # Start looking down on the whole area from the south, slightly tilted.
        self.server.initial_camera.look_at = (*centre, 0.0)
        self.server.initial_camera.position = (centre[0], centre[1] - 0.6 * size, 0.9 * size)
        self._draw_true_objects()

    def _draw_true_objects(self) -> None:
        world = self.state.sequence.world
        if not world:
            return
        objs = world["objects"]
        # On the floor, like the (planar) landmarks, so a landmark sits on its object seen from above.
        pts = np.array([[o["x"], o["y"], 0.02] for o in objs], np.float32)
        self.server.scene.add_point_cloud("/truth/objects", pts, (120, 120, 120), point_size=0.07, point_shape="diamond",
                                          visible=self.layers["true_objects"])

    def _draw_frame(self, i: int) -> None:
        s, scene = self.state, self.server.scene
        record = s.solution.records[i]
        poses = self._poses()
        pose = poses["estimate"][i]
        frame = s.sequence.frame(i)
        rgb, depth = frame.rgb(), frame.depth()
        self.rgb_image.image = drawing.annotated_rgb(rgb, record)
        self.depth_image.image = drawing.coloured_depth(depth)
        for name, p in poses.items():
            if p is None or not self.layers[name]:
                scene.add_line_segments(f"/trajectory/{name}", np.zeros((0, 2, 3)), COLOURS[name], visible=False)
                continue
            segs = drawing.polyline_segments(p[: i + 1, :2], z=0.01)
            scene.add_line_segments(f"/trajectory/{name}", segs, COLOURS[name], thickness=3.0, thickness_units="screen")
        if self.layers["point_cloud"]:
            pts, cols = drawing.frame_cloud(depth, rgb, s.sequence.camera, pose, stride=6)
            scene.add_point_cloud("/frame/cloud", pts, cols, point_size=0.02)
        else:
            scene.add_point_cloud("/frame/cloud", np.zeros((0, 3), np.float32), (0, 0, 0), visible=False)
        cpts, ccols, cents = drawing.cluster_points(record, pose)
        scene.add_point_cloud("/frame/clusters", cpts, ccols, point_size=0.035, visible=self.layers["clusters"])
        scene.add_point_cloud("/frame/centroids", cents.astype(np.float32), (255, 0, 255), point_size=0.09,
                              point_shape="circle", visible=self.layers["clusters"])
        cam = drawing.camera_in_world(pose)
        q = matrix_to_quat(cam[None, :3, :3])[0]
        c = s.sequence.camera
        scene.add_camera_frustum("/frame/camera", fov=2 * np.arctan2(c.height / 2, c.fy), aspect=c.width / c.height,
                                 scale=0.35, color=(240, 120, 0), wxyz=(q[3], q[0], q[1], q[2]), position=cam[:3, 3],
                                 visible=self.layers["camera"])
        self._draw_landmarks(i)
        landmark_xy = {lm.id: lm.position for lm in s.solution.landmarks}
        segs, cols = drawing.observation_rays(record, pose, {k: self._to_view(v) for k, v in landmark_xy.items()})
        scene.add_line_segments("/frame/rays", segs, cols, thickness=2.0, thickness_units="screen",
                                visible=self.layers["rays"] and len(segs) > 0)
        corrected = poses["corrected"]
        if corrected is not None and self.layers["corrections"]:
            # The LSTM's correction at every 5th pose so far: a segment from the SLAM pose to the corrected one.
            ks = np.arange(0, i + 1, 5)
            segs = np.stack([np.column_stack([poses["estimate"][ks, :2], np.full(len(ks), 0.015)]),
                             np.column_stack([corrected[ks, :2], np.full(len(ks), 0.015)])], axis=1)
            scene.add_line_segments("/trajectory/corrections", segs, COLOURS["corrected"], thickness=1.5,
                                    thickness_units="screen")
        else:
            scene.add_line_segments("/trajectory/corrections", np.zeros((0, 2, 3)), (0, 0, 0), visible=False)
        self.table.content = drawing.frame_table(record)
        self.ate_plot.data = self._plot_data()
        self.ate_plot.scales = self._plot_scales()
        err = s.errors(s.solution.trajectory)
        e_now = "" if err is None or np.isnan(err[i]) else f", SLAM error here {err[i]:.3f} m"
        if corrected is not None:
            d = corrected[i] - poses["estimate"][i]
            e_now += f"; LSTM correction here ({d[0]:+.3f}, {d[1]:+.3f}) m, {np.degrees(d[2]):+.2f}°"
        self.status.content = (f"**frame {i} / {s.frames - 1}**, t = {record.stamp:.2f} s, {len(record.detections)} "
                               f"detections, {len(record.observations)} observed, "
                               f"{sum(a.new for a in record.associations)} new landmarks{e_now}")

    def _to_view(self, xy: np.ndarray) -> np.ndarray:
        return self.state.aligned(np.array([[xy[0], xy[1], 0.0]]))[0, :2]

    def _draw_landmarks(self, i: int) -> None:
        s, scene = self.state, self.server.scene
        made = [lm for lm in s.solution.landmarks if lm.first_frame <= i]
        xy = np.array([self._to_view(lm.position) for lm in made]).reshape(-1, 2)
        pts = np.column_stack([xy, np.full(len(xy), 0.02)]).astype(np.float32)
        cols = np.array([label_colour(lm.label) for lm in made], np.uint8).reshape(-1, 3)
        scene.add_point_cloud("/map/landmarks", pts, cols if len(cols) else (0, 0, 0), point_size=0.15,
                              point_shape="circle", visible=self.layers["landmarks"])
        covs = np.array([lm.covariance for lm in made]).reshape(-1, 2, 2)
        ell = drawing.ellipse_segments(xy, covs, z=0.02)
        scene.add_line_segments("/map/ellipses", ell, (90, 0, 160), thickness=1.5, thickness_units="screen",
                                visible=self.layers["ellipses"] and self.layers["landmarks"] and len(ell) > 0)
        shown = {lm.id for lm in made} if self.layers["landmarks"] else set()
        for lm in made:
            if lm.id in shown and lm.id not in self._labels_drawn:
                p = self._to_view(lm.position)
                scene.add_label(f"/map/labels/{lm.id}", f"{lm.label} #{lm.id}", position=(p[0], p[1], 0.25),
                                font_screen_scale=0.7)
        for k in self._labels_drawn - shown:
            scene.remove_by_name(f"/map/labels/{k}")
        self._labels_drawn = shown

    def _clear_labels(self) -> None:
        for k in self._labels_drawn:
            self.server.scene.remove_by_name(f"/map/labels/{k}")
        self._labels_drawn = set()

    def _plot_series(self) -> tuple:
        return (uplot.Series(label="frame"), uplot.Series(label="SLAM", stroke="#1e6ee6", width=1.5),
                uplot.Series(label="corrected", stroke="#14aa3c", width=1.5),
                uplot.Series(label="now", stroke="#ff7800", width=0, points={"show": True, "size": 9, "fill": "#ff7800"}))

    def _plot_scales(self) -> dict:
        """A y range of our own: uPlot's automatic one turns NaN when a series is all NaN (no model)."""
        s = self.state
        errs = [e for e in (s.errors(s.solution.trajectory), s.errors(s.corrected) if s.corrected is not None else None)
                if e is not None and not np.isnan(e).all()]
        top = max((float(np.nanmax(e)) for e in errs), default=0.0)
        return {"x": {"time": False}, "y": {"range": [0.0, 1.1 * top if top > 0 else 1.0]}}

    def _plot_data(self) -> tuple:
        s = self.state
        x = np.arange(s.frames, dtype=np.float64)
        slam = s.errors(s.solution.trajectory)
        slam = np.zeros(s.frames) if slam is None else slam
        corr = s.errors(s.corrected) if s.corrected is not None else None
        corr = np.full(s.frames, np.nan) if corr is None else corr
        now = np.full(s.frames, np.nan)
        now[s.frame] = 0.0 if np.isnan(slam[s.frame]) else slam[s.frame]
        return (x, slam, corr, now)

    def _draw_tuning(self, change) -> None:
        self.tuning_status.content = (
            f"| | before | after |\n|---|---|---|\n"
            f"| mean ATE | {_metres(change.ate_before)} | **{_metres(change.ate_after)}** |\n"
            f"| landmarks | {change.landmarks_before} | {change.landmarks_after} |\n\n"
            f"re-solved in {change.seconds:.2f} s{' (segmentation re-run)' if change.frontend_rerun else ''}")
        self._draw_ate_text()

    def _draw_ate_text(self) -> None:
        s = self.state
        rows = [f"SLAM mean ATE: **{_metres(s.mean_ate(s.solution.trajectory))}** (alignment: {s.alignment})"]
        if s.alignment == "none":
            rows.append(f"odometry: {_metres(s.mean_ate(s.solution.odometry))}")
        if s.corrected is not None:
            rows.append(f"corrected ({s.model_name}): **{_metres(s.mean_ate(s.corrected))}**")
        self.ate_text.content = "  \n".join(rows)

    def _draw_bookmarks(self) -> None:
        self.bookmark_list.content = "\n".join(f"- frame {b.frame}: {b.note}" for b in self.state.bookmarks) or "_none_"

    def _update_correction(self) -> None:
        s = self.state
        try:
            with self.lock:
                t0 = time.perf_counter()
                fixed = s.correct()
                took = time.perf_counter() - t0
        except InputError as e:
            s.set_model("none")
            self.model_status.content = f"**{e}**"
            return
        if fixed is None:
            self.model_status.content = "_no correction model_"
        else:
            shift = np.linalg.norm(fixed[:, :2] - s.solution.trajectory[:, :2], axis=1)
            self.model_status.content = (f"{s.model_name}: mean correction {shift.mean():.3f} m, "
                                         f"largest {shift.max():.3f} m ({took:.2f} s)")
        self._draw_ate_text()
        self.show(s.frame, force=True)


def _metres(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3f} m"


def export_state_rerun(state: AppState, out: Path, every: int = 1) -> dict:
    """The app's current run (as re-solved, with its correction) as a rerun recording: written as a
    run folder to a temporary place, then through the same exporter as `slamscope export-rerun`."""
    import tempfile

    from app.export_rerun import export_rerun
    from slam.fileio import CORRECTED_HEADER, atomic_write_text, format_tum_trajectory
    from slam.run import planar_tum, write_run

    with tempfile.TemporaryDirectory(prefix="slamscope-export-") as tmp:
        rundir = Path(tmp) / "run"
        write_run(state.solution, state.sequence, state.settings, rundir, {}, state.frontend.odometry_source)
        fixed = state.correct()
        if fixed is not None:
            atomic_write_text(rundir / "corrected.txt", format_tum_trajectory(planar_tum(state.solution.stamps, fixed),
                                                                              f"{CORRECTED_HEADER}{state.model_name}"))
        path = getattr(state.sequence, "path", None)
        return export_rerun(rundir, out, every, sequence_path=Path(path) if path else None, progress=False)


def serve(state: AppState, source: str | dict, host: str, port: int, session_file: Path | None = None,
          layers: dict | None = None) -> Viewer:
    viewer = Viewer(state, source, host, port, session_file, layers)
    viewer._draw_ate_text()
    viewer._draw_bookmarks()
    viewer._update_correction()
    return viewer
