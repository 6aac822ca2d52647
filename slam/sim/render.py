"""Ray-cast RGB, depth and instance images of a world with open3d's RaycastingScene,
with Kinect-like depth noise.

Two resolutions: the full render casts one ray per pixel (what `slamscope simulate` writes); a
render with `step` k > 1 casts one ray per k x k block of pixels, at the block's centre, and repeats
each block's reading over its pixels, about k^2 times cheaper (training sets need depth and
instance ids in bulk, not images to look at)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from slam.core.camera import Camera
from slam.core.geometry import base_to_camera_matrix, planar_to_matrix
from slam.sim.world import FLOOR_COLOUR, LABEL_COLOURS, WALL_COLOUR, World, object_mesh, room_mesh

# The segmenter reads every 3rd pixel of a box (SegmentationSettings.stride), so with a ray per
# 3 x 3 block each pixel it reads is a ray of its own, at most a pixel from where the full render
# casts it (tests/test_fast_render.py checks the observations' error keeps its distribution).
FAST_RENDER_STEP = 3
# A block render redraws the lateral noise only at a depth step above a + b z between neighbouring
# blocks (an occluding edge); a slanted or receding surface (the floor up to ~4 m) steps less.
BORDER_STEP_A, BORDER_STEP_B = 0.05, 0.05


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
    """`step` 1: a ray per pixel; k > 1: a ray per k x k block (see the module's docstring).
    `threads`: open3d's ray-casting threads (0: all cores; 1 where processes already fill them)."""

    def __init__(self, world: World, camera: Camera, noise: DepthNoise | None = None, step: int = 1,
                 threads: int = 0) -> None:
        if step < 1:
            raise ValueError(f"render step must be at least 1, found {step}")
        self.camera, self.noise = camera, noise or DepthNoise()
        self.step, self.threads = step, threads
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
        self.light = np.array([0.3, 0.2, 0.93], np.float32)
        self.floor_colour = np.array(FLOOR_COLOUR, np.float32)
        if step == 1:
            u, v = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
            # Each pixel's row and column, broadcast over the image.
            self._rows = np.arange(camera.height, dtype=np.intp)[:, None]
            self._cols = np.arange(camera.width, dtype=np.intp)[None, :]
        else:
            # Each block's ray goes through the centre of the block's pixels that lie in the image
            # (the last column and row of blocks may be cut by the image's edge).
            u, v = np.meshgrid(_block_centres(camera.width, step), _block_centres(camera.height, step))
        # Float64 pixel positions: the directions are computed in float64 and rounded once.
        self.pixel_u, self.pixel_v = u.astype(np.float64), v.astype(np.float64)
        self.directions = self._directions(self.pixel_u, self.pixel_v).reshape(-1, 3)
        # The directions are a grid: x depends on the column only, y on the row only, z is 1; _grid_rays
        # rotates the column's and the row's parts once each instead of every ray's.
        grid = self.directions.reshape(*self.pixel_u.shape, 3)
        self._grid = (grid[0, :, 0].copy(), grid[:, 0, 1].copy(), grid[0, 0, 2])
        self._pixel_directions: np.ndarray | None = None  # a ray per pixel, for visible_centroids
        # _shade's colours a channel at a time: each geometry's, then the floor's two tiles (parity 0
        # and 1), those as the uint8 values the per-pixel float32 product truncated to before.
        tiles = np.array([[0.0], [1.0]], np.float32)
        floor_tiles = (self.floor_colour * (0.85 + 0.15 * tiles)).astype(np.uint8)
        self._palette = [np.concatenate([self.colour_of[:, c], floor_tiles[:, c].astype(np.float32)]) for c in range(3)]

    def _directions(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        # Unnormalised ray directions with z = 1 in the camera: t_hit is then the z-depth.
        cam = self.camera
        return np.stack([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, np.ones(u.shape)],
                        axis=-1).astype(np.float32)

    def _rays(self, t_world_cam: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(N,6) float32 rays: the camera's origin and the directions rotated into the world.

        Each component is (d0 r0 + d1 r1) + d2 r2 in float32, the order and roundings of the float32
        matrix product this replaced (`directions @ R.T`, checked bit for bit on this repository's
        worlds and trajectories), without BLAS: its threads cost more than the product on a busy machine."""
        rot = t_world_cam[:3, :3]
        rays = np.empty((len(directions), 6), np.float32)
        rays[:, :3] = t_world_cam[:3, 3]
        for j in range(3):
            out = rays[:, 3 + j]
            np.multiply(directions[:, 0], rot[j, 0], out=out)
            out += directions[:, 1] * rot[j, 1]
            out += directions[:, 2] * rot[j, 2]
        return rays

    def _grid_rays(self, t_world_cam: np.ndarray) -> np.ndarray:
        """_rays(t_world_cam, self.directions), the same bits, from the grid's column and row parts: a
        whole image's rays in a few passes over memory."""
        (gu, gv, gz), rot, origin = self._grid, t_world_cam[:3, :3], t_world_cam[:3, 3]
        h, w = len(gv), len(gu)
        rays = np.empty((h, w * 6), np.float32)
        row = np.zeros((w, 6), np.float32)
        row[:, :3] = origin
        rays[:] = row.reshape(-1)  # the origins, copied a whole image row at a time
        rays = rays.reshape(-1, 6)
        plane = np.empty((h, w), np.float32)
        for j in range(3):
            np.add((gv * rot[j, 1])[:, None], (gu * rot[j, 0])[None, :], out=plane)  # d0 r0 + d1 r1
            plane += gz * rot[j, 2]
            rays[:, 3 + j] = plane.reshape(-1)
        return rays

    def _cast(self, rays: np.ndarray) -> dict[str, np.ndarray]:
        """open3d's hits of (N,6) float32 rays, as numpy arrays (t_hit, geometry_ids, primitive_normals, ...)."""
        # from_numpy shares the rays' memory (they stay alive through the call): no copy of 7 MB.
        hit = self.scene.cast_rays(o3d.core.Tensor.from_numpy(np.ascontiguousarray(rays)), nthreads=self.threads)
        return {k: v.numpy() for k, v in hit.items()}

    def render(self, pose: np.ndarray, rng: np.random.Generator, colour: bool = True,
               depth_scale: float | None = None) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        """RGB (H,W,3 uint8; None when colour is False), noisy depth in metres (H,W float32, 0 = none),
        instance ids (H,W uint16). The depth noise does not depend on `colour`. `depth_scale`:
        depth rounded to 1/depth_scale m, as a 16-bit depth image holds it."""
        t_world_cam = (planar_to_matrix(pose)[0] @ base_to_camera_matrix()).astype(np.float32)
        rays = self._grid_rays(t_world_cam)
        hit = self._cast(rays)
        depth = hit["t_hit"]
        # open3d's INVALID_ID (no hit) to the last index, in place: the array is this call's own.
        gid = np.minimum(hit["geometry_ids"], len(self.instance_of) - 1, out=hit["geometry_ids"])
        shape = self.pixel_u.shape
        instances = np.take(self.instance_of, gid).reshape(shape)
        if self.step == 1:
            noisy = self._noisy(depth.reshape(shape), rng)
        else:
            noisy = self._noisy_blocks(depth.reshape(shape), gid.reshape(shape), t_world_cam, rng)
        if depth_scale is not None:  # before upsampling: k^2 times fewer values to round
            noisy = (np.rint(noisy * depth_scale) / depth_scale).astype(np.float32)
        rgb = None
        if colour:
            rgb = self._shade(rays, depth, gid, hit["primitive_normals"]).reshape(*shape, 3)
        if self.step > 1:
            noisy, instances = self._upsample(noisy), self._upsample(instances)
            rgb = None if rgb is None else self._upsample(rgb)
        return rgb, noisy, instances

    def visible_centroids(self, pose: np.ndarray) -> dict[int, np.ndarray]:
        """Each object's visible part's true centroid (world x, y, z) at `pose`: the mean of the
        noise-free hits of a ray per pixel (whatever the step) on it, what an ideal segmenter of
        the full image averages; the truth that observations' errors are measured against. Every
        pixel: a coarser first pass misses thin parts (a monitor's foot) that move it by a cm."""
        cam = self.camera
        if self._pixel_directions is None:
            u, v = np.meshgrid(np.arange(cam.width, dtype=np.float64), np.arange(cam.height, dtype=np.float64))
            self._pixel_directions = self._directions(u, v).reshape(-1, 3)
        t_world_cam = (planar_to_matrix(pose)[0] @ base_to_camera_matrix()).astype(np.float32)
        rays = self._rays(t_world_cam, self._pixel_directions)
        hit = self._cast(rays)
        ids = self.instance_of[np.minimum(hit["geometry_ids"], len(self.instance_of) - 1)]
        on = np.flatnonzero(ids > 0)
        points = rays[on, :3] + rays[on, 3:] * hit["t_hit"][on, None]
        counts = np.bincount(ids[on], minlength=len(self.instance_of))
        sums = np.stack([np.bincount(ids[on], points[:, j], minlength=len(counts)) for j in range(3)], axis=1)
        return {int(k): sums[k] / counts[k] for k in np.flatnonzero(counts)}

    def _shade(self, rays: np.ndarray, depth: np.ndarray, gid: np.ndarray, normals: np.ndarray) -> np.ndarray:
        """(N,3) uint8 colours of the rays' hits: the object's colour times 0.45 + 0.55 |n . light|,
        truncated; the floor tiled in two shades of its own colour."""
        # n . light as (n0 l0 + n1 l1) + n2 l2 in float32: the matrix-vector product this replaced
        # rounded so (checked bit for bit), elementwise it needs no BLAS threads.
        light = self.light
        lit = normals[:, 0] * light[0]
        lit += normals[:, 1] * light[1]
        lit += normals[:, 2] * light[2]
        np.abs(lit, out=lit)
        lit *= np.float32(0.55)
        lit += np.float32(0.45)
        # The floor is the room mesh's upward faces: give it its own colour and a tile pattern.
        floor = np.flatnonzero((gid == 0) & (normals[:, 2] > 0.9))
        t = depth[floor]
        fx = rays[floor, 0] + rays[floor, 3] * t
        fy = rays[floor, 1] + rays[floor, 4] * t
        tiles = ((np.floor(fx / 0.5) + np.floor(fy / 0.5)) % 2).astype(np.intp)
        # A floor pixel takes its tile's colour from the palette's last two rows, at full light (the
        # uint8 colours times 1.0 truncate to themselves): one pass over the image for every pixel.
        index = gid.astype(np.intp)
        index[floor] = tiles + len(self.colour_of)
        lit[floor] = 1.0
        # The float32 products cast to uint8 (truncation, as astype did), a channel at a time: numpy
        # runs long loops over a channel where it would run one short loop per pixel over (N,3).
        colour = np.empty((len(gid), 3), np.uint8)
        for c in range(3):
            np.multiply(np.take(self._palette[c], index), lit, out=colour[:, c], casting="unsafe")
        return colour

    def _noisy(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        n = self.noise
        h, w = depth.shape
        if n.lateral_px > 0:
            # Lateral noise: each pixel reads a neighbour's depth (edges fray as on a Kinect), the
            # neighbour clipped to the image. Gathered by flat index from the raw hits, and the misses
            # (inf) zeroed after: the same values as zeroing first, one pass over the image fewer.
            dv = np.rint(rng.standard_normal((h, w), dtype=np.float32) * n.lateral_px).astype(np.intp)
            du = np.rint(rng.standard_normal((h, w), dtype=np.float32) * n.lateral_px).astype(np.intp)
            dv += self._rows
            np.clip(dv, 0, h - 1, out=dv)
            dv *= w
            du += self._cols
            np.clip(du, 0, w - 1, out=du)
            dv += du
            depth = np.take(depth.reshape(-1), dv)
        else:
            depth = depth.copy()  # the hits stay as they are: _shade reads them
        depth[~np.isfinite(depth)] = 0.0
        return self._axial(depth, rng)

    def _noisy_blocks(self, depth: np.ndarray, geometry: np.ndarray, t_world_cam: np.ndarray,
                      rng: np.random.Generator) -> np.ndarray:
        """The block render's noise, drawn as the full render's. The lateral jitter moves a reading
        by a pixel or two, less than a block, and changes it only where a block borders another
        surface: there (another geometry or a depth step among the 3 x 3 blocks around it) the
        jitter is drawn and the moved readings are cast again from the pixel they read; elsewhere a
        neighbouring pixel of the same surface reads what the block's centre reads, within the
        axial noise. The instance ids stay those of the blocks' centres, as the full render's stay
        noise-free."""
        n, cam = self.noise, self.camera
        depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)
        if n.lateral_px > 0:
            kernel = np.ones((3, 3), np.uint8)
            far = np.where(depth > 0, depth, 1e3)  # no hit: far beyond anything, so its border is a step
            step = cv2.dilate(far, kernel) - cv2.erode(far, kernel) > BORDER_STEP_A + BORDER_STEP_B * far
            g = geometry.astype(np.uint16)
            border = np.flatnonzero(step | (cv2.dilate(g, kernel) != cv2.erode(g, kernel)))
            dv, du = np.rint(rng.standard_normal((2, len(border)), dtype=np.float32) * n.lateral_px)
            pv, pu = self.pixel_v.flat[border], self.pixel_u.flat[border]
            v, u = np.clip(pv + dv, 0, cam.height - 1), np.clip(pu + du, 0, cam.width - 1)
            moved = (v != pv) | (u != pu)
            if moved.any():
                rays = self._rays(t_world_cam, self._directions(u[moved], v[moved]))
                t_hit = self.scene.cast_rays(o3d.core.Tensor(rays), nthreads=self.threads)["t_hit"].numpy()
                depth.flat[border[moved]] = np.where(np.isfinite(t_hit), t_hit, 0.0)
        return self._axial(depth, rng)

    def _axial(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        n = self.noise
        sigma = n.axial_a + n.axial_b * (depth - n.axial_z0) ** 2
        depth += rng.standard_normal(depth.shape, dtype=np.float32) * sigma
        depth[(depth < n.min_range) | (depth > n.max_range)] = 0.0
        return depth

    def _upsample(self, image: np.ndarray) -> np.ndarray:
        """A block image to the camera's size, each block's value over its pixels."""
        k, cam = self.step, self.camera
        return np.repeat(np.repeat(image, k, axis=0)[: cam.height], k, axis=1)[:, : cam.width]


def _block_centres(size: int, step: int) -> np.ndarray:
    start = np.arange(0, size, step)
    return (start + np.minimum(start + step, size) - 1) / 2.0
