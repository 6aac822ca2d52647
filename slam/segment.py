"""Segmentation and observation: the depth inside a box to a point cloud in the base frame,
kd-tree Euclidean clustering (open3d), the object's cluster, its centroid, and the
(range, bearing) observation with sigmas set from the object's size."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Protocol

import numpy as np
import open3d as o3d

from slam.geometry import MOUNT_FORWARD, MOUNT_HEIGHT, R_BASE_CAM
from slam.types import Camera, Cluster, Detection, Observation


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


class EuclideanClusterSegmenter:
    """Euclidean clustering is DBSCAN with a neighbour radius over open3d's kd-tree; the object's
    cluster is the nearest one whose pixel extent matches the box."""

    def __init__(self, camera: Camera, settings: SegmentationSettings | None = None) -> None:
        self.camera = camera
        self.settings = settings or SegmentationSettings()

    def settings_dict(self) -> dict:
        return {"name": "euclidean", **asdict(self.settings)}

    def segment(self, depth: np.ndarray, detection: Detection) -> Cluster | None:
        s, cam = self.settings, self.camera
        x0, y0, x1, y1 = detection.box
        # A box cut by the image's left or right edge holds part of the object: its centroid
        # would sit off the object's centre, so it is not observed.
        if s.border_margin >= 0 and (x0 <= s.border_margin or x1 >= cam.width - s.border_margin):
            return None
        v, u = np.mgrid[y0:y1:s.stride, x0:x1:s.stride]
        z = depth[v, u]
        z_samples = z.size
        valid = (z > 0) & (z < s.max_range)
        if valid.sum() < s.min_cluster_points:
            return None
        # No depth at the box's centre: the object itself is unmeasured (beyond the sensor's range,
        # dark or shiny), and whatever has depth around it is background.
        bw, bh = x1 - x0, y1 - y0
        central = (np.abs(u - (x0 + x1) / 2) < bw / 4) & (np.abs(v - (y0 + y1) / 2) < bh / 4)
        if central.any() and valid[central].mean() < s.min_central_valid:
            return None
        u, v, z = u[valid], v[valid], z[valid]
        rays = cam.normalized_grid()[v, u]  # undistorted where the camera has distortion
        cam_pts = np.stack([rays[:, 0] * z, rays[:, 1] * z, z], axis=1)
        pts = cam_pts @ R_BASE_CAM.T + np.array([MOUNT_FORWARD, 0.0, MOUNT_HEIGHT])
        keep = pts[:, 2] > s.floor_height
        pts, u, v = pts[keep], u[keep], v[keep]
        if len(pts) < s.min_cluster_points:
            return None
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        labels = np.asarray(cloud.cluster_dbscan(eps=s.cluster_tolerance, min_points=3))
        found = labels.max() + 1
        if found == 0:
            return None
        # The box is tight on the object's visible part, so the object's cluster spans the box:
        # of the clusters whose pixel extent overlaps the box well, take the nearest (the wall
        # behind also spans the box; a thinner thing in front of the object does not).
        box_area = float((x1 - x0) * (y1 - y0))
        best, best_range = -1, np.inf
        for k in range(found):
            mine = labels == k
            cu, cv = u[mine], v[mine]
            cx0, cx1, cy0, cy1 = cu.min(), cu.max() + s.stride, cv.min(), cv.max() + s.stride
            inter = max(0, min(cx1, x1) - max(cx0, x0)) * max(0, min(cy1, y1) - max(cy0, y0))
            iou = inter / (box_area + (cx1 - cx0) * (cy1 - cy0) - inter)
            distance = float(np.median(np.hypot(pts[mine, 0], pts[mine, 1])))
            if iou >= s.min_box_iou and distance < best_range:
                best, best_range = k, distance
        if best < 0:
            return None
        members = pts[labels == best]
        # Too few of the box's pixels: the object itself has no depth (e.g. beyond the Kinect's
        # range) and the cluster is something else that shows through.
        if len(members) < max(s.min_cluster_points, s.min_fill * z_samples):
            return None
        extent = members[:, :2].max(axis=0) - members[:, :2].min(axis=0)
        return Cluster(members.astype(np.float32), members.mean(axis=0), float(extent.max()), int(found))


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
