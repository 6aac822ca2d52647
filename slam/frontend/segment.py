"""Segmentation and observation: the depth inside a box to a point cloud in the base frame, the
ground left out (the floor never joins an object's cluster: a plane fitted to the frame where the
camera is not level), kd-tree Euclidean clustering (open3d), the object's cluster, its centroid,
and the (range, bearing) observation with sigmas set from the object's size. A box without a
cluster says why (`Unclustered`); on simulated sequences each cluster carries its true object, the
majority instance id of its pixels."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Protocol

import numpy as np
import open3d as o3d

from slam.core.camera import Camera
from slam.core.geometry import MOUNT_FORWARD, MOUNT_HEIGHT, R_BASE_CAM
from slam.core.types import Cluster, Detection, Observation


def back_project(rays: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Depth samples through the camera and the mount: the normalised (undistorted) rays (N,2) of their
    pixels at depths z (N,) metres to points (N,3) in the base frame (segmentation and the map export)."""
    cam_pts = np.stack([rays[:, 0] * z, rays[:, 1] * z, z], axis=1)
    return cam_pts @ R_BASE_CAM.T + np.array([MOUNT_FORWARD, 0.0, MOUNT_HEIGHT])


@dataclass(frozen=True)
class Unclustered:
    """Why a detection has no cluster (the page and the records say it)."""

    reason: str


@dataclass(frozen=True)
class Ground:
    """The floor in the base frame: points whose height `normal . p + offset` is below the settings'
    floor height are floor. LEVEL is the level robot's: z = 0."""

    normal: tuple[float, float, float]
    offset: float

    @property
    def level(self) -> bool:
        return self == LEVEL

    def height(self, points: np.ndarray) -> np.ndarray:
        if self.level:
            return points[:, 2]  # exactly the level robot's rule, bit for bit
        return points @ np.asarray(self.normal) + self.offset


LEVEL = Ground((0.0, 0.0, 1.0), 0.0)
AT_THE_EDGE = Unclustered("the box is cut by the image's edge")


class Segmenter(Protocol):
    def segment_frame(self, depth: np.ndarray, detections: list[Detection],
                      instances: np.ndarray | None = None) -> list[Cluster | Unclustered]: ...
    def settings_dict(self) -> dict: ...


@dataclass
class SegmentationSettings:
    stride: int = 3  # use every stride-th pixel of the box in each direction
    cluster_tolerance: float = 0.08  # metres between neighbours of one cluster
    min_cluster_points: int = 8
    border_margin: int = 4  # pixels; boxes this close to the left/right edge are skipped (-1: keep)
    floor_height: float = 0.04  # points lower than this (base z) are floor
    # Depth beyond this is ignored: a Kinect reads to ~5 m, and what it reads near that limit is
    # mostly the far wall showing around an object that is itself out of range.
    max_range: float = 4.5
    min_box_iou: float = 0.5  # overlap of a cluster's pixel extent with the box, to be the object
    min_fill: float = 0.2  # the object's cluster must cover this share of the box's pixels
    min_central_valid: float = 0.5  # share of the box's central pixels that must have depth
    # The ground: "level" is the known mount's floor (z = 0 in the base frame: a wheeled robot's level
    # camera); "fit", a plane fitted to every ground_stride-th pixel of the frame (a seeded RANSAC), where
    # it tilts by more than ground_tilt degrees or sits ground_shift m off the level floor (a handheld or
    # pitched camera, whose floor the level rule would take for part of an object); "auto": "fit" for a
    # sequence without wheel odometry (visual odometry: a camera that may not be level), else "level".
    ground: str = "auto"
    ground_stride: int = 8
    ground_tilt: float = 3.0
    ground_shift: float = 0.05


@dataclass
class BoxPoints:
    """A box's depth as points in the base frame, before clustering: what segmentation makes of the
    depth that the cluster tolerance does not change (the app's live front-end keeps it per box)."""

    points: np.ndarray  # (N,3) float64, base frame
    u: np.ndarray  # (N,) int32 pixel column of each point
    v: np.ndarray  # (N,) int32 pixel row
    samples: int  # depth samples in the box, with a reading or not (what min_fill is a share of)
    instances: np.ndarray | None = None  # (N,) uint16 true object id of each point's pixel (simulated sequences)


