"""The back-end: one factor graph of Pose2 between factors (odometry), bearing-range factors
(landmarks) and a prior on the first pose, behind the `Backend` protocol that the association loop
(`slam.pipeline.associate_and_solve`) drives frame by frame. Two implementations:
* `ISAM2Backend`: gtsam iSAM2, one update per frame; a frame is associated at the odometry's
  prediction from the last estimate, against iSAM2's landmark estimates (the full `solve`);
* `BatchBackend`: a given trajectory (a previous solution's) says where each frame is; the landmarks
  are the running means of their observed points while associating, and the whole graph is solved
  in one Levenberg-Marquardt batch at the end (`batch_solve`; the live re-solve, `resolve`).

A frame whose visual odometry failed gets a weak motion prior (BackendSettings.weak_sigma_*). Where
gtsam still finds the system indeterminate (its RuntimeError names a variable), the factors that
leave that variable undetermined are dropped or weakened (`FactorLog.repair`), the solve goes on,
and a `Repair` (with a warning line) says which frame and what was done: a degenerate frame never
ends the run."""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field
from typing import Protocol

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from slam.associate import observation_covariance
from slam.errors import warn
from slam.geometry import between, compose
from slam.types import Association, FrameRecord, Observation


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
    odometry_scale: float = 1.0  # multiplies every odometry sigma above (the app's live "odometry noise")
    measurement_scale: float = 1.0  # multiplies every observation sigma
    robust: str = "huber"  # "none" or "huber" (a robust kernel on landmark factors)
    huber_k: float = 1.345
    relinearize_threshold: float = 0.01
    relinearize_skip: int = 1
    # A frame whose odometry failed: "no motion" with these sigmas (a handheld camera moves ~1-5 cm a
    # frame, so this lets the landmarks decide where it went, yet keeps the pose determined).
    weak_sigma_xy: float = 0.5  # metres
    weak_sigma_theta: float = 0.5  # radians
    max_repairs: int = 20  # per solve: beyond, an indeterminate system is an error after all


def odometry_noise(s: BackendSettings, delta: np.ndarray, weak: bool = False) -> gtsam.noiseModel.Base:
    """Between-factor sigmas that grow with the motion the factor covers; the weak prior's where the
    odometry failed."""
    if weak:
        return gtsam.noiseModel.Diagonal.Sigmas(np.array([s.weak_sigma_xy, s.weak_sigma_xy, s.weak_sigma_theta]))
    dist, turn = float(np.hypot(delta[0], delta[1])), abs(float(delta[2]))
    sxy = s.odom_sigma_xy + s.odom_sigma_xy_per_m * dist
    sth = s.odom_sigma_theta + s.odom_sigma_theta_per_rad * turn + s.odom_sigma_theta_per_m * dist
    return gtsam.noiseModel.Diagonal.Sigmas(s.odometry_scale * np.array([sxy, sxy, sth]))


def measurement_noise(s: BackendSettings, obs: Observation) -> gtsam.noiseModel.Base:
    """Bearing-range sigmas from the observation, with the optional Huber kernel."""
    base = gtsam.noiseModel.Diagonal.Sigmas(s.measurement_scale * np.array([obs.sigma_bearing, obs.sigma_range]))
    if s.robust == "huber":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(s.huber_k), base)
    return base


def odometry_factor(s: BackendSettings, i: int, delta: np.ndarray, weak: bool = False) -> gtsam.NonlinearFactor:
    """The between factor from pose i - 1 to pose i."""
    return gtsam.BetweenFactorPose2(X(i - 1), X(i), gtsam.Pose2(*delta), odometry_noise(s, delta, weak))


def landmark_factor(s: BackendSettings, i: int, obs: Observation, landmark: int) -> gtsam.NonlinearFactor:
    return gtsam.BearingRangeFactor2D(X(i), L(landmark), gtsam.Rot2.fromAngle(obs.bearing), obs.range,
                                      measurement_noise(s, obs))


_INDETERMINATE = re.compile(r"Indetermin\w* linear system.*?\(Symbol: ([a-z])(\d+)\)", re.S)


