"""The camera: pinhole intrinsics, distortion and image size, and the published TUM RGB-D intrinsics."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Camera:
    """Pinhole intrinsics (pixels) and the image size."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = ()

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def as_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> Camera:
        return cls(
            int(d["width"]), int(d["height"]), float(d["fx"]), float(d["fy"]), float(d["cx"]), float(d["cy"]),
            tuple(float(x) for x in d.get("distortion", ())),
        )

    def normalized_grid(self) -> np.ndarray:
        """(H,W,2) normalised image coordinates (x/z, y/z) of every pixel, undistorted when the
        camera has distortion (computed once per camera)."""
        key = (self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.distortion)
        grid = _GRIDS.get(key)
        if grid is None:
            import cv2

            u, v = np.meshgrid(np.arange(self.width, dtype=np.float64), np.arange(self.height, dtype=np.float64))
            if any(self.distortion):
                pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
                und = cv2.undistortPoints(pts, self.matrix, np.array(self.distortion, dtype=np.float64))
                grid = und.reshape(self.height, self.width, 2).astype(np.float32)
            else:
                grid = np.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy], axis=-1).astype(np.float32)
            _GRIDS[key] = grid
        return grid


_GRIDS: dict[tuple, np.ndarray] = {}

# TUM RGB-D published intrinsics (ROS default for fr3, whose images come undistorted).
FREIBURG1 = Camera(640, 480, 517.3, 516.5, 318.6, 255.3, (0.2624, -0.9531, -0.0054, 0.0026, 1.1633))
FREIBURG2 = Camera(640, 480, 520.9, 521.0, 325.1, 249.7, (0.2312, -0.7849, -0.0033, -0.0001, 0.9172))
FREIBURG3 = Camera(640, 480, 535.4, 539.2, 320.1, 247.6, ())
# The simulator renders an ideal pinhole with freiburg2's intrinsics.
SIMULATED = Camera(640, 480, 520.9, 521.0, 325.1, 249.7, ())
