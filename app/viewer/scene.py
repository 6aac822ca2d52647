"""The viewer's 3D scene: the grid, the start camera and the room's objects (`draw_static`), and one
small draw function per layer of a frame (`Scene.DRAW`). A hidden layer is not drawn: turning it off
sets its nodes' `.visible`, and turning it on draws it at the current frame (it may be frames behind).

The callers hold the viewer's lock and call these inside `server.atomic()`.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

import app.viewer.drawing as drawing
from app.style import TRAJECTORY_COLOURS, label_colour
from slam.core.geometry import matrix_to_quat

if TYPE_CHECKING:
    import viser

    from app.state import AppState
    from slam.core.types import FrameRecord, Landmark
    from slam.eval.association import Decision

# Each trajectory layer's colour (app.style's, under the layer's name).
COLOURS = {"odometry": TRAJECTORY_COLOURS["odometry"], "estimate": TRAJECTORY_COLOURS["estimate"],
           "corrected": TRAJECTORY_COLOURS["corrected"], "ground_truth": TRAJECTORY_COLOURS["groundtruth"],
           "pinned": TRAJECTORY_COLOURS["pinned"]}
LAYERS = ("odometry", "estimate", "corrected", "corrections", "ground_truth", "point_cloud", "clusters", "landmarks", "ellipses",
          "rays", "true_objects", "camera", "pinned",
          "corrected_map")
OFF_BY_DEFAULT = ("corrected_map",)  # a second map over the first: asked for, not shown at once
STATIC = ("true_objects",)  # drawn with the room, not per frame: toggled by `.visible` alone
SHOWN_WITH = {"ellipses": "landmarks"}  # a layer shown only while another one is on too
NO_SEGMENTS = np.zeros((0, 2, 3))


@dataclass
class FrameView:
    """What the layers of frame `i` are drawn from, each part read once and only when a layer needs it."""

    state: AppState
    i: int

    @cached_property
    def record(self) -> FrameRecord:
        return self.state.solution.records[self.i]

    @cached_property
    def poses(self) -> dict[str, np.ndarray | None]:
        s = self.state
        # The odometry by its own alignment where the run is aligned (it starts in a frame of its own).
        odometry = s.aligned(s.solution.odometry) if s.alignment == "none" else s.findings().odometry_aligned
        return {"odometry": odometry,
                "estimate": s.aligned(s.solution.trajectory),
                "corrected": None if s.corrected is None else s.aligned(s.corrected),
                "ground_truth": s.ground_truth}

    @property
    def pose(self) -> np.ndarray:
        return self.poses["estimate"][self.i]

    @cached_property
    def images(self) -> tuple[np.ndarray, np.ndarray]:
        frame = self.state.sequence.frame(self.i)
        return frame.rgb(), frame.depth()

    @cached_property
    def landmarks(self) -> tuple[list[Landmark], np.ndarray]:
        """The landmarks made by this frame and their (K,2) places in the view."""
        made = [lm for lm in self.state.solution.landmarks if lm.first_frame <= self.i]
        return made, np.array([self.to_view(lm.position) for lm in made]).reshape(-1, 2)

    def to_view(self, xy: np.ndarray) -> np.ndarray:
        return self.state.aligned(np.array([[xy[0], xy[1], 0.0]]))[0, :2]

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


class Scene:
    def __init__(self, server: viser.ViserServer, on: dict[str, bool]) -> None:
        self.server, self.scene = server, server.scene
        self.on = on  # layer -> shown (the viewer's dict, saved in sessions)
        self.nodes: dict[str, list] = {}  # layer -> its scene nodes as last drawn
        self.labels: dict[int, viser.LabelHandle] = {}  # landmark id -> its label
        self.grid: viser.GridHandle | None = None
        self.centre = (0.0, 0.0)  # of the room (or the area driven), where a layer's note is put

    # -- the room ------------------------------------------------------------------------------
    def draw_static(self, state: AppState) -> None:
        world = state.sequence.world
        if world and len(world.get("bounds", ())) == 4:  # worlds store [x0, y0, x1, y1]
            x0, y0, x1, y1 = (float(b) for b in world["bounds"])
        else:  # the area the robot drove, with a margin
            path = state.aligned(state.solution.trajectory)[:, :2]
            (x0, y0), (x1, y1) = path.min(axis=0) - 2.0, path.max(axis=0) + 2.0
        centre, size = ((x0 + x1) / 2, (y0 + y1) / 2), max(x1 - x0, y1 - y0)
        self.centre = centre
        self.grid = self.scene.add_grid("/grid", width=x1 - x0, height=y1 - y0, position=(*centre, 0.0), cell_size=0.5,
                                        section_size=1.0)
        # Start looking down on the whole area from the south, slightly tilted.
        self.server.initial_camera.look_at = (*centre, 0.0)
        self.server.initial_camera.position = (centre[0], centre[1] - 0.6 * size, 0.9 * size)
        self.nodes["true_objects"] = self.true_objects(state)

    def true_objects(self, state: AppState) -> list:
        world = state.sequence.world
        if not world:
            return []
        # On the floor, like the (planar) landmarks, so a landmark sits on its object seen from above.
        pts = np.array([[o["x"], o["y"], 0.02] for o in world["objects"]], np.float32)
        # Each object's id beside it, so a note ("object 21") and the frame table's true-object column can be followed.
        ids = [self.scene.add_label(f"/truth/ids/{o['id']}", f"object {o['id']}", position=(o["x"], o["y"], 0.05),
                                    visible=self.on["true_objects"]) for o in world["objects"]]
        return [self.scene.add_point_cloud("/truth/objects", pts, (120, 120, 120), point_size=0.07, point_shape="diamond",
                                           visible=self.on["true_objects"]), *ids]

    # -- a frame -------------------------------------------------------------------------------
    def draw_frame(self, v: FrameView) -> None:
        for layer in self.DRAW:
            self._toggle(layer, v)

    def set(self, layer: str, on: bool, v: FrameView) -> None:
        """Turn a layer on or off (and those shown with it)."""
        self.on[layer] = on
        for k in (layer, *(k for k, other in SHOWN_WITH.items() if other == layer)):
            self._toggle(k, v)

    def shown(self, layer: str) -> bool:
        return self.on[layer] and (layer not in SHOWN_WITH or self.on[SHOWN_WITH[layer]])

    def hide(self, layer: str) -> None:
        for node in self.nodes.get(layer, ()):
            node.visible = False
        if layer == "landmarks":
            for label in self.labels.values():
                label.visible = False

    def clear_labels(self) -> None:
        """Remove every landmark label (a re-solved map has other landmarks, at other places)."""
        for label in self.labels.values():
            label.remove()
        self.labels = {}

    def _toggle(self, layer: str, v: FrameView) -> None:
        """Draw a shown layer at frame v.i (a static one is only made visible); hide one that is not."""
        if not self.shown(layer):
            self.hide(layer)
        elif layer in STATIC:
            for node in self.nodes.get(layer, ()):
                node.visible = True
        else:
            self.nodes[layer] = self.DRAW[layer](self, v)

    # -- one draw function per layer: the layer's nodes at frame v.i -----------------------------
    def trajectory(self, v: FrameView, name: str) -> list:
        p = v.poses[name]
        if p is None:
            return [self.scene.add_line_segments(f"/trajectory/{name}", NO_SEGMENTS, COLOURS[name], visible=False)]
        segs = drawing.polyline_segments(p[: v.i + 1, :2], z=0.01)
        return [self.scene.add_line_segments(f"/trajectory/{name}", segs, COLOURS[name], thickness=3.0,
                                             thickness_units="screen")]

    def corrections(self, v: FrameView) -> list:
        """The LSTM's correction at every 5th pose so far: a segment from the SLAM pose to the corrected one."""
        corrected = v.poses["corrected"]
        if corrected is None:
            return [self.scene.add_line_segments("/trajectory/corrections", NO_SEGMENTS, (0, 0, 0), visible=False)]
        ks = np.arange(0, v.i + 1, 5)
        segs = np.stack([np.column_stack([v.poses["estimate"][ks, :2], np.full(len(ks), 0.015)]),
                         np.column_stack([corrected[ks, :2], np.full(len(ks), 0.015)])], axis=1)
        return [self.scene.add_line_segments("/trajectory/corrections", segs, COLOURS["corrected"], thickness=1.5,
                                             thickness_units="screen")]

    def point_cloud(self, v: FrameView) -> list:
        rgb, depth = v.images
        pts, cols = drawing.frame_cloud(depth, rgb, v.state.sequence.camera, v.pose, stride=6)
        return [self.scene.add_point_cloud("/frame/cloud", pts, cols, point_size=0.02)]

    def clusters(self, v: FrameView) -> list:
        cpts, ccols, cents = drawing.cluster_points(v.record, v.pose)
        return [self.scene.add_point_cloud("/frame/clusters", cpts, ccols, point_size=0.035),
                self.scene.add_point_cloud("/frame/centroids", cents.astype(np.float32), (255, 0, 255), point_size=0.09,
                                           point_shape="circle")]

    def camera(self, v: FrameView) -> list:
        cam = drawing.camera_in_world(v.pose)
        q = matrix_to_quat(cam[None, :3, :3])[0]
        c = v.state.sequence.camera
        return [self.scene.add_camera_frustum("/frame/camera", fov=2 * np.arctan2(c.height / 2, c.fy),
                                              aspect=c.width / c.height, scale=0.35, color=(240, 120, 0),
                                              wxyz=(q[3], q[0], q[1], q[2]), position=cam[:3, 3])]

    def landmarks(self, v: FrameView) -> list:
        made, xy = v.landmarks
        pts = np.column_stack([xy, np.full(len(xy), 0.02)]).astype(np.float32)
        cols = np.array([label_colour(lm.label) for lm in made], np.uint8).reshape(-1, 3)
        node = self.scene.add_point_cloud("/map/landmarks", pts, cols if len(cols) else (0, 0, 0), point_size=0.15,
                                          point_shape="circle")
        for lm, p in zip(made, xy, strict=True):
            if lm.id in self.labels:
                self.labels[lm.id].visible = True
            else:
                self.labels[lm.id] = self.scene.add_label(f"/map/labels/{lm.id}", f"{lm.label} #{lm.id}",
                                                          position=(p[0], p[1], 0.25), font_screen_scale=0.7)
        for k in self.labels.keys() - {lm.id for lm in made}:  # not made yet at this frame
            self.labels.pop(k).remove()
        return [node]

    def ellipses(self, v: FrameView) -> list:
        made, xy = v.landmarks
        covs = np.array([lm.covariance for lm in made]).reshape(-1, 2, 2)
        ell = drawing.ellipse_segments(xy, covs, z=0.02)
        return [self.scene.add_line_segments("/map/ellipses", ell, (90, 0, 160), thickness=1.5, thickness_units="screen",
                                             visible=len(ell) > 0)]

    def rays(self, v: FrameView) -> list:
        landmark_xy = {lm.id: v.to_view(lm.position) for lm in v.state.solution.landmarks}
        segs, cols = drawing.observation_rays(v.record, v.pose, landmark_xy, wrong=v.wrong)
        return [self.scene.add_line_segments("/frame/rays", segs, cols, thickness=2.0, thickness_units="screen",
                                             visible=len(segs) > 0)]

    def pinned(self, v: FrameView) -> list:
        """B's ghost beside A: its trajectory up to the frame (thinner, violet) and the landmarks it had made
        by then (violet squares, larger than A's circles and just below them, so that a landmark both have
        shows a violet rim and one only B has a violet square), each by B's own alignment; hidden, empty,
        with nothing pinned."""
        p = v.state.pinned
        if p is None:
            return [self.scene.add_line_segments("/pinned/trajectory", NO_SEGMENTS, COLOURS["pinned"], visible=False),
                    self.scene.add_point_cloud("/pinned/landmarks", np.zeros((0, 3), np.float32), COLOURS["pinned"],
                                               point_size=0.1, visible=False)]
        path = v.state.pinned_aligned(p.solution.trajectory)
        segs = drawing.polyline_segments(path[: v.i + 1, :2], z=0.012)
        made = np.array([[*lm.position[:2], 0.0] for lm in p.solution.landmarks if lm.first_frame <= v.i]).reshape(-1, 3)
        xy = v.state.pinned_aligned(made)[:, :2]
        pts = np.column_stack([xy, np.full(len(xy), 0.015)]).astype(np.float32)
        return [self.scene.add_line_segments("/pinned/trajectory", segs, COLOURS["pinned"], thickness=2.0,
                                             thickness_units="screen", visible=len(segs) > 0),
                self.scene.add_point_cloud("/pinned/landmarks", pts, COLOURS["pinned"], point_size=0.22,
                                           point_shape="square", visible=len(pts) > 0)]

    def corrected_map(self, v: FrameView) -> list:
        """The landmarks made by this frame re-estimated along the LSTM-corrected trajectory (the map
        `export-map --trajectory corrected` writes), each joined to its SLAM landmark; without a
        correction model, a label in the room that says there is none."""
        along = v.state.corrected_map()
        # The same nodes either way, each shown or not, so that hiding the layer hides whichever is up.
        note = self.scene.add_label("/map/corrected/none", "corrected map: no correction model (choose one)",
                                    position=(*self.centre, 0.3), font_screen_scale=0.8, visible=along is None)
        made: list = []
        if along is not None:
            slam = {lm.id: xy for lm, xy in zip(*v.landmarks, strict=True)}
            made = [(lm, slam[lm.id]) for lm in along.landmarks if lm.id in slam]
        xy = np.array([v.to_view(lm.position) for lm, _ in made]).reshape(-1, 2)
        pts = np.column_stack([xy, np.full(len(xy), 0.03)]).astype(np.float32)
        segs = np.array([[[*a, 0.03], [*b, 0.03]] for (_, a), b in zip(made, xy, strict=True)]).reshape(-1, 2, 3)
        return [note, self.scene.add_point_cloud("/map/corrected/landmarks", pts, COLOURS["corrected"], point_size=0.11,
                                                 point_shape="square", visible=along is not None),
                self.scene.add_line_segments("/map/corrected/shifts", segs, COLOURS["corrected"], thickness=2.0,
                                             thickness_units="screen", visible=len(segs) > 0)]

    DRAW: dict[str, Callable[[Scene, FrameView], list]] = {
        **{name: lambda self, v, name=name: self.trajectory(v, name) for name in ("odometry", "estimate", "corrected",
                                                                                    "ground_truth")},
        "corrections": corrections, "point_cloud": point_cloud, "clusters": clusters, "camera": camera,
        "landmarks": landmarks, "ellipses": ellipses, "rays": rays, "pinned": pinned,
        "corrected_map": corrected_map}
