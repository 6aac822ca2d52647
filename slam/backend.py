"""The back-end: gtsam iSAM2 over Pose2 between factors (odometry), bearing-range factors
(landmarks) and a prior on the first pose, one update per frame.

A frame whose visual odometry failed gets a weak motion prior (BackendSettings.weak_sigma_*). Where
gtsam still finds the system indeterminate (its RuntimeError names a variable), the factors that
leave that variable undetermined are dropped or weakened (`FactorLog.repair`), the solve goes on,
and a `Repair` (with a warning line) says which frame and what was done: a degenerate frame never
ends the run."""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from slam.errors import warn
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


def _value(values: gtsam.Values, key: int) -> gtsam.Pose2 | np.ndarray:
    return values.atPose2(key) if gtsam.Symbol(key).chr() == ord("x") else values.atPoint2(key)


class ISAM2Backend:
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
