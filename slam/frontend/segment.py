"""Segmentation and observation: the depth inside a box to a point cloud in the base frame,
kd-tree Euclidean clustering (open3d), the object's cluster, its centroid, and the
(range, bearing) observation with sigmas set from the object's size."""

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


class Segmenter(Protocol):
    def segment(self, depth: np.ndarray, detection: Detection) -> Cluster | None: ...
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


@dataclass
class BoxPoints:
    """A box's depth as points in the base frame, before clustering: what segmentation makes of the
    depth that the cluster tolerance does not change (the app's live front-end keeps it per box)."""

    points: np.ndarray  # (N,3) float64, base frame
    u: np.ndarray  # (N,) int32 pixel column of each point
    v: np.ndarray  # (N,) int32 pixel row
    samples: int  # depth samples in the box, with a reading or not (what min_fill is a share of)


class EuclideanClusterSegmenter:
    """Euclidean clustering is DBSCAN with a neighbour radius over open3d's kd-tree; the object's
    cluster is the nearest one whose pixel extent matches the box.

    `segment` is `cluster(box_points(...))`: the first stage reads the depth, the second clusters,
    so a change of cluster tolerance re-runs only the second (slam.live)."""

    BOX_POINTS_SETTINGS = ("stride", "border_margin", "max_range", "floor_height", "min_central_valid", "min_cluster_points")

    def __init__(self, camera: Camera, settings: SegmentationSettings | None = None) -> None:
        self.camera = camera
        self.settings = settings or SegmentationSettings()

    def settings_dict(self) -> dict:
        return {"name": "euclidean", **asdict(self.settings)}

    def segment(self, depth: np.ndarray, detection: Detection) -> Cluster | None:
        points = self.box_points(depth, detection)
        return None if points is None else self.cluster(points, detection)

    def observable(self, detection: Detection) -> bool:
        """Whether the box may be observed at all (before its depth is read): a box cut by the image's
        left or right edge holds part of the object, whose centroid would sit off the object's centre."""
        s, (x0, _, x1, _) = self.settings, detection.box
        return not (s.border_margin >= 0 and (x0 <= s.border_margin or x1 >= self.camera.width - s.border_margin))

    def box_points(self, depth: np.ndarray, detection: Detection, origin: tuple[int, int] = (0, 0)) -> BoxPoints | None:
        """The box's depth samples (every `stride`-th pixel) as points, floor and far depth left out, or
        None where the box cannot be observed. `depth` is the image, or a window of it that holds the
        box, whose top-left pixel is `origin` (x, y)."""
        s, cam = self.settings, self.camera
        if not self.observable(detection):
            return None
        x0, y0, x1, y1 = detection.box
        ox, oy = origin
        z = depth[y0 - oy:y1 - oy:s.stride, x0 - ox:x1 - ox:s.stride]  # the pixels (v, u) of the grid below
        # int32 pixel indices: half the memory of the app's kept points, and room for a box's area.
        cols, rows = np.arange(x0, x1, s.stride, dtype=np.int32), np.arange(y0, y1, s.stride, dtype=np.int32)
        valid = (z > 0) & (z < s.max_range)
        if np.count_nonzero(valid) < s.min_cluster_points:
            return None
        # No depth at the box's centre: the object itself is unmeasured (beyond the sensor's range,
        # dark or shiny), and whatever has depth around it is background.
        bw, bh = x1 - x0, y1 - y0
        central_cols = np.abs(cols - (x0 + x1) / 2) < bw / 4
        central_rows = np.abs(rows - (y0 + y1) / 2) < bh / 4
        if central_cols.any() and central_rows.any() and valid[np.ix_(central_rows, central_cols)].mean() < s.min_central_valid:
            return None
        i, j = np.nonzero(valid)  # row-major, as a boolean mask over the grid orders them
        u, v, z_valid = cols[j], rows[i], z[i, j]
        pts = back_project(cam.normalized_grid()[v, u], z_valid)  # rays undistorted where the camera has distortion
        keep = pts[:, 2] > s.floor_height
        pts, u, v = pts[keep], u[keep], v[keep]
        if len(pts) < s.min_cluster_points:
            return None
        return BoxPoints(pts, u, v, int(z.size))

    def cluster(self, box: BoxPoints, detection: Detection, labels: np.ndarray | None = None) -> Cluster | None:
        """The object's cluster among the box's points, or None; `labels`: the points' cluster_labels at
        this tolerance, where they were found elsewhere (another process)."""
        s = self.settings
        x0, y0, x1, y1 = detection.box
        pts, u, v = box.points, box.u, box.v
        if labels is None:
            labels = cluster_labels([pts], s.cluster_tolerance)[0]
        found = int(labels.max()) + 1
        if found == 0:
            return None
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
            return None
        members = pts[labels == best]
        # Too few of the box's pixels: the object itself has no depth (e.g. beyond the Kinect's
        # range) and the cluster is something else that shows through.
        if len(members) < max(s.min_cluster_points, s.min_fill * box.samples):
            return None
        extent = members[:, :2].max(axis=0) - members[:, :2].min(axis=0)
        return Cluster(members.astype(np.float32), members.mean(axis=0), float(extent.max()), found)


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