def indeterminate_variable(error: BaseException) -> tuple[str, int] | None:
    """The variable gtsam names in its indeterminate-system error, as ("x" or "l", index), else None.

    gtsam's Python wrapper raises IndeterminateSystemException (IndeterminantLinearSystemException
    before 4.3) as a plain RuntimeError; only its message tells it apart: "Indeterminate linear
    system detected while working near variable 7782220156096217094 (Symbol: l6)"."""
    if not isinstance(error, RuntimeError):
        return None
    found = _INDETERMINATE.search(str(error))
    return None if found is None else (found.group(1), int(found.group(2)))


@dataclass
class Repair:
    """What the back-end did about an indeterminate system: found while adding `frame`, near `variable`."""

    frame: int
    variable: str  # as gtsam names it: "x142" (a pose) or "l6" (a landmark)
    action: str

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass
class _Entry:
    frame: int
    landmark: int | None  # None: a prior or odometry factor
    factor: gtsam.NonlinearFactor
    delta: np.ndarray | None = None  # odometry factors: the motion, to weaken it in place


@dataclass
class FactorLog:
    """Every factor of a solve with the frame and landmark it belongs to, so that the factors behind an
    indeterminate variable can be found and dropped or weakened (the one repair rule for iSAM2 and
    the batch)."""

    settings: BackendSettings
    entries: list[_Entry] = field(default_factory=list)
    repairs: list[Repair] = field(default_factory=list)

    def graph(self) -> gtsam.NonlinearFactorGraph:
        graph = gtsam.NonlinearFactorGraph()
        for e in self.entries:
            graph.add(e.factor)
        return graph

    def landmarks(self) -> set[int]:
        """The landmarks that still have factors."""
        return {e.landmark for e in self.entries if e.landmark is not None}

    def repair(self, error: RuntimeError, frame: int | None = None) -> None:
        """Drop or weaken the factors behind the variable `error` names, and say so (`frame`: the one
        being added; by default the pose's own, or a landmark's first). Re-raises when the error is
        something else, names the first pose (which only its prior holds), or there have been
        settings.max_repairs repairs."""
        found = indeterminate_variable(error)
        if found is None or len(self.repairs) >= self.settings.max_repairs or found == ("x", 0):
            raise error
        kind, k = found
        if kind == "l":
            # A landmark the observations do not pin down (e.g. seen once from ~0 m: no bearing): unobserved.
            if frame is None:
                frame = min((e.frame for e in self.entries if e.landmark == k), default=-1)
            self.entries = [e for e in self.entries if e.landmark != k]
            action = f"dropped every observation of landmark {k}"
        else:
            # A pose: its landmark factors go, and its odometry keeps only the weak prior.
            frame = k if frame is None else frame
            self.entries = [e for e in self.entries if not (e.frame == k and e.landmark is not None)]
            for e in self.entries:
                if e.frame == k and e.delta is not None:
                    delta = e.delta if np.isfinite(e.delta).all() else np.zeros(3)
                    e.factor, e.delta = odometry_factor(self.settings, k, delta, weak=True), delta
            action = f"dropped frame {k}'s landmark factors and weakened its odometry to the weak prior"
        self.repairs.append(Repair(frame, f"{kind}{k}", action))
        warn(f"frame {frame}: the back-end found an indeterminate system near {kind}{k}; {action}")


@dataclass
class AddedFrame:
    """What `Backend.add` did with a frame."""

    estimate: np.ndarray | None  # its pose right after it went in; None: the back-end estimates at the end only
    dropped: set[int] = field(default_factory=set)  # landmarks of its associations whose factors a repair took out
    removed: set[int] = field(default_factory=set)  # landmarks a repair left without any factor (gone from the map)


@dataclass
class BackendResult:
    """What `Backend.finish` gives: the estimate after the last frame."""

    trajectory: np.ndarray  # (N,3) every frame's pose
    landmarks: dict[int, np.ndarray]  # positions of the landmarks still in the graph
    covariances: dict[int, np.ndarray]  # their marginal covariances, where computed
    repairs: list[Repair]
    pose_covariances: np.ndarray | None = None  # (N,3,3) x, y, theta marginals, where computed


