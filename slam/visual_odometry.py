"""RGB-D visual odometry (open3d's RGB-D odometry) for sequences without wheel odometry,
turned into planar base motion through the one camera mount."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import cv2
import numpy as np
import open3d as o3d

from slam.geometry import base_to_camera_matrix
from slam.types import Camera


@dataclass
class VisualOdometrySettings:
    scale: float = 0.5  # images are resized by this factor first (speed)
    depth_min: float = 0.4
    depth_max: float = 4.0
    max_depth_diff: float = 0.07
    iterations: tuple[int, int, int] = (10, 5, 3)  # per pyramid level, fine to coarse


def planar_from_se3(t: np.ndarray) -> np.ndarray:
    """An SE(3) motion of the base to a planar (x, y, theta) motion."""
    return np.array([t[0, 3], t[1, 3], np.arctan2(t[1, 0], t[0, 0])])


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
        self.previous: o3d.geometry.RGBDImage | None = None
        self.failures = 0

    def settings_dict(self) -> dict:
        return {"name": "open3d-rgbd", **asdict(self.settings)}

    def _rgbd(self, rgb: np.ndarray, depth: np.ndarray) -> o3d.geometry.RGBDImage:
        rgb = cv2.resize(rgb, self.size, interpolation=cv2.INTER_AREA)
        depth = cv2.resize(depth, self.size, interpolation=cv2.INTER_NEAREST)
        return o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.ascontiguousarray(rgb)), o3d.geometry.Image(np.ascontiguousarray(depth, np.float32)),
            depth_scale=1.0, depth_trunc=self.settings.depth_max, convert_rgb_to_intensity=True)

    def step(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """The base's planar motion since the previous frame (zero for the first frame, and when the
        odometry fails, which is counted in `failures`)."""
        current = self._rgbd(rgb, depth)
        previous, self.previous = self.previous, current
        if previous is None:
            return np.zeros(3)
        ok, t_cur_prev, _ = o3d.pipelines.odometry.compute_rgbd_odometry(
            previous, current, self.intrinsic, np.eye(4), self.jacobian, self.option)
        if not ok:
            self.failures += 1
            return np.zeros(3)
        # open3d maps the previous frame's points into the current one; the camera's motion is its inverse.
        cam_motion = np.linalg.inv(t_cur_prev)
        return planar_from_se3(self.mount @ cam_motion @ np.linalg.inv(self.mount))
