"""The back-end: gtsam iSAM2 over Pose2 between factors (odometry), bearing-range factors
(landmarks) and a prior on the first pose, one update per frame."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from slam.types import Association, Observation


@dataclass
class BackendSettings:
    # Odometry between-factor sigmas grow with the motion they cover (per frame).
    odom_sigma_xy: float = 0.002  # metres
    odom_sigma_xy_per_m: float = 0.05
    odom_sigma_theta: float = 0.002  # radians
    odom_sigma_theta_per_rad: float = 0.05
    odom_sigma_theta_per_m: float = 0.03
    prior_sigma_xy: float = 0.01
    prior_sigma_theta: float = 0.005
    measurement_scale: float = 1.0  # multiplies every observation sigma
    robust: str = "huber"  # "none" or "huber" (a robust kernel on landmark factors)
    huber_k: float = 1.345
    relinearize_threshold: float = 0.01
    relinearize_skip: int = 1


def odometry_noise(s: BackendSettings, delta: np.ndarray) -> gtsam.noiseModel.Base:
    """Between-factor sigmas that grow with the motion the factor covers."""
    dist, turn = float(np.hypot(delta[0], delta[1])), abs(float(delta[2]))
    sxy = s.odom_sigma_xy + s.odom_sigma_xy_per_m * dist
    sth = s.odom_sigma_theta + s.odom_sigma_theta_per_rad * turn + s.odom_sigma_theta_per_m * dist
    return gtsam.noiseModel.Diagonal.Sigmas(np.array([sxy, sxy, sth]))


def measurement_noise(s: BackendSettings, obs: Observation) -> gtsam.noiseModel.Base:
    """Bearing-range sigmas from the observation, with the optional Huber kernel."""
    base = gtsam.noiseModel.Diagonal.Sigmas(s.measurement_scale * np.array([obs.sigma_bearing, obs.sigma_range]))
    if s.robust == "huber":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(s.huber_k), base)
    return base


class ISAM2Backend:
    def __init__(self, settings: BackendSettings | None = None) -> None:
        self.settings = s = settings or BackendSettings()
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(s.relinearize_threshold)
        params.relinearizeSkip = s.relinearize_skip
        self.isam = gtsam.ISAM2(params)
        self.frames = 0
        self.landmark_ids: list[int] = []

    def settings_dict(self) -> dict:
        return {"name": "isam2", **asdict(self.settings)}

    def _odometry_noise(self, delta: np.ndarray) -> gtsam.noiseModel.Base:
        return odometry_noise(self.settings, delta)

    def _measurement_noise(self, obs: Observation) -> gtsam.noiseModel.Base:
        return measurement_noise(self.settings, obs)

    def add_frame(self, delta: np.ndarray | None, guess: np.ndarray, observations: list[Observation],
                  associations: list[Association]) -> np.ndarray:
        """Add frame `self.frames`: its odometry delta from the previous frame (None for the first,
        which gets the prior at `guess`), its landmark observations; update; return its estimate."""
        i = self.frames
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        values.insert(X(i), gtsam.Pose2(*guess))
        if delta is None:
            s = self.settings
            prior = gtsam.noiseModel.Diagonal.Sigmas(np.array([s.prior_sigma_xy, s.prior_sigma_xy, s.prior_sigma_theta]))
            graph.add(gtsam.PriorFactorPose2(X(i), gtsam.Pose2(*guess), prior))
        else:
            graph.add(gtsam.BetweenFactorPose2(X(i - 1), X(i), gtsam.Pose2(*delta), self._odometry_noise(delta)))
        for assoc in associations:
            obs = observations[assoc.observation]
            if assoc.new:
                values.insert(L(assoc.landmark), gtsam.Point2(*obs.point_in(guess)))
                self.landmark_ids.append(assoc.landmark)
            graph.add(gtsam.BearingRangeFactor2D(X(i), L(assoc.landmark), gtsam.Rot2.fromAngle(obs.bearing),
                                                 obs.range, self._measurement_noise(obs)))
        self.isam.update(graph, values)
        self.frames += 1
        p = self.isam.calculateEstimatePose2(X(i))
        return np.array([p.x(), p.y(), p.theta()])

    def landmark_positions(self) -> np.ndarray:
        if not self.landmark_ids:
            return np.zeros((0, 2))
        return np.array([self.isam.calculateEstimatePoint2(L(k)) for k in self.landmark_ids])

    def landmark_covariances(self) -> np.ndarray:
        if not self.landmark_ids:
            return np.zeros((0, 2, 2))
        return np.array([self.isam.marginalCovariance(L(k)) for k in self.landmark_ids])

    def trajectory(self) -> np.ndarray:
        """The smoothed estimate of every pose so far, (frames, 3)."""
        values = self.isam.calculateEstimate()
        return np.array([[p.x(), p.y(), p.theta()] for p in (values.atPose2(X(i)) for i in range(self.frames))])

    def pose_covariances(self, step: int = 1) -> np.ndarray:
        """Marginal covariances (3x3, x y theta) of every `step`-th pose."""
        return np.array([self.isam.marginalCovariance(X(i)) for i in range(0, self.frames, step)])


def batch_solve(deltas: np.ndarray, first: np.ndarray, initial: np.ndarray, observations: list[list[Observation]],
                associations: list[list[Association]], landmark_guess: dict[int, np.ndarray],
                settings: BackendSettings | None = None, max_iterations: int = 20, relative_tolerance: float = 1e-3,
                covariances: bool = False) -> tuple[np.ndarray, dict[int, np.ndarray], dict[int, np.ndarray]]:
    """The same factor graph as ISAM2Backend, solved in one Levenberg-Marquardt batch from `initial`.

    deltas[i] is the odometry from frame i to i+1. Returns the poses (N,3), landmark positions and,
    when asked, landmark marginal covariances.
    """
    s = settings or BackendSettings()
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    prior = gtsam.noiseModel.Diagonal.Sigmas(np.array([s.prior_sigma_xy, s.prior_sigma_xy, s.prior_sigma_theta]))
    graph.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*first), prior))
    for i, p in enumerate(initial):
        values.insert(X(i), gtsam.Pose2(*p))
    for i, d in enumerate(deltas):
        graph.add(gtsam.BetweenFactorPose2(X(i), X(i + 1), gtsam.Pose2(*d), odometry_noise(s, d)))
    for k, p in landmark_guess.items():
        values.insert(L(k), gtsam.Point2(*p))
    for i, (obs, assocs) in enumerate(zip(observations, associations, strict=True)):
        for a in assocs:
            o = obs[a.observation]
            graph.add(gtsam.BearingRangeFactor2D(X(i), L(a.landmark), gtsam.Rot2.fromAngle(o.bearing), o.range,
                                                 measurement_noise(s, o)))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    # Live tuning wants the trajectory now: stopping at a 0.1 % error change (gtsam's default is 1e-5)
    # took a 4,600-frame re-solve from 15 iterations to 4 and moved its ATE by < 0.1 mm (measured).
    params.setRelativeErrorTol(relative_tolerance)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    poses = np.array([[q.x(), q.y(), q.theta()] for q in (result.atPose2(X(i)) for i in range(len(initial)))])
    covs: dict[int, np.ndarray] = {}
    if covariances and landmark_guess:
        marginals = gtsam.Marginals(graph, result)
        covs = {k: marginals.marginalCovariance(L(k)) for k in landmark_guess}
    return poses, {k: np.asarray(result.atPoint2(L(k))) for k in landmark_guess}, covs