class Backend(Protocol):
    """What the association loop needs of a back-end. Per frame, in order: `predict` (the pose to
    associate the frame's observations at), then `add` (the frame with its associations at that
    pose). Between frames, `landmarks` and, for Mahalanobis gating, `landmark_covariances` are the map
    the next frame is associated against (the same order of landmarks in both). `finish` once, at
    the end."""

    def predict(self, record: FrameRecord) -> np.ndarray: ...
    def add(self, record: FrameRecord, pose: np.ndarray, associations: list[Association]) -> AddedFrame: ...
    def landmarks(self) -> tuple[list[int], np.ndarray]: ...
    def landmark_covariances(self) -> np.ndarray: ...
    def finish(self) -> BackendResult: ...
    def settings_dict(self) -> dict: ...


def _value(values: gtsam.Values, key: int) -> gtsam.Pose2 | np.ndarray:
    return values.atPose2(key) if gtsam.Symbol(key).chr() == ord("x") else values.atPoint2(key)


class ISAM2Backend:
    """The incremental `Backend`, and beneath it the plain per-frame interface (`add_frame`)."""

    def __init__(self, settings: BackendSettings | None = None) -> None:
        self.settings = s = settings or BackendSettings()
        self.params = gtsam.ISAM2Params()
        self.params.setRelinearizeThreshold(s.relinearize_threshold)
        self.params.relinearizeSkip = s.relinearize_skip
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
        return {"name": "isam2", **asdict(self.settings)}

    def _odometry_noise(self, delta: np.ndarray) -> gtsam.noiseModel.Base:
        return odometry_noise(self.settings, delta)

    def _measurement_noise(self, obs: Observation) -> gtsam.noiseModel.Base:
        return measurement_noise(self.settings, obs)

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
            entry = _Entry(i, None, gtsam.PriorFactorPose2(X(i), gtsam.Pose2(*guess), prior))
        else:
            entry = _Entry(i, None, odometry_factor(s, i, delta, weak), np.asarray(delta, float))
        new = [entry]
        for assoc in associations:
            obs = observations[assoc.observation]
            if assoc.new:
                values.insert(L(assoc.landmark), gtsam.Point2(*obs.point_in(guess)))
                self.landmark_ids.append(assoc.landmark)
            new.append(_Entry(i, assoc.landmark, landmark_factor(s, i, obs, assoc.landmark)))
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


@dataclass
class BatchResult:
    poses: np.ndarray  # (N,3)
    landmarks: dict[int, np.ndarray]  # positions of the landmarks still observed
    covariances: dict[int, np.ndarray]  # when asked for
    repairs: list[Repair]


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
    log.entries.append(_Entry(0, None, gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*first), prior)))
    values = gtsam.Values()
    for i, p in enumerate(initial):
        values.insert(X(i), gtsam.Pose2(*p))
    for i, d in enumerate(deltas):
        bad = not np.isfinite(d).all()
        d = np.zeros(3) if bad else d
        log.entries.append(_Entry(i + 1, None, odometry_factor(s, i + 1, d, bad or bool(weak is not None and weak[i])), d))
    for i, (obs, assocs) in enumerate(zip(observations, associations, strict=True)):
        for a in assocs:
            log.entries.append(_Entry(i, a.landmark, landmark_factor(s, i, obs[a.observation], a.landmark)))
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
    covs: dict[int, np.ndarray] = {}
    if covariances and kept:
        marginals = gtsam.Marginals(graph, result)
        covs = {k: marginals.marginalCovariance(L(k)) for k in kept}
    return BatchResult(poses, {k: np.asarray(result.atPoint2(L(k))) for k in kept}, covs, log.repairs)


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

    def settings_dict(self) -> dict:
        return {"name": "batch-lm", **asdict(self.settings)}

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
        return BackendResult(batch.poses, batch.landmarks, batch.covariances, batch.repairs)
