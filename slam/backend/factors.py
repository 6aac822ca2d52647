"""The factor graph both back-ends build: Pose2 between factors (odometry, sigmas growing with the
motion; a weak prior where the odometry failed), bearing-range factors (landmarks), a prior on the
first pose; and the one repair rule for an indeterminate system (`FactorLog.repair`): the factors
that leave the variable gtsam names undetermined are dropped or weakened, and a `Repair` (with a
warning line) says which frame and what was done, so that a degenerate frame never ends the run."""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X

from slam.backend.calibration import calibrated_odometry_factor, surface_offset_factor
from slam.core.errors import warn
from slam.core.types import Observation, Repair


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
    # Self-calibration (slam.backend.calibration, issue 19): the wheel motions' distance and turn scales
    # as one variable of the graph, solved with it, held at 1 by a prior of `calibration_sigma` on each;
    # the landmark factors then take `calibration_kernel` (instead of `robust`), and the calibration is
    # applied only where it is beyond chance at `calibration_significance` (else plain SLAM's answer),
    # its marginal covariance widened by `calibration_tolerance` on each scale (calibration.calibration_estimate).
    # Off (the default), the graph and every result are what they were.
    self_calibrate: bool = False
    calibration_sigma: float = 0.1
    calibration_kernel: str = "cauchy"
    calibration_significance: float = 0.99
    calibration_tolerance: float = 0.0025
    # With self-calibration, each object class's surface offset as a variable too (calibration.surface_offset_factor):
    # how much nearer than its landmark the centroid of its visible surface lies, held at 0 by `calibration_surface_sigma`.
    calibration_surface: bool = True
    calibration_surface_sigma: float = 0.1  # metres


SELF_CALIBRATION = ("self_calibrate", "calibration_sigma", "calibration_kernel", "calibration_significance",
                    "calibration_tolerance", "calibration_surface", "calibration_surface_sigma")
# Cauchy's kernel at 95 % asymptotic efficiency under Gaussian noise (the textbook constant, not fitted here).
CAUCHY_K = 2.3849


def settings_record(s: BackendSettings) -> dict:
    """The back-end settings as a run records them (settings.json): the self-calibration's only where
    it is on, so that a run without it records what it always has."""
    record = asdict(s)
    if not s.self_calibrate:
        for key in SELF_CALIBRATION:
            del record[key]
    return record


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
    """Bearing-range sigmas from the observation, with the robust kernel (`robust`; with self-calibration
    `calibration_kernel`)."""
    base = gtsam.noiseModel.Diagonal.Sigmas(s.measurement_scale * np.array([obs.sigma_bearing, obs.sigma_range]))
    kernel = s.calibration_kernel if s.self_calibrate else s.robust
    if kernel == "huber":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(s.huber_k), base)
    if kernel == "cauchy":
        return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Cauchy.Create(CAUCHY_K), base)
    return base


def odometry_factor(s: BackendSettings, i: int, delta: np.ndarray, weak: bool = False) -> gtsam.NonlinearFactor:
    """The between factor from pose i - 1 to pose i."""
    return gtsam.BetweenFactorPose2(X(i - 1), X(i), gtsam.Pose2(*delta), odometry_noise(s, delta, weak))


def motion_factor(s: BackendSettings, i: int, delta: np.ndarray, weak: bool = False) -> gtsam.NonlinearFactor:
    """The factor of the wheel motion from pose i - 1 to pose i: odometry_factor, or with self-calibration
    the same motion corrected by the calibration variable (a failed odometry's weak prior stays as it is)."""
    if s.self_calibrate and not weak:
        return calibrated_odometry_factor(i, delta, odometry_noise(s, delta))
    return odometry_factor(s, i, delta, weak)


def landmark_factor(s: BackendSettings, i: int, obs: Observation, landmark: int,
                    surface: int | None = None) -> gtsam.NonlinearFactor:
    """The bearing-range factor of an observation; with `surface` (the key of its class's surface offset),
    its range that of the object's visible surface (calibration.surface_offset_factor)."""
    if surface is not None:
        return surface_offset_factor(X(i), L(landmark), surface, obs.bearing, obs.range, measurement_noise(s, obs))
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
class FactorEntry:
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
    entries: list[FactorEntry] = field(default_factory=list)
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
        # (a calibration variable, "c" or "r", has its prior: it is never what a repair could mend)
        if found is None or len(self.repairs) >= self.settings.max_repairs or found == ("x", 0) or found[0] not in "xl":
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
        warn(self.repairs[-1].message)


