"""The batch back-end: a given trajectory (a previous solution's) says where each frame is; the
landmarks are the running means of their observed points while associating, and the whole graph is
solved in one Levenberg-Marquardt batch at the end (`batch_solve`)."""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from slam.backend.associate import observation_covariance
from slam.backend.base import AddedFrame, BackendResult
from slam.backend.calibration import (
    CALIBRATION,
    NO_CORRECTION,
    Surfaces,
    calibration_estimate,
    calibration_prior,
    surface_prior,
)
from slam.backend.factors import BackendSettings, FactorEntry, FactorLog, landmark_factor, motion_factor, settings_record
from slam.core.geometry import between
from slam.core.types import Association, FrameRecord, Observation, Repair


@dataclass
class BatchResult:
    poses: np.ndarray  # (N,3)
    landmarks: dict[int, np.ndarray]  # positions of the landmarks still observed
    covariances: dict[int, np.ndarray]  # when asked for
    repairs: list[Repair]
    calibration: dict | None = None  # with self-calibration: what it solved for (calibration_estimate)


def batch_solve(deltas: np.ndarray, first: np.ndarray, initial: np.ndarray, observations: list[list[Observation]],
                associations: list[list[Association]], landmark_guess: dict[int, np.ndarray],
                settings: BackendSettings | None = None, max_iterations: int = 20, relative_tolerance: float = 1e-3,
                covariances: bool = False, weak: np.ndarray | None = None) -> BatchResult:
    """The same factor graph as ISAM2Backend, solved in one Levenberg-Marquardt batch from `initial`.

    deltas[i] is the odometry from frame i to i+1, weak[i] whether it failed (a weak prior instead).
    Returns the poses (N,3), landmark positions and, when asked, landmark marginal covariances; a
    landmark whose observations a repair dropped has none.
    """
    s = settings or BackendSettings()
    log = FactorLog(s)
    prior = gtsam.noiseModel.Diagonal.Sigmas(np.array([s.prior_sigma_xy, s.prior_sigma_xy, s.prior_sigma_theta]))
    log.entries.append(FactorEntry(0, None, gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*first), prior)))
    values = gtsam.Values()
    for i, p in enumerate(initial):
        values.insert(X(i), gtsam.Pose2(*p))
    for i, d in enumerate(deltas):
        bad = not np.isfinite(d).all()
        d = np.zeros(3) if bad else d
        log.entries.append(FactorEntry(i + 1, None, motion_factor(s, i + 1, d, bad or bool(weak is not None and weak[i])), d))
    if s.self_calibrate:  # the calibration variable, from no correction (slam.backend.calibration)
        log.entries.append(FactorEntry(0, None, calibration_prior(s.calibration_sigma)))
        values.insert(CALIBRATION, gtsam.Point2(*NO_CORRECTION))
    surfaces = _landmark_entries(log, values, observations, associations)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    # Live tuning wants the trajectory now: stopping at a 0.1 % error change (gtsam's default is 1e-5)
    # took a 4,600-frame re-solve from 15 iterations to 4 and moved its ATE by < 0.1 mm (measured).
    params.setRelativeErrorTol(relative_tolerance)
    kept = dict(landmark_guess)
    for k, p in kept.items():
        values.insert(L(k), gtsam.Point2(*p))
    while True:
        graph = log.graph()
        try:
            optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
            result = optimizer.optimize()
            if optimizer.iterations() > 0 or graph.error(values) <= params.getAbsoluteErrorTol():
                break
            # No step taken: LM hides an indeterminate system (it damps ever harder, gives up and returns
            # the start), so eliminate once here to have gtsam name the variable.
            graph.linearize(values).eliminateMultifrontal()
            break  # determinate after all: there was simply no better point
        except RuntimeError as error:
            log.repair(error)
            for k in set(kept) - log.landmarks():  # a landmark left without factors is no longer solved for
                del kept[k]
                values.erase(L(k))
    poses = np.array([[q.x(), q.y(), q.theta()] for q in (result.atPose2(X(i)) for i in range(len(initial)))])
    covs, calibration = _marginals(graph, result, kept if covariances else {}, s, surfaces)
    return BatchResult(poses, {k: np.asarray(result.atPoint2(L(k))) for k in kept}, covs, log.repairs, calibration)


def _landmark_entries(log: FactorLog, values: gtsam.Values, observations: list[list[Observation]],
                      associations: list[list[Association]]) -> Surfaces | None:
    """Every association's landmark factor into `log`; with the surface offsets (slam.backend.calibration)
    each class's variable (from 0, into `values`) and prior where it is first observed, and their keys."""
    s = log.settings
    surfaces = Surfaces() if s.self_calibrate and s.calibration_surface else None
    for i, (obs, assocs) in enumerate(zip(observations, associations, strict=True)):
        for a in assocs:
            surface = None
            if surfaces is not None:
                surface, first = surfaces.key(obs[a.observation].label)
                if first:
                    log.entries.append(FactorEntry(0, None, surface_prior(surface, s.calibration_surface_sigma)))
                    values.insert(surface, np.zeros(1))
            log.entries.append(FactorEntry(i, a.landmark, landmark_factor(s, i, obs[a.observation], a.landmark, surface)))
    return surfaces


