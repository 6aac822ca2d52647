"""The 3-D scene: one draw function per layer, and `FrameView`, what a frame's layers are drawn from.

A layer's nodes are made on its first draw and updated in place after (their points, colours, pose,
visibility), never made again: a property update costs the server a tenth of a new node, and the
page keeps its objects. A layer is drawn only when what it shows changed (its `KEYS` entry: the
frame, the solution, the landmarks made so far, ...), so stepping sends the layers that moved and
nothing else. Turning a layer off hides its nodes; turning it on draws it at the current frame.

The callers hold the viewer's lock and call these inside `server.atomic()`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

import app.viewer.drawing as drawing
from app.memo import same_objects
from app.style import CAMERA, CENTROID, ELLIPSE, SELECTED, TRAJECTORY_COLOURS, TRUE_OBJECT, label_colour
from app.viewer.frame_view import FrameView
from app.viewer.views import labelled
from slam.core.geometry import matrix_to_quat

if TYPE_CHECKING:
    import viser

    from app.state import AppState

# Each trajectory layer's colour (app.style's, under the layer's name).
COLOURS = {"odometry": TRAJECTORY_COLOURS["odometry"], "estimate": TRAJECTORY_COLOURS["estimate"],
           "corrected": TRAJECTORY_COLOURS["corrected"], "ground_truth": TRAJECTORY_COLOURS["groundtruth"],
           "pinned": TRAJECTORY_COLOURS["pinned"]}
TRAJECTORIES = ("odometry", "estimate", "corrected", "ground_truth")
LAYERS = ("odometry", "estimate", "corrected", "corrections", "ground_truth", "point_cloud", "clusters", "landmarks",
          "ellipses", "rays", "true_objects", "camera", "pinned", "corrected_map", "selected")
OFF_BY_DEFAULT = ("corrected_map",)  # a second map over the first: asked for, not shown at once
STATIC = ("true_objects",)  # drawn with the room, not per frame: toggled by `.visible` alone
SHOWN_WITH = {"ellipses": "landmarks"}  # a layer shown only while another one is on too
NO_SEGMENTS = np.zeros((0, 2, 3), np.float32)
NO_POINTS = np.zeros((0, 3), np.float32)
CLOUD_STRIDE = 6  # every 6th pixel of the depth: 8,500 points at 640 x 480, enough to see the room by
# Heights above the floor: the true objects' marks above the landmarks' discs, so no landmark hides one.
Z_LANDMARK, Z_TRUTH = 0.02, 0.12


def _made(v: FrameView) -> int:
    return sum(lm.first_frame <= v.i for lm in v.state.solution.landmarks)


# What each layer shows depends on (compared item by item, objects by identity): unchanged, it is not drawn again.
KEYS: dict[str, Callable[[FrameView], tuple]] = {
    **{name: lambda v: (v.state.solution, v.state.corrected, v.i) for name in TRAJECTORIES},
    "corrections": lambda v: (v.state.solution, v.state.corrected, v.i // 5),
    "point_cloud": lambda v: (v.state.sequence, v.state.solution, v.i),
    "clusters": lambda v: (v.state.solution, v.i), "camera": lambda v: (v.state.solution, v.i),
    "landmarks": lambda v: (v.state.solution, v.i, v.selected),  # labels follow the robot
    "ellipses": lambda v: (v.state.solution, _made(v)), "rays": lambda v: (v.state.solution, v.i),
    "pinned": lambda v: (v.state.solution, v.state.pinned, v.i),
    "corrected_map": lambda v: (v.state.solution, v.state.corrected, _made(v)),
    "selected": lambda v: (v.state.solution, v.selected),
}


class Scene:
    def __init__(self, server: viser.ViserServer, on: dict[str, bool]) -> None:
        self.server, self.scene = server, server.scene
        self.on = on  # layer -> shown (the viewer's dict, saved in sessions)
        self.nodes: dict[str, list] = {}  # layer -> its scene nodes
        self.drawn: dict[str, tuple] = {}  # layer -> the key it was drawn at
        self.handles: dict[str, object] = {}  # node name -> its handle (made once, updated after)
        self.labels: dict[int, viser.LabelHandle] = {}  # landmark id -> its label
        self.landmarks_drawn: tuple | None = None  # (solution, landmarks made) the map's points show
        self.grid: viser.GridHandle | None = None
        self.centre, self.size = (0.0, 0.0), 10.0  # of the room (or the area driven)

    # -- the room ------------------------------------------------------------------------------
    def draw_static(self, state: AppState) -> None:
        world = state.sequence.world
        if world and len(world.get("bounds", ())) == 4:  # worlds store [x0, y0, x1, y1]
            x0, y0, x1, y1 = (float(b) for b in world["bounds"])
        else:  # the area the robot drove, with a margin
            path = state.aligned(state.solution.trajectory)[:, :2]
            (x0, y0), (x1, y1) = path.min(axis=0) - 2.0, path.max(axis=0) + 2.0
        self.centre, self.size = ((x0 + x1) / 2, (y0 + y1) / 2), max(x1 - x0, y1 - y0)
        self.grid = self.scene.add_grid("/grid", width=x1 - x0, height=y1 - y0, position=(*self.centre, 0.0),
                                        cell_size=0.5, section_size=1.0)
        self.drawn.clear()  # another state: every layer drawn again
        self.landmarks_drawn = None
        self.nodes["true_objects"] = [self._segments("/truth/objects", self._true_marks(state), TRUE_OBJECT,
                                                     self.on["true_objects"], thickness=2.5), *self._true_ids(state)]

    def _true_ids(self, state: AppState) -> list:
        """Each true object's id beside it, so a note ("object 21") and the frame table's true-object column
        can be followed."""
        objects = (state.sequence.world or {}).get("objects", [])
        return [self.scene.add_label(f"/truth/ids/{o['id']}", f"object {o['id']}", position=(o["x"], o["y"], Z_TRUTH + 0.03),
                                     visible=self.on["true_objects"]) for o in objects]

    @staticmethod
    def _true_marks(state: AppState) -> np.ndarray:
        """A cross on each true object, above the landmarks' discs (so a landmark on its object shows both)."""
        world = state.sequence.world
        if not world:
            return NO_SEGMENTS
        xy = np.array([[o["x"], o["y"]] for o in world["objects"]]).reshape(-1, 2)
        return drawing.cross_segments(xy, 0.14, Z_TRUTH)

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
        self.drawn.pop(layer, None)  # drawn again when shown
        for node in self.nodes.get(layer, ()):
            _visible(node, False)
        if layer == "landmarks":
            for label in self.labels.values():
                _visible(label, False)

    def clear_labels(self) -> None:
        """Remove every landmark label (a re-solved map has other landmarks, at other places)."""
        for label in self.labels.values():
            label.remove()
        self.labels = {}

    def _toggle(self, layer: str, v: FrameView) -> None:
        """Draw a shown layer at frame v.i where what it shows changed (a static one is only made
        visible); hide one that is not shown."""
        if not self.shown(layer):
            self.hide(layer)
        elif layer in STATIC:
            for node in self.nodes.get(layer, ()):
                _visible(node, True)
        else:
            key = KEYS[layer](v)
            if not same_objects(self.drawn.get(layer), key):
                self.nodes[layer] = self.DRAW[layer](self, v)
                self.drawn[layer] = key

    # -- nodes made once, then updated -----------------------------------------------------------
    def _segments(self, name: str, segs: np.ndarray, colours: tuple | np.ndarray, visible: bool = True,
                  thickness: float = 2.0) -> viser.LineSegmentsHandle:
        """Line segments under `name`, colour per segment end (N,2,3) or one; hidden while there are none."""
        segs = np.asarray(segs, np.float32).reshape(-1, 2, 3)
        show = visible and len(segs) > 0
        h = self.handles.get(name)
        if h is None:
            h = self.handles[name] = self.scene.add_line_segments(name, segs, colours, thickness=thickness,
                                                                  thickness_units="screen", visible=show)
            return h
        if len(segs):
            h.points = segs
            if not isinstance(colours, tuple):
                h.colors = colours
        _visible(h, show)
        return h

    def _cloud(self, name: str, pts: np.ndarray, colours: tuple | np.ndarray, visible: bool = True,
               **style: object) -> viser.PointCloudHandle:
        """A point cloud under `name`, a colour per point (N,3) or one."""
        pts = np.asarray(pts, np.float32).reshape(-1, 3)
        h = self.handles.get(name)
        if h is None:
            h = self.handles[name] = self.scene.add_point_cloud(name, pts, colours, visible=visible, **style)
            return h
        h.points = pts
        if not isinstance(colours, tuple):
            h.colors = colours
        _visible(h, visible)
        return h

    # -- one draw function per layer: the layer's nodes at frame v.i -----------------------------
    def trajectory(self, v: FrameView, name: str) -> list:
        p = v.poses[name]
        segs = NO_SEGMENTS if p is None else drawing.polyline_segments(p[: v.i + 1, :2], z=0.01)
        return [self._segments(f"/trajectory/{name}", segs, COLOURS[name], thickness=3.0)]

    def corrections(self, v: FrameView) -> list:
        """The LSTM's correction at every 5th pose so far: a segment from the SLAM pose to the corrected one."""
        corrected = v.poses["corrected"]
        segs = NO_SEGMENTS
        if corrected is not None:
            ks = np.arange(0, v.i + 1, 5)
            segs = np.stack([np.column_stack([v.poses["estimate"][ks, :2], np.full(len(ks), 0.015)]),
                             np.column_stack([corrected[ks, :2], np.full(len(ks), 0.015)])], axis=1)
        return [self._segments("/trajectory/corrections", segs, COLOURS["corrected"], thickness=1.5)]

    def point_cloud(self, v: FrameView) -> list:
        rgb, depth = v.images
        pts, cols = drawing.frame_cloud(depth, rgb, v.state.sequence.camera, v.pose, stride=CLOUD_STRIDE)
        return [self._cloud("/frame/cloud", pts, cols, point_size=0.02)]

    def clusters(self, v: FrameView) -> list:
        cpts, ccols, cents = drawing.cluster_points(v.record, v.pose)
        return [self._cloud("/frame/clusters", cpts, ccols, point_size=0.035),
                self._cloud("/frame/centroids", cents, CENTROID, point_size=0.09, point_shape="circle")]

    def camera(self, v: FrameView) -> list:
        cam = drawing.camera_in_world(v.pose)
        q = matrix_to_quat(cam[None, :3, :3])[0]
        wxyz, position = (q[3], q[0], q[1], q[2]), cam[:3, 3]
        h = self.handles.get("/frame/camera")
        if h is None:
            c = v.state.sequence.camera
            h = self.handles["/frame/camera"] = self.scene.add_camera_frustum(
                "/frame/camera", fov=2 * np.arctan2(c.height / 2, c.fy), aspect=c.width / c.height, scale=0.35,
                color=CAMERA, wxyz=wxyz, position=position)
        else:
            h.wxyz, h.position = wxyz, position
            _visible(h, True)
        return [h]

    def landmarks(self, v: FrameView) -> list:
        made, xy = v.landmarks
        node = self.handles.get("/map/landmarks")
        # The map, not the labels, changed:
        if node is None or not same_objects(self.landmarks_drawn, (v.state.solution, len(made))):
            pts = np.column_stack([xy, np.full(len(xy), Z_LANDMARK)])
            cols = np.array([label_colour(lm.label) for lm in made], np.uint8).reshape(-1, 3)
            node = self._cloud("/map/landmarks", pts, cols, point_size=0.15, point_shape="circle")
            self.landmarks_drawn = (v.state.solution, len(made))
        _visible(node, True)
        observed = {a.landmark for a in v.record.associations}
        show = labelled([lm.id for lm in made], xy, v.pose, observed, v.selected)
        for lm, p in zip(made, xy, strict=True):
            if lm.id in show and lm.id not in self.labels:
                self.labels[lm.id] = self.scene.add_label(f"/map/labels/{lm.id}", f"{lm.label} #{lm.id}",
                                                          position=(p[0], p[1], 0.25), font_screen_scale=0.7)
        for k, label in self.labels.items():
            _visible(label, k in show)
        return [node]

    def ellipses(self, v: FrameView) -> list:
        made, xy = v.landmarks
        covs = np.array([lm.covariance for lm in made]).reshape(-1, 2, 2)
        return [self._segments("/map/ellipses", drawing.ellipse_segments(xy, covs, z=Z_LANDMARK), ELLIPSE, thickness=1.5)]

    def rays(self, v: FrameView) -> list:
        segs, cols = drawing.observation_rays(v.record, v.pose, v.all_landmarks, wrong=v.wrong)
        return [self._segments("/frame/rays", segs, cols)]

    def pinned(self, v: FrameView) -> list:
        """B's ghost beside A: its trajectory up to the frame (thinner, violet) and the landmarks it had made
        by then (violet squares, larger than A's circles and just below them, so that a landmark both have
        shows a violet rim and one only B has a violet square), each by B's own alignment; hidden, empty,
        with nothing pinned."""
        p = v.state.pinned
        segs, pts = NO_SEGMENTS, NO_POINTS
        if p is not None:
            path = v.state.pinned_aligned(p.solution.trajectory)
            segs = drawing.polyline_segments(path[: v.i + 1, :2], z=0.012)
            made = np.array([[*lm.position[:2], 0.0] for lm in p.solution.landmarks if lm.first_frame <= v.i]).reshape(-1, 3)
            pts = np.column_stack([v.state.pinned_aligned(made)[:, :2], np.full(len(made), 0.015)])
        return [self._segments("/pinned/trajectory", segs, COLOURS["pinned"]),
                self._cloud("/pinned/landmarks", pts, COLOURS["pinned"], visible=len(pts) > 0, point_size=0.22,
                            point_shape="square")]

    def corrected_map(self, v: FrameView) -> list:
        """The landmarks made by this frame re-estimated along the LSTM-corrected trajectory (the map
        `export-map --trajectory corrected` writes), each joined to its SLAM landmark; without a
        correction model, a label in the room that says there is none."""
        along = v.state.corrected_map()
        note = self.handles.get("/map/corrected/none")
        if note is None:
            note = self.handles["/map/corrected/none"] = self.scene.add_label(
                "/map/corrected/none", "corrected map: no correction model (choose one)", position=(*self.centre, 0.3),
                font_screen_scale=0.8, visible=along is None)
        _visible(note, along is None)
        made: list = []
        if along is not None:
            slam = {lm.id: xy for lm, xy in zip(*v.landmarks, strict=True)}
            made = [(lm, slam[lm.id]) for lm in along.landmarks if lm.id in slam]
        xy = v.in_view(np.array([lm.position for lm, _ in made]))
        segs = np.array([[[*a, 0.03], [*b, 0.03]] for (_, a), b in zip(made, xy, strict=True)]).reshape(-1, 2, 3)
        return [note, self._cloud("/map/corrected/landmarks", np.column_stack([xy, np.full(len(xy), 0.03)]),
                                  COLOURS["corrected"], visible=along is not None, point_size=0.11, point_shape="square"),
                self._segments("/map/corrected/shifts", segs, COLOURS["corrected"])]

    def selected(self, v: FrameView) -> list:
        """The landmark looked at closely: a ray from every pose that observed it to where that observation
        put it, a ring on it, and a ring on its true object joined to it; hidden with none selected."""
        h = v.history
        rays = rings = NO_SEGMENTS
        if h is not None:
            rays = np.stack([np.column_stack([h.poses[:, :2], np.full(len(h.poses), 0.3)]),
                             np.column_stack([h.points, np.full(len(h.points), 0.3)])], axis=1)
            rings = drawing.ellipse_segments(h.position[None], np.eye(2)[None] * 0.06 ** 2, z=0.3)
            if h.true_object is not None:
                obj = np.array([h.true_object["x"], h.true_object["y"]])
                rings = np.concatenate([rings, drawing.ellipse_segments(obj[None], np.eye(2)[None] * 0.1 ** 2, z=Z_TRUTH),
                                        np.array([[[*h.position, 0.3], [*obj, Z_TRUTH]]])])
        return [self._segments("/selected/rays", rays, SELECTED, thickness=1.5),
                self._segments("/selected/rings", rings, SELECTED, thickness=3.0)]

    DRAW: dict[str, Callable[[Scene, FrameView], list]] = {
        **{name: lambda self, v, name=name: self.trajectory(v, name) for name in TRAJECTORIES},
        "corrections": corrections, "point_cloud": point_cloud, "clusters": clusters, "camera": camera,
        "landmarks": landmarks, "ellipses": ellipses, "rays": rays, "pinned": pinned,
        "corrected_map": corrected_map, "selected": selected}


def _visible(node: object, on: bool) -> None:
    """Set a node's visibility, sending nothing when it already is so."""
    if node.visible != on:
        node.visible = on