class EuclideanClusterSegmenter:
    """Euclidean clustering is DBSCAN with a neighbour radius over open3d's kd-tree; the object's
    cluster is the nearest one whose pixel extent matches the box.

    `segment` is `cluster(box_points(...))`: the first stage reads the depth, the second clusters,
    so a change of cluster tolerance re-runs only the second (slam.live)."""

    BOX_POINTS_SETTINGS = ("stride", "border_margin", "max_range", "floor_height", "min_central_valid", "min_cluster_points",
                           "ground", "ground_stride", "ground_tilt", "ground_shift")

    def __init__(self, camera: Camera, settings: SegmentationSettings | None = None, level_robot: bool = True) -> None:
        """`level_robot`: the camera is a wheeled robot's, level at the known mount (what "auto" ground reads)."""
        self.camera = camera
        self.settings = settings or SegmentationSettings()
        mode = self.settings.ground
        self.fits_ground = mode == "fit" or (mode == "auto" and not level_robot)

    def settings_dict(self) -> dict:
        return {"name": "euclidean", **asdict(self.settings), "fits_ground": self.fits_ground}

    def segment_frame(self, depth: np.ndarray, detections: list[Detection],
                      instances: np.ndarray | None = None) -> list[Cluster | Unclustered]:
        """Each detection's cluster, or why it has none; the ground fitted once for the frame."""
        ground = self.ground(depth) if detections else LEVEL
        out: list[Cluster | Unclustered] = []
        for d in detections:
            points = self.box_points(depth, d, ground=ground, instances=instances)
            out.append(points if isinstance(points, Unclustered) else self.cluster(points, d))
        return out

    def segment(self, depth: np.ndarray, detection: Detection) -> Cluster | Unclustered:
        """One detection's cluster, or why it has none (segment_frame of one box)."""
        return self.segment_frame(depth, [detection])[0]

    def ground(self, depth: np.ndarray) -> Ground:
        """The frame's floor: LEVEL unless a plane fitted to the frame's depth says otherwise (see
        SegmentationSettings.ground_*)."""
        s = self.settings
        if not self.fits_ground:
            return LEVEL
        rays = self.camera.normalized_grid()[::s.ground_stride, ::s.ground_stride].reshape(-1, 2)
        z = depth[::s.ground_stride, ::s.ground_stride].reshape(-1).astype(np.float64)
        valid = (z > 0) & (z < s.max_range)
        plane = fit_ground(back_project(rays[valid], z[valid]))
        if plane is None:
            return LEVEL
        tilt = np.degrees(np.arccos(min(1.0, plane.normal[2])))
        return plane if tilt > s.ground_tilt or abs(plane.offset) > s.ground_shift else LEVEL

    def observable(self, detection: Detection) -> bool:
        """Whether the box may be observed at all (before its depth is read): a box cut by the image's
        left or right edge holds part of the object, whose centroid would sit off the object's centre."""
        s, (x0, _, x1, _) = self.settings, detection.box
        return not (s.border_margin >= 0 and (x0 <= s.border_margin or x1 >= self.camera.width - s.border_margin))

    def box_points(self, depth: np.ndarray, detection: Detection, origin: tuple[int, int] = (0, 0),
                   ground: Ground = LEVEL, instances: np.ndarray | None = None) -> BoxPoints | Unclustered:
        """The box's depth samples (every `stride`-th pixel) as points, floor (below `ground`) and far
        depth left out, or why the box cannot be observed. `depth` (and `instances`, the true object ids)
        is the image, or a window of it that holds the box, whose top-left pixel is `origin` (x, y)."""
        s, cam = self.settings, self.camera
        if not self.observable(detection):
            return AT_THE_EDGE
        x0, y0, x1, y1 = detection.box
        ox, oy = origin
        z = depth[y0 - oy:y1 - oy:s.stride, x0 - ox:x1 - ox:s.stride]  # the pixels (v, u) of the grid below
        # int32 pixel indices: half the memory of the app's kept points, and room for a box's area.
        cols, rows = np.arange(x0, x1, s.stride, dtype=np.int32), np.arange(y0, y1, s.stride, dtype=np.int32)
        valid = (z > 0) & (z < s.max_range)
        if np.count_nonzero(valid) < s.min_cluster_points:
            return Unclustered(f"no depth in range in the box ({np.count_nonzero(valid)} of {z.size} samples within "
                               f"{s.max_range:g} m)")
        # No depth at the box's centre: the object itself is unmeasured (beyond the sensor's range,
        # dark or shiny), and whatever has depth around it is background.
        bw, bh = x1 - x0, y1 - y0
        central_cols = np.abs(cols - (x0 + x1) / 2) < bw / 4
        central_rows = np.abs(rows - (y0 + y1) / 2) < bh / 4
        if central_cols.any() and central_rows.any() and valid[np.ix_(central_rows, central_cols)].mean() < s.min_central_valid:
            return Unclustered("no depth at the box's centre (the object is out of range, dark or shiny)")
        i, j = np.nonzero(valid)  # row-major, as a boolean mask over the grid orders them
        u, v, z_valid = cols[j], rows[i], z[i, j]
        pts = back_project(cam.normalized_grid()[v, u], z_valid)  # rays undistorted where the camera has distortion
        keep = ground.height(pts) > s.floor_height
        pts, u, v = pts[keep], u[keep], v[keep]
        if len(pts) < s.min_cluster_points:
            return Unclustered(f"too few points above the floor ({len(pts)} < {s.min_cluster_points})")
        ids = None if instances is None else instances[v - oy, u - ox]
        return BoxPoints(pts, u, v, int(z.size), ids)

    def cluster(self, box: BoxPoints, detection: Detection, labels: np.ndarray | None = None) -> Cluster | Unclustered:
        """The object's cluster among the box's points, or why there is none; `labels`: the points'
        cluster_labels at this tolerance, where they were found elsewhere (another process)."""
        s = self.settings
        x0, y0, x1, y1 = detection.box
        pts, u, v = box.points, box.u, box.v
        if labels is None:
            labels = cluster_labels([pts], s.cluster_tolerance)[0]
        found = int(labels.max()) + 1
        if found == 0:
            return Unclustered(f"no cluster of {len(pts)} points at a {s.cluster_tolerance:g} m tolerance")
        # The box is tight on the object's visible part, so the object's cluster spans the box:
        # of the clusters whose pixel extent overlaps the box well, take the nearest (the wall
        # behind also spans the box; a thinner thing in front of the object does not).
        # Each cluster's pixel extent at once: its points grouped by label (noise, -1, first).
        order = np.argsort(labels, kind="stable")
        starts = np.searchsorted(labels[order], np.arange(found))
        cx0, cx1 = np.minimum.reduceat(u[order], starts), np.maximum.reduceat(u[order], starts) + s.stride
        cy0, cy1 = np.minimum.reduceat(v[order], starts), np.maximum.reduceat(v[order], starts) + s.stride
        inter = (np.maximum(0, np.minimum(cx1, x1) - np.maximum(cx0, x0))
                 * np.maximum(0, np.minimum(cy1, y1) - np.maximum(cy0, y0)))
        box_area = float((x1 - x0) * (y1 - y0))
        iou = inter / (box_area + (cx1 - cx0) * (cy1 - cy0) - inter)
        ranges = np.hypot(pts[order, 0], pts[order, 1])
        ends = np.append(starts[1:], len(labels))
        best, best_range = -1, np.inf
        for k in np.nonzero(iou >= s.min_box_iou)[0]:  # in label order, so the first of equal ranges wins
            distance = float(np.median(ranges[starts[k]:ends[k]]))
            if distance < best_range:
                best, best_range = int(k), distance
        if best < 0:
            return Unclustered(f"none of its {found} clusters spans the box (overlap below {s.min_box_iou:g})")
        chosen = labels == best
        members = pts[chosen]
        # Too few of the box's pixels: the object itself has no depth (e.g. beyond the Kinect's
        # range) and the cluster is something else that shows through.
        if len(members) < max(s.min_cluster_points, s.min_fill * box.samples):
            return Unclustered(f"its cluster covers too little of the box ({len(members)} of {box.samples} samples)")
        extent = members[:, :2].max(axis=0) - members[:, :2].min(axis=0)
        return Cluster(members.astype(np.float32), members.mean(axis=0), float(extent.max()), found,
                       majority_instance(box.instances[chosen]) if box.instances is not None else -1)


