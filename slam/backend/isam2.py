"""The incremental back-end: gtsam iSAM2, one update per frame; a frame is associated at the odometry's
prediction from the last estimate, against iSAM2's landmark estimates (the full `solve`, what
`slamscope run` writes).

What a frame puts into the graph whatever its associations (its odometry factor, each observation's
bearing, range and noise model) is made once per front-end and back-end settings (`FrameFactors`), so
that the solves of one front-end at several thresholds share it; a back-end's whole state can be kept
between frames (`checkpoint`: iSAM2's Bayes tree copied, gtsam.ISAM2(other)) and taken up again
(`restore`), so that a solve at another threshold resumes where its decisions part from the last one's
(slam.backend.solver). Both give bit for bit what a fresh back-end does."""

from __future__ import annotations

import copy
from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from slam.backend.base import AddedFrame, BackendResult
from slam.backend.calibration import (
    CALIBRATION,
    CALIBRATION_RELINEARIZE_SKIP,
    NO_CORRECTION,
    Surfaces,
    calibration_estimate,
    calibration_prior,
    surface_offset_factor,
    surface_prior,
)
from slam.backend.factors import BackendSettings, FactorEntry, FactorLog, measurement_noise, motion_factor, settings_record
from slam.core.geometry import between, compose_one
from slam.core.types import Association, FrameRecord, Observation, Repair

L0, X0 = L(0), X(0)  # L(k) == L0 + k and X(i) == X0 + i: keys by addition, without a Symbol each
Part = tuple[gtsam.Rot2, float, gtsam.noiseModel.Base]  # an observation's bearing, range and noise model


def _value(values: gtsam.Values, key: int) -> gtsam.Pose2 | np.ndarray:
    kind = chr(gtsam.Symbol(key).chr())
    return values.atPose2(key) if kind == "x" else values.atVector(key) if kind == "r" else values.atPoint2(key)


@dataclass
class FrameParts:
    """What one frame puts into the graph whatever its associations."""

    motion: tuple[float, float, float] | None  # predict's motion from the frame before (None: the first)
    odometry: FactorEntry  # its between factor, or the first frame's prior
    observations: list[Part]


class FrameFactors:
    """Every frame's FrameParts, made on first use in frame order and kept: for the frames of one
    front-end at one back-end setting only (its owner's promise)."""

    def __init__(self, settings: BackendSettings) -> None:
        self.settings = settings
        self.frames: list[FrameParts] = []
        self._noises: dict[tuple[float, float], gtsam.noiseModel.Base] = {}  # one per sigma pair

    def of(self, i: int, record: FrameRecord, previous: np.ndarray | None) -> FrameParts:
        """Frame i's parts (`previous`: the odometry of frame i - 1, None for the first frame)."""
        if i < len(self.frames):
            return self.frames[i]
        assert i == len(self.frames), "frames are made in order"
        s = self.settings
        if previous is None:
            guess = record.odometry if np.isfinite(record.odometry).all() else np.zeros(3)
            prior = gtsam.noiseModel.Diagonal.Sigmas(np.array([s.prior_sigma_xy, s.prior_sigma_xy, s.prior_sigma_theta]))
            motion, entry = None, FactorEntry(i, None, gtsam.PriorFactorPose2(X0 + i, gtsam.Pose2(*guess), prior))
        else:
            delta = between(previous, record.odometry)[0]
            motion, weak = (float(delta[0]), float(delta[1]), float(delta[2])), record.odometry_failure is not None
            if not np.isfinite(delta).all():
                delta, weak = np.zeros(3), True  # a motion that is not a number says nothing: no motion, weakly
            entry = FactorEntry(i, None, motion_factor(s, i, delta, weak), np.asarray(delta, float))
        self.frames.append(FrameParts(motion, entry, [self.part(o) for o in record.observations]))
        return self.frames[i]

    def part(self, obs: Observation) -> Part:
        key = (obs.sigma_bearing, obs.sigma_range)
        noise = self._noises.get(key)
        if noise is None:
            noise = self._noises[key] = measurement_noise(self.settings, obs)
        return gtsam.Rot2.fromAngle(obs.bearing), obs.range, noise


@dataclass
class ISAM2State:
    """An ISAM2Backend between frames, kept (`checkpoint`) to be taken up again (`restore`)."""

    isam: gtsam.ISAM2  # a copy, never updated itself
    frames: int
    landmark_ids: list[int]
    entries: list[FactorEntry]
    repairs: list[Repair]
    guesses: list[gtsam.Values]
    last: np.ndarray
    odometry: np.ndarray | None
    removed: set[int]
    surfaces: Surfaces | None