def _marginals(graph: gtsam.NonlinearFactorGraph, result: gtsam.Values, landmarks: dict[int, np.ndarray],
               s: BackendSettings, surfaces: Surfaces | None = None) -> tuple[dict[int, np.ndarray], dict | None]:
    """The marginal covariances of `landmarks`, and with self-calibration what it solved for (its test
    needs the calibration's marginal): one factorisation for both, none where neither is asked."""
    if not landmarks and not s.self_calibrate:
        return {}, None
    marginals = gtsam.Marginals(graph, result)
    covs = {k: marginals.marginalCovariance(L(k)) for k in landmarks}
    calibration = None
    if s.self_calibrate:
        calibration = calibration_estimate(result.atPoint2(CALIBRATION), marginals.marginalCovariance(CALIBRATION),
                                           s.calibration_significance, s.calibration_tolerance,
                                           None if surfaces is None else surfaces.offsets(result.atVector))
    return covs, calibration


class BatchBackend:
    """The batch `Backend` seeded with a trajectory: frame i is associated and added at poses[i];
    each landmark is the running mean of its observed points in the world while associating (for
    gating, with the covariance of that mean: the sum of the observations' covariances / n^2); at
    the end the whole graph is solved in one batch from `poses` and those means (`batch_solve`).
    No estimate comes before the end, and repairs happen there (none drops an association as it
    is added). `covariances`: landmark marginals at the end (else none)."""

    def __init__(self, poses: np.ndarray, settings: BackendSettings | None = None, covariances: bool = False) -> None:
        self.poses = poses
        self.settings = settings or BackendSettings()
        self.covariances = covariances
        self.ids: list[int] = []  # in the order made, one row of the sums each
        self._row: dict[int, int] = {}
        self._sums, self._counts, self._cov_sums = np.zeros((64, 2)), np.zeros(64), np.zeros((64, 2, 2))
        self._covariance_frames = 0  # the frames summed into _cov_sums (only when covariances are asked for)
        self._odometry: list[np.ndarray] = []
        self._weak: list[bool] = []
        self._observations: list[list[Observation]] = []
        self._associations: list[list[Association]] = []
        self.calibration: dict | None = None  # what self-calibration solved for, after finish

    def settings_dict(self) -> dict:
        """The settings as the run records them, with self-calibration the calibration it solved for."""
        record = {"name": "batch-lm", **settings_record(self.settings)}
        return record if self.calibration is None else {**record, "calibration_estimate": self.calibration}

    def predict(self, record: FrameRecord) -> np.ndarray:
        """The seed trajectory's pose of the next frame."""
        return self.poses[len(self._odometry)]

    def add(self, record: FrameRecord, pose: np.ndarray, associations: list[Association]) -> AddedFrame:
        """Add the observed points to their landmarks' sums and keep the frame for the batch."""
        for a in associations:
            if a.new:
                if len(self._row) == len(self._counts):
                    self._sums = np.vstack([self._sums, np.zeros_like(self._sums)])
                    self._counts = np.concatenate([self._counts, np.zeros_like(self._counts)])
                    self._cov_sums = np.concatenate([self._cov_sums, np.zeros_like(self._cov_sums)])
                self._row[a.landmark] = len(self._row)
                self.ids.append(a.landmark)
            j = self._row[a.landmark]
            self._sums[j] += record.observations[a.observation].point_in(pose)
            self._counts[j] += 1
        self._odometry.append(record.odometry)
        self._weak.append(record.odometry_failure is not None)
        self._observations.append(record.observations)
        self._associations.append(associations)
        return AddedFrame(None)

    def landmarks(self) -> tuple[list[int], np.ndarray]:
        n = len(self.ids)
        return list(self.ids), self._sums[:n] / self._counts[:n, None]

    def landmark_covariances(self) -> np.ndarray:
        """Each running mean's covariance, summing the frames added since the last call (only gating
        asks, so a solve without it never computes them)."""
        scale2 = self.settings.measurement_scale ** 2
        for i in range(self._covariance_frames, len(self._odometry)):
            pose, observations = self.poses[i], self._observations[i]
            for a in self._associations[i]:
                self._cov_sums[self._row[a.landmark]] += scale2 * observation_covariance(observations[a.observation], pose)
        self._covariance_frames = len(self._odometry)
        n = len(self.ids)
        return self._cov_sums[:n] / (self._counts[:n] ** 2)[:, None, None]

    def finish(self) -> BackendResult:
        """The batch solve of every frame added, from the seed trajectory and the running means."""
        if len(self._odometry) != len(self.poses):
            raise ValueError(f"{len(self._odometry)} frames added to a batch seeded with {len(self.poses)} poses")
        odometry = np.array(self._odometry)
        guess = {k: self._sums[self._row[k]] / self._counts[self._row[k]] for k in self.ids}
        batch = batch_solve(between(odometry[:-1], odometry[1:]), odometry[0], self.poses, self._observations,
                            self._associations, guess, self.settings, covariances=self.covariances,
                            weak=np.array(self._weak[1:], dtype=bool))
        self.calibration = batch.calibration
        return BackendResult(batch.poses, batch.landmarks, batch.covariances, batch.repairs)
