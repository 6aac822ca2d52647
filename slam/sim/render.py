"""Ray-cast RGB, depth and instance images of a world with open3d's RaycastingScene,
with Kinect-like depth noise."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from slam.geometry import base_to_camera_matrix, planar_to_matrix
from slam.sim.world import FLOOR_COLOUR, LABEL_COLOURS, WALL_COLOUR, World, object_mesh, room_mesh
from slam.types import Camera


@dataclass
class DepthNoise:
    """Kinect-like noise: axial sigma(z) = a + b (z - z0)^2 m, lateral jitter in pixels,
    no reading outside [min_range, max_range]."""

    axial_a: float = 0.0012
    axial_b: float = 0.0019
    axial_z0: float = 0.4
    lateral_px: float = 0.5
    min_range: float = 0.5
    max_range: float = 5.0


class Renderer:
    def __init__(self, world: World, camera: Camera, noise: DepthNoise | None = None) -> None:
        self.camera, self.noise = camera, noise or DepthNoise()
        self.scene = o3d.t.geometry.RaycastingScene()
        colours = [WALL_COLOUR]
        instance_of = [0]
        self.scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(room_mesh(world)))
        for obj in world.objects:
            self.scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(object_mesh(obj)))
            colours.append(LABEL_COLOURS[obj.label])
            instance_of.append(obj.id)
        # Index len(...) stands for "no hit" (open3d's INVALID_ID is mapped there).
        self.colour_of = np.array(colours + [(0, 0, 0)], dtype=np.float32)
        self.instance_of = np.array(instance_of + [0], dtype=np.uint16)
        u, v = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
        # Unnormalised ray directions with z = 1 in the camera: t_hit is then the z-depth.
        self.directions = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy,
                                    np.ones(u.shape)], axis=-1).reshape(-1, 3).astype(np.float32)
        self.row_index, self.col_index = v.astype(np.intp), u.astype(np.intp)
        self.light = np.array([0.3, 0.2, 0.93], np.float32)
        self.floor_colour = np.array(FLOOR_COLOUR, np.float32)

    def render(self, pose: np.ndarray, rng: np.random.Generator,
               colour: bool = True) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """RGB (H,W,3 uint8; None when colour is False), noisy depth in metres (H,W float32, 0 = none),
        instance ids (H,W uint16). The depth noise does not depend on `colour`."""
        cam = self.camera
        t_world_cam = (planar_to_matrix(pose)[0] @ base_to_camera_matrix()).astype(np.float32)
        rays = np.empty((len(self.directions), 6), np.float32)
        rays[:, :3] = t_world_cam[:3, 3]
        rays[:, 3:] = self.directions @ t_world_cam[:3, :3].T
        hit = self.scene.cast_rays(o3d.core.Tensor(rays))
        depth = hit["t_hit"].numpy()
        gid = np.minimum(hit["geometry_ids"].numpy(), len(self.instance_of) - 1).astype(np.intp)
        instances = self.instance_of[gid].reshape(cam.height, cam.width)
        noisy = self._noisy(depth.reshape(cam.height, cam.width), rng)
        if not colour:
            return None, noisy, instances
        normals = hit["primitive_normals"].numpy()
        colour = self.colour_of[gid] * (0.45 + 0.55 * np.abs(normals @ self.light))[:, None]
        # The floor is the room mesh's upward faces: give it its own colour and a tile pattern.
        floor = np.nonzero((gid == 0) & (normals[:, 2] > 0.9))[0]
        fx = rays[floor, 0] + rays[floor, 3] * depth[floor]
        fy = rays[floor, 1] + rays[floor, 4] * depth[floor]
        tiles = (np.floor(fx / 0.5) + np.floor(fy / 0.5)) % 2
        colour[floor] = self.floor_colour * (0.85 + 0.15 * tiles[:, None])
        rgb = colour.astype(np.uint8).reshape(cam.height, cam.width, 3)
        return rgb, noisy, instances

    def _noisy(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        n = self.noise
        h, w = depth.shape
        depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
        if n.lateral_px > 0:
            # Lateral noise: each pixel reads a neighbour's depth (edges fray as on a Kinect).
            dv = np.rint(rng.standard_normal((h, w), dtype=np.float32) * n.lateral_px).astype(np.intp)
            du = np.rint(rng.standard_normal((h, w), dtype=np.float32) * n.lateral_px).astype(np.intp)
            dv += self.row_index
            du += self.col_index
            np.clip(dv, 0, h - 1, out=dv)
            np.clip(du, 0, w - 1, out=du)
            depth = depth[dv, du]
        sigma = n.axial_a + n.axial_b * (depth - n.axial_z0) ** 2
        depth += rng.standard_normal(depth.shape, dtype=np.float32) * sigma
        depth[(depth < n.min_range) | (depth > n.max_range)] = 0.0
        return depth
