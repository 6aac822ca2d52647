"""A run's map seen from any trajectory: its landmarks re-estimated from the observations it
associated, and a voxel-downsampled point cloud of its depth frames. Pure geometry; the map export
(app.exports.map) writes them."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from slam.backend.associate import observation_information
from slam.core.camera import Camera
from slam.core.errors import InputError
from slam.core.progress import SILENT, Progress
from slam.core.sequence import Sequence
from slam.core.types import FrameRecord, Landmark
from slam.frontend.segment import back_project


def reproject_landmarks(records: list[FrameRecord], poses: np.ndarray) -> list[Landmark]:
    """Each landmark re-estimated from the observations the run associated with it, seen from
    `poses` (one per record, nan where none): the weighted least-squares point, each
    observation's point weighted by its information (range sigma along the ray, bearing sigma
    across it). With the poses fixed this is the landmark's own maximum-likelihood position; its
    covariance is that of x, y given the poses (the observations' sigmas only), its observations and
    first frame those at frames with a pose, its height the mean of its clusters' (0 where none)."""
    info: dict[int, np.ndarray] = {}
    vec: dict[int, np.ndarray] = {}
    heights: dict[int, list[float]] = {}
    labels: dict[int, str] = {}
    counts: dict[int, int] = {}
    first: dict[int, int] = {}
    for r, pose in zip(records, poses, strict=True):
        if not np.isfinite(pose).all():
            continue
        for a in r.associations:
            o = r.observations[a.observation]
            point = o.point_in(pose)
            lam = observation_information(o, pose)
            info[a.landmark] = info.get(a.landmark, np.zeros((2, 2))) + lam
            vec[a.landmark] = vec.get(a.landmark, np.zeros(2)) + lam @ point
            labels.setdefault(a.landmark, o.label)
            first.setdefault(a.landmark, r.index)
            counts[a.landmark] = counts.get(a.landmark, 0) + 1
            cluster = r.clusters[o.detection] if o.detection < len(r.clusters) else None
            heights.setdefault(a.landmark, [])
            if cluster is not None:
                heights[a.landmark].append(float(cluster.centroid[2]))
    out = []
    for k in sorted(info):
        cov = np.linalg.inv(info[k])
        xy = cov @ vec[k]
        z = float(np.mean(heights[k])) if heights[k] else 0.0
        out.append(Landmark(k, labels[k], xy, cov, counts[k], first[k], z))
    return out


def depth_points(depth: np.ndarray, camera: Camera, pose: np.ndarray, stride: int = 2,
                 max_range: float = 4.5) -> tuple[np.ndarray, np.ndarray]:
    """A depth frame back-projected through the camera and the mount into the world at the planar base
    `pose`: points (M,3), and which of the strided pixels (flattened, row-major) they came from."""
    rays = camera.normalized_grid()[::stride, ::stride].reshape(-1, 2)
    z = depth[::stride, ::stride].reshape(-1).astype(np.float64)
    valid = (z > 0) & (z < max_range)
    base = back_project(rays[valid], z[valid])
    c, s = np.cos(pose[2]), np.sin(pose[2])
    world = np.column_stack([pose[0] + c * base[:, 0] - s * base[:, 1], pose[1] + s * base[:, 0] + c * base[:, 1],
                             base[:, 2]])
    return world, valid


def depth_cloud(sequence: Sequence, indices: list[int], poses: np.ndarray, voxel: float = 0.05, stride: int = 2,
                max_range: float = 4.5, progress: Progress = SILENT) -> o3d.geometry.PointCloud:
    """The depth frames `indices` back-projected through the camera and the mount from the planar
    base `poses` (one per index), coloured by their RGB, voxel-downsampled (voxel metres)."""
    camera = sequence.camera
    merged = o3d.geometry.PointCloud()
    batch: list[tuple[np.ndarray, np.ndarray]] = []

    def flush() -> None:
        nonlocal merged
        if not batch:
            return
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.concatenate([p for p, _ in batch])))
        cloud.colors = o3d.utility.Vector3dVector(np.concatenate([c for _, c in batch]))
        merged = (merged + cloud.voxel_down_sample(voxel)).voxel_down_sample(voxel)
        batch.clear()

    with progress.step("cloud", len(indices)) as advance:
        for i, pose in zip(indices, poses, strict=True):
            frame = sequence.frame(i)
            depth = frame.depth()
            if depth.shape != (camera.height, camera.width):
                raise InputError(f"{frame.source}: frame {i}'s depth is {depth.shape[1]}x{depth.shape[0]}, the camera's "
                                 f"{camera.width}x{camera.height}")
            world, valid = depth_points(depth, camera, pose, stride, max_range)
            colours = frame.rgb()[::stride, ::stride].reshape(-1, 3)[valid] / 255.0
            batch.append((world, colours))
            if len(batch) >= 10:
                flush()
            advance()
    flush()
    return merged


