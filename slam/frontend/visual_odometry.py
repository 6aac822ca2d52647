"""RGB-D visual odometry (open3d's RGB-D odometry) for sequences without wheel odometry,
turned into planar base motion through the one camera mount.

A frame it cannot register (no depth, no image contrast, a result that is not finite, too few
constraints, a registration the depth does not confirm, or a jump no camera makes in one frame) is
a failure: the step is then no motion, flagged, so the back-end gives that frame a weak motion prior
instead of a confident "the camera stood still". A frame that is itself unusable (no depth, no
contrast) is skipped: the next one is registered against the last good one. A usable frame that
does not register (frames dropped, the camera moved too fast) starts the chain afresh."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np
import open3d as o3d

from slam.core.camera import Camera
from slam.core.geometry import base_to_camera_matrix


@dataclass
class VisualOdometrySettings:
    scale: float = 0.5  # images are resized by this factor first (speed)
    depth_min: float = 0.4
    depth_max: float = 4.0
    max_depth_diff: float = 0.07
    iterations: tuple[int, int, int] = (10, 5, 3)  # per pyramid level, fine to coarse
    # Failure checks (measured: consecutive simulated and real RealSense frames give a fitness of
    # 0.90-0.99 and an information eigenvalue in the thousands; a camera teleported 2 m, 0.18 and 220).
    min_valid_depth: float = 0.05  # share of pixels with depth in [depth_min, depth_max]
    min_contrast: float = 2.0  # standard deviation of the grey image (0-255): below, a black or blank image
    min_information: float = 1.0  # smallest eigenvalue of the registration's 6x6 information matrix
    min_fitness: float = 0.5  # share of the previous frame's points that land on the current depth (within max_depth_diff)
    max_step: float = 0.3  # metres of camera motion in one frame (9 m/s at 30 Hz)
    max_turn: float = 0.6  # radians of camera rotation in one frame


def planar_from_se3(t: np.ndarray) -> np.ndarray:
    """An SE(3) motion of the base to a planar (x, y, theta) motion."""
    return np.array([t[0, 3], t[1, 3], np.arctan2(t[1, 0], t[0, 0])])


@dataclass
class OdometryStep:
    """One frame's visual odometry: the base's planar motion since the previous frame, or, where it
    failed, no motion and why (`failure`)."""

    delta: np.ndarray
    failure: str | None = None


class RgbdOdometry:
    name = "visual (open3d RGB-D odometry)"

    def __init__(self, camera: Camera, settings: VisualOdometrySettings | None = None) -> None:
        self.settings = s = settings or VisualOdometrySettings()
        w, h = int(round(camera.width * s.scale)), int(round(camera.height * s.scale))
        self.size = (w, h)
        self.intrinsic = o3d.camera.PinholeCameraIntrinsic(w, h, camera.fx * s.scale, camera.fy * s.scale,
                                                           camera.cx * s.scale, camera.cy * s.scale)
        self.option = o3d.pipelines.odometry.OdometryOption(
            iteration_number_per_pyramid_level=o3d.utility.IntVector(list(s.iterations)),
            depth_diff_max=s.max_depth_diff, depth_min=s.depth_min, depth_max=s.depth_max)
        self.jacobian = o3d.pipelines.odometry.RGBDOdometryJacobianFromHybridTerm()
        self.mount = base_to_camera_matrix()
        # The last frame registered well (images and resized depth): the next one is registered against it.
        self.previous: tuple[o3d.geometry.RGBDImage, np.ndarray] | None = None
        self.frames = 0  # stepped so far
        # The camera's SE(3) pose in the world of the first base pose (the first frame taken as level,
        # at the mount's height): kept for the planarity check, which the planar motion cannot give.
        self.camera_pose = self.mount.copy()

    def settings_dict(self) -> dict:
        return {"name": "open3d-rgbd", **asdict(self.settings)}

    def _rgbd(self, rgb: np.ndarray, depth: np.ndarray) -> tuple[o3d.geometry.RGBDImage, np.ndarray]:
        rgb = cv2.resize(rgb, self.size, interpolation=cv2.INTER_AREA)
        depth = np.ascontiguousarray(cv2.resize(depth, self.size, interpolation=cv2.INTER_NEAREST), np.float32)
        image = o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.ascontiguousarray(rgb)), o3d.geometry.Image(depth),
            depth_scale=1.0, depth_trunc=self.settings.depth_max, convert_rgb_to_intensity=True)
        return image, depth

    def _unusable(self, rgb: np.ndarray, depth: np.ndarray) -> str | None:
        """Why a frame cannot be registered at all, or None."""
        s = self.settings
        valid = float(np.mean((depth >= s.depth_min) & (depth <= s.depth_max)))
        if valid < s.min_valid_depth:
            return f"no depth ({valid:.0%} of pixels in {s.depth_min:g}-{s.depth_max:g} m)"
        grey = cv2.cvtColor(cv2.resize(rgb, self.size, interpolation=cv2.INTER_AREA), cv2.COLOR_RGB2GRAY)
        if float(grey.std()) < s.min_contrast:
            return f"no image contrast (grey level sigma {float(grey.std()):.2g})"
        return None

    def fitness(self, previous_depth: np.ndarray, depth: np.ndarray, t_cur_prev: np.ndarray) -> float:
        """The share of the previous frame's points (every 2nd pixel) that, moved by the registration,
        land on the current frame's depth within max_depth_diff: a wrong registration puts them off it."""
        s, k = self.settings, self.intrinsic.intrinsic_matrix
        h, w = previous_depth.shape
        v, u = np.mgrid[0:h:2, 0:w:2]
        z = previous_depth[v, u]
        ok = (z >= s.depth_min) & (z <= s.depth_max)
        u, v, z = u[ok], v[ok], z[ok]
        pts = np.stack([(u - k[0, 2]) / k[0, 0] * z, (v - k[1, 2]) / k[1, 1] * z, z], axis=1)
        pts = pts @ t_cur_prev[:3, :3].T + t_cur_prev[:3, 3]
        front = pts[:, 2] > 1e-3
        pts = pts[front]
        uc = np.round(pts[:, 0] / pts[:, 2] * k[0, 0] + k[0, 2]).astype(int)
        vc = np.round(pts[:, 1] / pts[:, 2] * k[1, 1] + k[1, 2]).astype(int)
        inside = (uc >= 0) & (uc < w) & (vc >= 0) & (vc < h)
        seen = depth[vc[inside], uc[inside]]
        has = seen > 0
        if not has.any():
            return 0.0
        return float(np.mean(np.abs(seen[has] - pts[inside, 2][has]) < s.max_depth_diff))

    def step(self, rgb: np.ndarray, depth: np.ndarray) -> OdometryStep:
        """The base's planar motion since the previous frame (zero for the first frame). Where the
        odometry fails, zero with the reason (`failure`: each one is in the frame's record, and the
        run's metrics.json counts them in `visual_odometry`)."""
        s = self.settings
        first, self.frames = self.frames == 0, self.frames + 1
        reason = self._unusable(rgb, depth)
        if reason is not None:
            # The first frame has no motion to measure; a later one's is unknown, a good frame before it or not.
            return OdometryStep(np.zeros(3)) if first else self._failed(reason)
        current = self._rgbd(rgb, depth)
        previous = self.previous
        if previous is None:
            self.previous = current  # the first good frame starts the chain
            return OdometryStep(np.zeros(3)) if first else self._failed("no earlier frame to register against", current)
        ok, t_cur_prev, info = o3d.pipelines.odometry.compute_rgbd_odometry(
            previous[0], current[0], self.intrinsic, np.eye(4), self.jacobian, self.option)
        t_cur_prev = np.asarray(t_cur_prev)
        if not ok:
            return self._failed("not converged", current)
        if not np.isfinite(t_cur_prev).all():
            return self._failed("not finite", current)
        information = float(np.linalg.eigvalsh(np.asarray(info)).min())
        if information < s.min_information:
            return self._failed(f"too few constraints (information {information:.3g})", current)
        # open3d maps the previous frame's points into the current one; the camera's motion is its inverse.
        cam_motion = np.linalg.inv(t_cur_prev)
        step = float(np.linalg.norm(cam_motion[:3, 3]))
        turn = float(np.arccos(np.clip((np.trace(cam_motion[:3, :3]) - 1) / 2, -1, 1)))
        if step > s.max_step or turn > s.max_turn:
            return self._failed(f"jump ({step:.2f} m, {np.degrees(turn):.0f} deg in one frame)", current)
        fit = self.fitness(previous[1], current[1], t_cur_prev)
        if fit < s.min_fitness:
            return self._failed(f"depth does not confirm the registration (fitness {fit:.2f})", current)
        self.previous = current
        self.camera_pose = self.camera_pose @ cam_motion
        return OdometryStep(planar_from_se3(self.mount @ cam_motion @ np.linalg.inv(self.mount)))

    def _failed(self, reason: str, current: tuple[o3d.geometry.RGBDImage, np.ndarray] | None = None) -> OdometryStep:
        """A failed step. An unusable frame (`current` None) leaves the last good frame as the reference;
        a usable one that did not register becomes the reference, or every later frame would fail too."""
        if current is not None:
            self.previous = current
        return OdometryStep(np.zeros(3), reason)