class ISAM2Backend:
    """The incremental `Backend`, and beneath it the plain per-frame interface (`add_frame`).
    `factors`: the FrameFactors of the front-end it is fed (shared by solves of that front-end at these
    settings); `pose_covariances`: whether `finish` gives every pose's marginals (else the caller may
    ask `pose_covariances()` later)."""

    def __init__(self, settings: BackendSettings | None = None, factors: FrameFactors | None = None,
                 pose_covariances: bool = True) -> None:
        self.settings = s = settings or BackendSettings()
        self.factors = factors or FrameFactors(s)
        self.with_pose_covariances = pose_covariances
        self.params = gtsam.ISAM2Params()
        self.params.setRelinearizeThreshold(s.relinearize_threshold)
        skip = max(s.relinearize_skip, CALIBRATION_RELINEARIZE_SKIP) if s.self_calibrate else s.relinearize_skip
        self.params.relinearizeSkip = skip
        self.isam = gtsam.ISAM2(self.params)
        self.frames = 0
        self.landmark_ids: list[int] = []
        self.log = FactorLog(s)
        self.surfaces = Surfaces() if s.self_calibrate and s.calibration_surface else None
        self._guesses: list[gtsam.Values] = []  # every frame's initial values, for a rebuild after a repair
        self._last = np.zeros(3)
        self._odometry: np.ndarray | None = None  # the last frame's, for the next one's motion
        self._parts: FrameParts | None = None  # predict's frame, for add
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
            surfaces = None if self.surfaces is None else self.surfaces.offsets(self.isam.calculateEstimateVector)
            record["calibration_estimate"] = calibration_estimate(
                self.isam.calculateEstimatePoint2(CALIBRATION), self.isam.marginalCovariance(CALIBRATION),
                self.settings.calibration_significance, self.settings.calibration_tolerance, surfaces)
        return record

    def add_frame(self, delta: np.ndarray | None, guess: np.ndarray, observations: list[Observation],
                  associations: list[Association], weak: bool = False) -> np.ndarray:
        """Add frame `self.frames`: its odometry delta from the previous frame (None for the first,
        which gets the prior at `guess`; `weak`: the odometry failed, a weak prior instead), its
        landmark observations; update; return its estimate."""
        i, s = self.frames, self.settings
        if delta is None:
            at = guess if np.isfinite(guess).all() else self._last
            prior = gtsam.noiseModel.Diagonal.Sigmas(np.array([s.prior_sigma_xy, s.prior_sigma_xy, s.prior_sigma_theta]))
            entry = FactorEntry(i, None, gtsam.PriorFactorPose2(X0 + i, gtsam.Pose2(*at), prior))
        else:
            if not np.isfinite(delta).all():
                delta, weak = np.zeros(3), True  # a motion that is not a number says nothing: no motion, weakly
            entry = FactorEntry(i, None, motion_factor(s, i, delta, weak), np.asarray(delta, float))
        return self._add(entry, guess, observations, [self.factors.part(o) for o in observations], associations)

    def _add(self, entry: FactorEntry, guess: np.ndarray, observations: list[Observation], parts: list[Part],
             associations: list[Association]) -> np.ndarray:
        i = self.frames
        self.dropped = set()
        if not np.isfinite(guess).all():
            guess = self._last
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        xi = X0 + i
        values.insert(xi, gtsam.Pose2(guess[0], guess[1], guess[2]))
        graph.add(entry.factor)
        new = [entry]
        if i == 0 and self.settings.self_calibrate:  # the calibration variable comes with the first pose
            values.insert(CALIBRATION, gtsam.Point2(*NO_CORRECTION))
            prior = calibration_prior(self.settings.calibration_sigma)
            graph.add(prior)
            new.append(FactorEntry(i, None, prior))
        for assoc in associations:
            key = L0 + assoc.landmark
            if assoc.new:
                values.insert(key, gtsam.Point2(*observations[assoc.observation].point_in(guess)))
                self.landmark_ids.append(assoc.landmark)
            rotation, distance, noise = parts[assoc.observation]
            if self.surfaces is None:
                factor = gtsam.BearingRangeFactor2D(xi, key, rotation, distance, noise)
            else:
                factor = self._surface_factor(xi, key, observations[assoc.observation].label, parts[assoc.observation],
                                              graph, values, new)
            graph.add(factor)
            new.append(FactorEntry(i, assoc.landmark, factor))
        self._guesses.append(values)
        self.log.entries += new
        try:
            self.isam.update(graph, values)
        except RuntimeError as error:
            self._repair(error, i, associations)
        self.frames += 1
        p = self.isam.calculateEstimatePose2(xi)
        self._last = np.array([p.x(), p.y(), p.theta()])
        return self._last

    def _surface_factor(self, xi: int, key: int, label: str, part: Part, graph: gtsam.NonlinearFactorGraph,
                        values: gtsam.Values, new: list[FactorEntry]) -> gtsam.NonlinearFactor:
        """An observation's factor with its class's surface offset, the offset's variable and prior added
        to this update where the class is new."""
        assert self.surfaces is not None
        surface, first = self.surfaces.key(label)
        if first:
            values.insert(surface, np.zeros(1))
            prior = surface_prior(surface, self.settings.calibration_surface_sigma)
            graph.add(prior)
            new.append(FactorEntry(self.frames, None, prior))
        rotation, distance, noise = part
        return surface_offset_factor(xi, key, surface, rotation.theta(), distance, noise)

    def predict(self, record: FrameRecord) -> np.ndarray:
        """The first frame: its odometry; any other: the last estimate moved by the odometry's motion."""
        self._parts = parts = self.factors.of(self.frames, record, self._odometry)
        if parts.motion is None:
            return record.odometry
        return np.array(compose_one(self._last, parts.motion))

    def add(self, record: FrameRecord, pose: np.ndarray, associations: list[Association]) -> AddedFrame:
        """The frame predict was given, with its associations at `pose` (predict's, the guess)."""
        parts = self._parts
        assert parts is not None, "add follows predict"
        removed = set(self.removed)
        estimate = self._add(parts.odometry, pose, record.observations, parts.observations, associations)
        self._odometry, self._parts = record.odometry, None
        return AddedFrame(estimate, set(self.dropped), self.removed - removed)

    def landmarks(self) -> tuple[list[int], np.ndarray]:
        """iSAM2's current estimate of every landmark still in the graph."""
        return list(self.landmark_ids), self.landmark_positions()

    def finish(self) -> BackendResult:
        """The smoothed trajectory, landmarks with their marginal covariances, every pose's marginals
        (unless this back-end was made without them)."""
        ids = self.landmark_ids
        return BackendResult(self.trajectory(), dict(zip(ids, self.landmark_positions(), strict=True)),
                             dict(zip(ids, self.landmark_covariances(), strict=True)), self.repairs,
                             self.pose_covariances() if self.with_pose_covariances else None)

    def checkpoint(self) -> ISAM2State:
        """This back-end's state between frames, kept apart from it (what it does next changes nothing there)."""
        return ISAM2State(gtsam.ISAM2(self.isam), self.frames, list(self.landmark_ids), list(self.log.entries),
                          list(self.log.repairs), list(self._guesses), self._last, self._odometry, set(self.removed),
                          None if self.surfaces is None else self.surfaces.copy())

    def restore(self, state: ISAM2State) -> None:
        """Take up a checkpoint's state (which stays as it is, for the next to take up again)."""
        self.isam = gtsam.ISAM2(state.isam)
        self.frames, self.landmark_ids = state.frames, list(state.landmark_ids)
        self.log = FactorLog(self.settings, list(state.entries), list(state.repairs))
        self._guesses, self._last, self._odometry = list(state.guesses), state.last, state.odometry
        self.removed, self.dropped, self._parts = set(state.removed), set(), None
        self.surfaces = None if state.surfaces is None else state.surfaces.copy()

    def _repair(self, error: RuntimeError, frame: int, associations: list[Association]) -> None:
        """After a failed update iSAM2's state is unusable (the factors went in, the elimination did
        not), so the repaired graph is solved afresh, from the last linearisation point."""
        guesses = gtsam.Values()
        for values in self._guesses:
            guesses.insert(values)
        try:
            start = gtsam.Values(self.isam.getLinearizationPoint())  # a copy: the old iSAM2 is about to go
        except RuntimeError:
            start = guesses
        self.log.entries = [copy.copy(e) for e in self.log.entries]  # repairs edit entries a checkpoint may share
        while True:
            self.log.repair(error, frame)
            kept = self.log.landmarks()
            self.removed |= {k for k in self.landmark_ids if k not in kept}
            self.landmark_ids = [k for k in self.landmark_ids if k in kept]
            this_frame = {e.landmark for e in self.log.entries if e.frame == frame and e.landmark is not None}
            self.dropped |= {a.landmark for a in associations} - this_frame
            graph, values = self.log.graph(), gtsam.Values()
            for key in graph.keyVector():  # (iterating keys(), a temporary KeySet, crashes gtsam 4.3)
                values.insert(key, _value(start if start.exists(key) else guesses, key))
            self.isam = gtsam.ISAM2(self.params)
            try:
                self.isam.update(graph, values)
                return
            except RuntimeError as again:
                error = again

    def landmark_positions(self) -> np.ndarray:
        """Every landmark's estimate (rows in landmark_ids' order), read in one call."""
        if not self.landmark_ids:
            return np.zeros((0, 2))
        keys = [L0 + k for k in self.landmark_ids]
        positions = gtsam.utilities.extractPoint2(self.isam.calculateEstimate(keys))  # rows in key order
        return positions if keys == sorted(keys) else positions[np.argsort(np.argsort(keys))]

    def landmark_covariances(self) -> np.ndarray:
        if not self.landmark_ids:
            return np.zeros((0, 2, 2))
        return np.array([self.isam.marginalCovariance(L0 + k) for k in self.landmark_ids])

    def trajectory(self) -> np.ndarray:
        """The smoothed estimate of every pose so far, (frames, 3), read in one call."""
        if not self.frames:
            return np.zeros((0, 3))
        return gtsam.utilities.extractPose2(self.isam.calculateEstimate([X0 + i for i in range(self.frames)]))

    def pose_covariances(self, step: int = 1) -> np.ndarray:
        """Marginal covariances (3x3, x y theta) of every `step`-th pose."""
        return np.array([self.isam.marginalCovariance(X0 + i) for i in range(0, self.frames, step)])