def majority_instance(ids: np.ndarray) -> int:
    """The true object most of a cluster's pixels show (0: the walls and floor; the lowest of a tie)."""
    values, counts = np.unique(ids, return_counts=True)
    return int(values[np.argmax(counts)]) if len(values) else -1


def fit_ground(points: np.ndarray, iterations: int = 64, tolerance: float = 0.03, seed: int = 0) -> Ground | None:
    """The floor among a frame's points (base frame): a RANSAC plane (seeded, so the same frame gives the
    same plane) that faces up within 60 degrees, lies at least 0.3 m below the camera, and holds the most
    points within `tolerance`, refined by least squares on them; None where no such plane holds a tenth
    of the points (no floor in view)."""
    if len(points) < 50:
        return None
    rng = np.random.default_rng(seed)
    triples = points[rng.integers(0, len(points), size=(iterations, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    ok = lengths > 1e-9
    normals = normals[ok] / lengths[ok, None]
    normals *= np.where(normals[:, 2] < 0, -1.0, 1.0)[:, None]  # facing up
    offsets = -np.einsum("ij,ij->i", normals, triples[ok, 0])
    facing_up = normals[:, 2] > np.cos(np.radians(60))
    # The plane's height at the base origin is -offset / n_z: at least 0.3 m below the camera (MOUNT_HEIGHT).
    below = np.zeros(len(normals), bool)
    below[facing_up] = MOUNT_HEIGHT + offsets[facing_up] / normals[facing_up, 2] > 0.3
    plausible = facing_up & below
    if not plausible.any():
        return None
    normals, offsets = normals[plausible], offsets[plausible]
    inliers = np.abs(points @ normals.T + offsets) < tolerance
    best = int(np.argmax(inliers.sum(axis=0)))
    chosen = points[inliers[:, best]]
    if len(chosen) < max(50, 0.1 * len(points)):
        return None
    centre = chosen.mean(axis=0)
    normal = np.linalg.svd(chosen - centre, full_matrices=False)[2][-1]
    normal = normal if normal[2] > 0 else -normal
    return Ground((float(normal[0]), float(normal[1]), float(normal[2])), float(-normal @ centre))


def cluster_labels(clouds: list[np.ndarray], tolerance: float) -> list[np.ndarray]:
    """Each cloud's Euclidean clusters (open3d's DBSCAN, 3 points at least): a label per point, -1 for
    none. Picklable, for a worker process (slam.live)."""
    return [np.asarray(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(c)).cluster_dbscan(eps=tolerance, min_points=3))
            for c in clouds]


@dataclass
class ObservationSettings:
    sigma_range_base: float = 0.05  # metres
    sigma_range_per_size: float = 0.25  # added per metre of the object's size
    sigma_lateral_base: float = 0.03  # metres across the line of sight
    sigma_lateral_per_size: float = 0.2
    # Ranges (from the base origin, metres) an RGB-D camera cannot have measured an object at: nearer
    # than its minimum depth (the camera itself is 0.10 m ahead of the base) or farther than any reads.
    # Such an observation comes from bad depth (a wrong depth scale, a finger on the lens), and one
    # at range ~0 leaves the landmark's bearing, and with it the back-end's system, indeterminate.
    min_range: float = 0.25
    max_range: float = 10.0


def plausible_range(obs: Observation, settings: ObservationSettings) -> bool:
    """Whether an observation's range is one the camera can have measured (and its numbers finite)."""
    values = (obs.range, obs.bearing, obs.sigma_range, obs.sigma_bearing)
    return bool(np.isfinite(values).all()) and settings.min_range <= obs.range <= settings.max_range


def observe(cluster: Cluster, detection_index: int, label: str, settings: ObservationSettings) -> Observation:
    """Range and bearing of the centroid from the base origin; larger objects get larger sigmas
    (their visible-surface centroid moves more with the viewpoint)."""
    x, y = float(cluster.centroid[0]), float(cluster.centroid[1])
    rng = float(np.hypot(x, y))
    sigma_r = settings.sigma_range_base + settings.sigma_range_per_size * cluster.size
    sigma_lat = settings.sigma_lateral_base + settings.sigma_lateral_per_size * cluster.size
    return Observation(detection_index, label, rng, float(np.arctan2(y, x)), sigma_r, float(np.arctan2(sigma_lat, max(rng, 0.1))))
