"""The incremental back-end: gtsam iSAM2, one update per frame; a frame is associated at the odometry's
prediction from the last estimate, against iSAM2's landmark estimates (the full `solve`, what
`slamscope run` writes)."""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from slam.backend.base import AddedFrame, BackendResult
from slam.backend.calibration import (
    CALIBRATION,
    CALIBRATION_RELINEARIZE_SKIP,
    NO_CORRECTION,
    calibration_estimate,
    calibration_prior,
)
from slam.backend.factors import BackendSettings, FactorEntry, FactorLog, landmark_factor, motion_factor, settings_record
from slam.core.geometry import between, compose
from slam.core.types import Association, FrameRecord, Observation, Repair


def _value(values: gtsam.Values, key: int) -> gtsam.Pose2 | np.ndarray:
    return values.atPose2(key) if gtsam.Symbol(key).chr() == ord("x") else values.atPoint2(key)


class ISAM2Backend:
    """The incremental `Backend`, and beneath it the plain per-frame interface (`add_frame`)."""

    def __init__(self, settings: BackendSettings | None = None) -> None:
        self.settings = s = settings or BackendSettings()
        self.params = gtsam.ISAM2Params()
        self.params.setRelinearizeThreshold(s.relinearize_threshold)
        skip = max(s.relinearize_skip, CALIBRATION_RELINEARIZE_SKIP) if s.self_calibrate else s.relinearize_skip
        self.params.relinearizeSkip = skip
        self.isam = gtsam.ISAM2(self.params)
        self.frames = 0
        self.landmark_ids: list[int] = []
        self.log = FactorLog(s)
        self._guesses = gtsam.Values()  # every variable's initial value, for a rebuild after a repair
        self._last = np.zeros(3)
        self._odometry: np.ndarray | None = None  # the last frame's, for the next one's motion
        self._delta: np.ndarray | None = None  # predict's motion to the frame, for add
        # After each add_frame: the landmarks of that frame's associations whose factors a repair
        # dropped, and every landmark a repair has left without factors (gone from the map).
        self.dropped: set[int] = set()
        self.removed: set[int] = set()

    @property
    def repairs(self) -> list[Repair]:
        return self.log.repairs

    def settings_dict(self) -> dict:
        """The settings as the run records them, with self-calibration the calibration it solved for."""
        record = {"name": "isam2", **settings_record(self.settings)}
        if self.settings.self_calibrate and self.frames:
            values = gtsam.Values()
            values.insert(CALIBRATION, self.isam.calculateEstimatePoint2(CALIBRATION))
            record["calibration_estimate"] = calibration_estimate(values)
        return record

    def add_frame(self, delta: np.ndarray | None, guess: np.ndarray, observations: list[Observation],
                  associations: list[Association], weak: bool = False) -> np.ndarray:
        """Add frame `self.frames`: its odometry delta from the previous frame (None for the first,
        which gets the prior at `guess`; `weak`: the odometry failed, a weak prior instead), its
        landmark observations; update; return its estimate."""
        i, s = self.frames, self.settings
        self.dropped = set()
        if delta is not None and not np.isfinite(delta).all():
            delta, weak = np.zeros(3), True  # a motion that is not a number says nothing: no motion, weakly
        if not np.isfinite(guess).all():
            guess = self._last
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        values.insert(X(i), gtsam.Pose2(*guess))
        if delta is None:
            prior = gtsam.noiseModel.Diagonal.Sigmas(np.array([s.prior_sigma_xy, s.prior_sigma_xy, s.prior_sigma_theta]))
            entry = FactorEntry(i, None, gtsam.PriorFactorPose2(X(i), gtsam.Pose2(*guess), prior))
        else:
            entry = FactorEntry(i, None, motion_factor(s, i, delta, weak), np.asarray(delta, float))
        new = [entry]
        if delta is None and s.self_calibrate:  # the calibration variable comes with the first pose
            values.insert(CALIBRATION, gtsam.Point2(*NO_CORRECTION))
            new.append(FactorEntry(i, None, calibration_prior(s.calibration_sigma)))
        for assoc in associations:
            obs = observations[assoc.observation]
            if assoc.new:
                values.insert(L(assoc.landmark), gtsam.Point2(*obs.point_in(guess)))
                self.landmark_ids.append(assoc.landmark)
            new.append(FactorEntry(i, assoc.landmark, landmark_factor(s, i, obs, assoc.landmark)))
        for e in new:
            graph.add(e.factor)
        self._guesses.insert(values)
        self.log.entries += new
        try:
            self.isam.update(graph, values)
        except RuntimeError as error:
            self._repair(error, i, associations)
        self.frames += 1
        p = self.isam.calculateEstimatePose2(X(i))
        self._last = np.array([p.x(), p.y(), p.theta()])
        return self._last

    def predict(self, record: FrameRecord) -> np.ndarray:
        """The first frame: its odometry; any other: the last estimate moved by the odometry's motion."""
        if self._odometry is None:
            self._delta = None
            return record.odometry
        self._delta = between(self._odometry, record.odometry)[0]
        return compose(self._last, self._delta)[0]

    def add(self, record: FrameRecord, pose: np.ndarray, associations: list[Association]) -> AddedFrame:
        """add_frame with predict's motion and `pose` (predict's) as the guess."""
        removed = set(self.removed)
        estimate = self.add_frame(self._delta, pose, record.observations, associations,
                                  weak=record.odometry_failure is not None)
        self._odometry = record.odometry
        return AddedFrame(estimate, set(self.dropped), self.removed - removed)

    def landmarks(self) -> tuple[list[int], np.ndarray]:
        """iSAM2's current estimate of every landmark still in the graph."""
        return list(self.landmark_ids), self.landmark_positions()

    def finish(self) -> BackendResult:
        """The smoothed trajectory, landmarks with their marginal covariances, every pose's marginals."""
        ids = self.landmark_ids
        return BackendResult(self.trajectory(), dict(zip(ids, self.landmark_positions(), strict=True)),
                             dict(zip(ids, self.landmark_covariances(), strict=True)), self.repairs,
                             self.pose_covariances())

    def _repair(self, error: RuntimeError, frame: int, associations: list[Association]) -> None:
        """After a failed update iSAM2's state is unusable (the factors went in, the elimination did
        not), so the repaired graph is solved afresh, from the last linearisation point."""
        try:
            start = gtsam.Values(self.isam.getLinearizationPoint())  # a copy: the old iSAM2 is about to go
        except RuntimeError:
            start = self._guesses
        while True:
            self.log.repair(error, frame)
            kept = self.log.landmarks()
            self.removed |= {k for k in self.landmark_ids if k not in kept}
            self.landmark_ids = [k for k in self.landmark_ids if k in kept]
            this_frame = {e.landmark for e in self.log.entries if e.frame == frame and e.landmark is not None}
            self.dropped |= {a.landmark for a in associations} - this_frame
            graph, values = self.log.graph(), gtsam.Values()
            for key in graph.keyVector():  # (iterating keys(), a temporary KeySet, crashes gtsam 4.3)
                values.insert(key, _value(start if start.exists(key) else self._guesses, key))
            self.isam = gtsam.ISAM2(self.params)
            try:
                self.isam.update(graph, values)
                return
            except RuntimeError as again:
                error = again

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
