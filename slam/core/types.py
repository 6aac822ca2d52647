"""Plain data types shared by every stage, the viewer, the exports and the tests."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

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


@dataclass
class Detection:
    """A detector's box in pixels (x0, y0, x1, y1; x1, y1 exclusive), label and confidence.

    `instance` is the simulated object's id when the detector knows it (-1: a false positive
    or a real detector)."""

    box: tuple[int, int, int, int]
    label: str
    score: float
    instance: int = -1

    def as_dict(self) -> dict:
        return {"box": list(self.box), "label": self.label, "score": round(self.score, 4), "instance": self.instance}

    @classmethod
    def from_dict(cls, d: dict) -> Detection:
        return cls(tuple(int(v) for v in d["box"]), d["label"], float(d["score"]), int(d.get("instance", -1)))


@dataclass
class Cluster:
    """The object's cluster of points, in the base frame (metres)."""

    points: np.ndarray  # (M,3) float32
    centroid: np.ndarray  # (3,)
    size: float  # largest horizontal extent, metres
    candidates: int  # how many clusters the box held

    def summary(self) -> dict:
        return {"centroid": [round(float(v), 5) for v in self.centroid], "size": round(self.size, 4),
                "points": len(self.points), "candidates": self.candidates}


@dataclass
class Observation:
    """Range and bearing of an object's centroid in the base frame, with its sigmas."""

    detection: int  # index into the frame's detections
    label: str
    range: float
    bearing: float
    sigma_range: float
    sigma_bearing: float

    def as_dict(self) -> dict:
        return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict) -> Observation:
        return cls(int(d["detection"]), d["label"], float(d["range"]), float(d["bearing"]),
                   float(d["sigma_range"]), float(d["sigma_bearing"]))

    def point_in(self, pose: np.ndarray) -> np.ndarray:
        """The observed point in the world, seen from planar pose (x, y, theta)."""
        a = pose[2] + self.bearing
        return np.array([pose[0] + self.range * np.cos(a), pose[1] + self.range * np.sin(a)])


@dataclass
class Association:
    """What the associator decided for one observation."""

    observation: int
    landmark: int
    new: bool
    distance: float  # to the matched landmark (metres, or Mahalanobis), nan for a new one

    def as_dict(self) -> dict:
        return {"observation": self.observation, "landmark": self.landmark, "new": self.new,
                "distance": None if np.isnan(self.distance) else round(self.distance, 5)}


@dataclass
class Landmark:
    """One landmark: the one record the solution, the run folder (landmarks.json), the map export and the
    app read; the associator matches against a column view of these (slam.associate.LandmarkMap)."""

    id: int
    label: str
    position: np.ndarray  # (2,) x, y in the world (the solution's estimate, or re-estimated along a trajectory)
    covariance: np.ndarray  # (2,2) of x, y (nan where the back-end gave none)
    observations: int  # how many observations it holds
    first_frame: int  # the frame of its first observation
    height: float | None = None  # mean height of its clusters, where computed (the map export)

    def as_dict(self) -> dict:
        """What a run's landmarks.json holds of it."""
        return {"id": self.id, "label": self.label, "position": [round(float(v), 6) for v in self.position],
                "covariance": [[round(float(v), 9) for v in row] for row in self.covariance],
                "observations": self.observations, "first_frame": self.first_frame}

    @classmethod
    def from_dict(cls, d: dict) -> Landmark:
        """The inverse of as_dict (KeyError, TypeError or ValueError where `d` is not one)."""
        position, covariance = np.array(d["position"], dtype=float), np.array(d["covariance"], dtype=float)
        if position.shape != (2,) or covariance.shape != (2, 2):
            raise ValueError("expected a position (x, y) and a 2x2 covariance")
        return cls(int(d["id"]), str(d["label"]), position, covariance, int(d["observations"]), int(d["first_frame"]))


@dataclass
class FrameRecord:
    """What happened at one frame: the one record the viewer, exports and tests read."""

    index: int
    stamp: float
    odometry: np.ndarray  # planar (x, y, theta) from the odometry source
    detections: list[Detection]
    clusters: list[Cluster | None]  # one per detection
    observations: list[Observation]
    associations: list[Association] = field(default_factory=list)
    # The back-end's pose estimate: iSAM2's right after this frame's update (solve), or the batch's (resolve).
    estimate: np.ndarray | None = None
    ground_truth: np.ndarray | None = None
    # Positions (x, y) of the landmarks observed in this frame, as of the same estimate.
    landmarks: dict[int, np.ndarray] = field(default_factory=dict)
    # Visual odometry only: why it failed here (the back-end then gives this frame a weak motion
    # prior), and the camera's SE(3) pose (x y z qx qy qz qw, optical frame) for the planarity check.
    odometry_failure: str | None = None
    camera_pose: np.ndarray | None = None

    def as_dict(self) -> dict:
        def vec(v: np.ndarray | None) -> list[float] | None:
            return None if v is None else [round(float(x), 6) for x in v]

        out = {
            "index": self.index,
            "stamp": self.stamp,
            "odometry": vec(self.odometry),
            "estimate": vec(self.estimate),
            "ground_truth": vec(self.ground_truth),
            "detections": [d.as_dict() for d in self.detections],
            "clusters": [None if c is None else c.summary() for c in self.clusters],
            "observations": [o.as_dict() for o in self.observations],
            "associations": [a.as_dict() for a in self.associations],
            "landmarks": {str(k): vec(v) for k, v in self.landmarks.items()},
        }
        # Written only where there is one, so that wheel-odometry records stay as they were.
        if self.odometry_failure is not None:
            out["odometry_failure"] = self.odometry_failure
        if self.camera_pose is not None:
            out["camera_pose"] = vec(self.camera_pose)
        return out
