"""The records every stage, the viewer, the exports and the tests share: a frame's detections, clusters,
observations and associations (FrameRecord), landmarks, the front-end's result and a solution."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np


def _rounded(v: float, digits: int, exact: bool) -> float:
    return v if exact else round(v, digits)


@dataclass
class Detection:
    """A detector's box in pixels (x0, y0, x1, y1; x1, y1 exclusive), label and confidence.

    `instance` is the simulated object's id when the detector knows it (-1: a false positive
    or a real detector)."""

    box: tuple[int, int, int, int]
    label: str
    score: float
    instance: int = -1

    def as_dict(self, exact: bool = False) -> dict:
        return {"box": list(self.box), "label": self.label, "score": _rounded(self.score, 4, exact), "instance": self.instance}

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
    # The true object most of its pixels show, on simulated sequences (0: the walls and floor; -1: unknown).
    instance: int = -1

    def summary(self, exact: bool = False) -> dict:
        out = {"centroid": [_rounded(float(v), 5, exact) for v in self.centroid], "size": _rounded(self.size, 4, exact),
               "points": len(self.points), "candidates": self.candidates}
        if self.instance >= 0:  # written only where known, so that real sequences' records stay as they were
            out["instance"] = self.instance
        return out


@dataclass
class Observation:
    """Range and bearing of an object's centroid in the base frame, with its sigmas."""

    detection: int  # index into the frame's detections
    label: str
    range: float
    bearing: float
    sigma_range: float
    sigma_bearing: float

    def as_dict(self, exact: bool = False) -> dict:
        return {k: (_rounded(v, 6, exact) if isinstance(v, float) else v) for k, v in asdict(self).items()}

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
                "distance": None if np.isnan(self.distance) else float(self.distance)}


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
    """What happened at one frame: the one record the viewer, exports and tests read. Its dictionary
    (`as_dict`, a front-end cache's and a run folder's frames.jsonl) keeps every number unrounded, so
    that a front-end read back from its cache solves exactly as the one just made."""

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
    # Why each detection without an observation has none (by detection index): no cluster and why, a
    # range no camera measures, a confidence below the live threshold.
    misses: dict[int, str] = field(default_factory=dict)

    def as_dict(self, exact: bool = False) -> dict:
        """What a run folder's records hold of it (6 decimals); `exact`: every float as it is (a front-end
        cache: what is loaded from it is what was computed)."""
        def vec(v: np.ndarray | None) -> list[float] | None:
            return None if v is None else [_rounded(float(x), 6, exact) for x in v]

        out = {
            "index": self.index,
            "stamp": self.stamp,
            "odometry": vec(self.odometry),
            "estimate": vec(self.estimate),
            "ground_truth": vec(self.ground_truth),
            "detections": [d.as_dict(exact) for d in self.detections],
            "clusters": [None if c is None else c.summary(exact) for c in self.clusters],
            "observations": [o.as_dict(exact) for o in self.observations],
            "associations": [a.as_dict() for a in self.associations],
            "landmarks": {str(k): vec(v) for k, v in self.landmarks.items()},
        }
        # Written only where there is one, so that wheel-odometry records stay as they were.
        if self.odometry_failure is not None:
            out["odometry_failure"] = self.odometry_failure
        if self.camera_pose is not None:
            out["camera_pose"] = vec(self.camera_pose)
        if self.misses:
            out["misses"] = {str(k): v for k, v in sorted(self.misses.items())}
        return out


@dataclass
class Repair:
    """What the back-end did about an indeterminate system: found while adding `frame`, near `variable`."""

    frame: int
    variable: str  # as gtsam names it: "x142" (a pose) or "l6" (a landmark)
    action: str

    def as_dict(self) -> dict:
        return asdict(self)

    @property
    def message(self) -> str:
        """The warning line it is reported with (as found, and in the run's warnings)."""
        return f"frame {self.frame}: the back-end found an indeterminate system near {self.variable}; {self.action}"


@dataclass
class FrontEnd:
    """The front-end's result for a whole sequence: one record per frame with detections,
    clusters and observations (no associations or estimates yet)."""

    records: list[FrameRecord]
    settings: dict
    key: str

    @property
    def odometry_source(self) -> str:
        return "visual (open3d RGB-D odometry)" if "visual_odometry" in self.settings else "wheel"


@dataclass
class Solution:
    records: list[FrameRecord]  # the front-end's records with associations and online estimates
    trajectory: np.ndarray  # (N,3) smoothed estimate after the last frame
    landmarks: list[Landmark]
    settings: dict = field(default_factory=dict)
    pose_covariances: np.ndarray | None = None  # (N,3,3) marginals of x, y, theta after the last frame
    repairs: list[Repair] = field(default_factory=list)  # what the back-end did about indeterminate systems

    @property
    def odometry(self) -> np.ndarray:
        return np.array([r.odometry for r in self.records])

    @property
    def stamps(self) -> np.ndarray:
        return np.array([r.stamp for r in self.records])
