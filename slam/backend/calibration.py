"""Self-calibration of the wheel odometry in the factor graph (issue 19, beyond the paper): the
odometry's systematic error as one variable of the graph, solved jointly with the poses and the
landmarks by iSAM2 and by the batch back-end, so that any robot is calibrated from its own
landmarks, without ground truth.

The variable is c = (k_trans, k_rot): a scale of the distance and of the turns of every wheel
motion, the inverse of a differential drive's systematic errors (a wheel radius error scales the
distance, a wheelbase error the turns: slam.sim.odometry's s_trans and s_rot). A measured motion
(rot1, trans, rot2) is taken as (k_rot rot1, k_trans trans, k_rot rot2); a prior holds c at (1, 1)
with `calibration_sigma` until the landmarks say otherwise. With `self_calibrate` off (the default)
nothing here is used, and every solve is what it was.

Three things make it trustworthy (chosen on dev seeds 10000-10403, model/results/self-calibration-dev):
* The landmark factors take Cauchy's kernel (`calibration_kernel`), whatever `robust` says (the paper
  preset's is none: Gaussian). A thin object's box often holds more of the wall behind it than of the
  object, and its cluster is then the wall: on a paper-room drive 40 of 209 bottle observations were,
  0.67 m too far on average (scripts/cluster_truth.py). Without a kernel each such range pulls with its
  full weight, always outwards, and the one variable every motion shares, the distance scale, takes
  it up (up to 4 % off with correct wheels); Cauchy's kernel lets them go.
* The calibration is applied only where it differs from no correction beyond chance: its
  Mahalanobis distance from (1, 1) under its marginal covariance, a chi-square with 2 degrees of
  freedom, above the `calibration_significance` quantile (0.99: 9.21). Otherwise the answer is plain
  SLAM's (`guarded`): correct wheels are left as they are, not "corrected" by the landmarks' noise.
* The test's covariance is the marginal one widened by `calibration_tolerance` (0.25 %) on each scale.
  The marginal covariance knows only the noise the graph is told of, and the paper preset tells it
  wrong by design (odometry sigmas half of the motions' random part; landmark sigmas from the
  objects' sizes, several times the residuals). With correct wheels the statistic ran heavy-tailed:
  5 of 32 dev and seen drives above 9.21 (the nominal rate is 1 %), some with sigmas of 0.1-0.3 %.
  Neither wrong clusters nor boxes cut by the image's edge were the cause (taking either out left
  the scales as they were: scripts/self_calibration_bias.py). Chosen on dev seeds 12000-12407 and 13000-13415
  (model/results/self-calibration-dev/tolerance.md): of those tried (0.25-1 %) the smallest; it took the
  correct wheels' false alarms from 3 of 24 to 1, and left every miscalibrated drive of 96 applied.

With `calibration_surface` each object class also has a variable of the graph: how much nearer than
the landmark the centroid of its visible surface lies (`surface_offset_factor`), held at 0 by a prior
of `calibration_surface_sigma`. The front-end's centroid is that of the points it sees, the object's
near side: on paper-room drives a bottle's range is 2.9 cm short of its centre, a monitor's 4-6 cm
(scripts/cluster_truth.py). Every range short alike pulls on the one distance scale all motions
share: without the offsets, random drives' distance scales came out 0.65 % low on average."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import gtsam
import numpy as np
from gtsam.symbol_shorthand import C, R, X

from slam.core.errors import InputError
from slam.core.geometry import between, compose_one
from slam.core.types import Solution

CALIBRATION = C(0)  # the graph's one calibration variable, a Point2 (k_trans, k_rot)
NO_CORRECTION = np.array([1.0, 1.0])
SURFACE0 = R(0)  # R(j) == SURFACE0 + j: the j-th object class's surface offset (a 1-vector, metres)
# With self-calibration iSAM2 looks for variables to relinearise every 10th frame, not every frame: each
# relinearised odometry factor is then a call back into Python, and checking every frame made a 600-frame
# paper-preset solve 4 x slower for the same result (35.7 s against 9.3 s, loaded machine; ATE 0.018684
# against 0.018679 m, the scales equal to 2e-5).
CALIBRATION_RELINEARIZE_SKIP = 10


def calibrated_motion(trans: float, rot1: float, dtheta: float, kt: float, kr: float) -> tuple[float, float, float]:
    """M(c): the wheel motion of distance `trans` set out at `rot1` and turning `dtheta` in all, corrected
    by the scales c = (kt, kr) of distance and turns, as (dx, dy, dtheta) in the frame it starts from."""
    heading = kr * rot1
    return kt * trans * math.cos(heading), kt * trans * math.sin(heading), kr * dtheta


def calibrated_odometry(odometry: np.ndarray, scales: tuple[float, float]) -> np.ndarray:
    """The wheel odometry (N x 3 poses, finite) with every motion corrected by `scales` = (k_trans, k_rot)
    as the graph corrects it (calibrated_motion), integrated from the first pose: what a calibration
    variable held at `scales` does to the wheels, made once. With the simulator's true scales
    (slam.sim.odometry.wheel_scales' inverse), the wheels' exact calibration: the reference for any estimated one."""
    odometry = np.asarray(odometry, float)
    if not np.isfinite(odometry).all():
        raise ValueError("calibrated_odometry takes finite odometry")
    kt, kr = (float(k) for k in scales)
    if (kt, kr) == (1.0, 1.0):  # no correction: the odometry itself, not its motions integrated again
        return odometry.copy()
    out = [tuple(float(v) for v in odometry[0])]
    for dx, dy, dtheta in between(odometry[:-1], odometry[1:]) if len(odometry) > 1 else ():
        trans = math.hypot(dx, dy)
        rot1 = math.atan2(dy, dx) if trans > 1e-12 else 0.0
        out.append(compose_one(out[-1], calibrated_motion(trans, rot1, float(dtheta), kt, kr)))
    return np.array(out, dtype=float).reshape(-1, 3)


def calibrated_odometry_factor(i: int, delta: np.ndarray, noise: gtsam.noiseModel.Base) -> gtsam.NonlinearFactor:
    """The between factor from pose i - 1 to pose i of the wheel motion `delta` (dx, dy, dtheta in the
    frame it starts from) corrected by the calibration variable c = (k_trans, k_rot): the motion M(c)
    is (k_trans trans cos(k_rot rot1), k_trans trans sin(k_rot rot1), k_rot dtheta) (calibrated_motion), and the error is
    where pose i lies from pose i - 1 moved by M(c), in M(c)'s frame, and the heading left over
    (BetweenFactorPose2's Logmap error to first order). In plain floats: gtsam calls it back at every
    linearisation, thousands of times a solve."""
    dx, dy, dtheta = (float(v) for v in delta)
    trans = math.hypot(dx, dy)
    rot1 = math.atan2(dy, dx) if trans > 1e-12 else 0.0

    def error(factor: gtsam.CustomFactor, values: gtsam.Values, jacobians: list | None) -> np.ndarray:
        keys = factor.keys()
        a, b, (kt, kr) = values.atPose2(keys[0]), values.atPose2(keys[1]), values.atPoint2(keys[2])
        ta, wx, wy = a.theta(), b.x() - a.x(), b.y() - a.y()
        ca, sa = math.cos(ta), math.sin(ta)
        tx, ty, tt = ca * wx + sa * wy, -sa * wx + ca * wy, b.theta() - ta  # pose i in pose i - 1's frame
        mx, my, mt = calibrated_motion(trans, rot1, dtheta, kt, kr)
        cm, sm = math.cos(mt), math.sin(mt)
        ux, uy = tx - mx, ty - my
        e = np.array([cm * ux + sm * uy, -sm * ux + cm * uy, math.remainder(tt - mt, 2 * math.pi)])
        if jacobians is not None:
            # The chain rule written out (gtsam calls this thousands of times): d e / d (pose i - 1, pose i)
            # in their tangent spaces (a perturbation d moves a pose to pose * Exp(d)), and d e / d c
            # through the corrected motion's d (mx, my, mt) / d (k_trans, k_rot).
            heading = kr * rot1
            ch, sh = math.cos(heading), math.sin(heading)
            cr, sr = math.cos(tt - mt), math.sin(tt - mt)
            jacobians[0] = np.array([[-cm, -sm, cm * ty - sm * tx], [sm, -cm, -sm * ty - cm * tx], [0.0, 0.0, -1.0]])
            jacobians[1] = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
            gx, gy = -sm * ux + cm * uy, -cm * ux - sm * uy  # d e / d mt
            d00, d10, d01, d11 = trans * ch, trans * sh, -kt * trans * rot1 * sh, kt * trans * rot1 * ch
            jacobians[2] = np.array([[-cm * d00 - sm * d10, -cm * d01 - sm * d11 + gx * dtheta],
                                     [sm * d00 - cm * d10, sm * d01 - cm * d11 + gy * dtheta], [0.0, -dtheta]])
        return e

    return gtsam.CustomFactor(noise, [X(i - 1), X(i), CALIBRATION], error)


def surface_offset_factor(pose: int, landmark: int, surface: int, bearing: float, distance: float,
                          noise: gtsam.noiseModel.Base) -> gtsam.NonlinearFactor:
    """The bearing-range factor of an observation whose range is that of its object's visible surface:
    `distance` short of the landmark (the object's centre) by the surface offset variable `surface` of
    its class. The error is BearingRangeFactor2D's (bearing, then range: predicted minus measured) with
    the predicted range less the offset; at offset 0 it is that factor's, to rounding (tested)."""

    def error(factor: gtsam.CustomFactor, values: gtsam.Values, jacobians: list | None) -> np.ndarray:
        keys = factor.keys()
        p, (lx, ly), (b,) = values.atPose2(keys[0]), values.atPoint2(keys[1]), values.atVector(keys[2])
        c, s = math.cos(p.theta()), math.sin(p.theta())
        wx, wy = lx - p.x(), ly - p.y()
        qx, qy = c * wx + s * wy, -s * wx + c * wy  # the landmark in the pose's frame
        r2 = max(qx * qx + qy * qy, 1e-18)  # a landmark on the pose: finite derivatives, not a ZeroDivisionError
        r = math.sqrt(r2)
        e = np.array([math.remainder(math.atan2(qy, qx) - bearing, 2 * math.pi), r - b - distance])
        if jacobians is not None:
            # d q / d pose (a perturbation d moves it to pose * Exp(d)) is [[-1, 0, qy], [0, -1, -qx]];
            # d q / d landmark is the pose's rotation transposed; then bearing = atan2(qy, qx), range = |q|.
            jacobians[0] = np.array([[qy / r2, -qx / r2, -1.0], [-qx / r, -qy / r, 0.0]])
            jacobians[1] = np.array([[(-qy * c - qx * s) / r2, (-qy * s + qx * c) / r2],
                                     [(qx * c - qy * s) / r, (qx * s + qy * c) / r]])
            jacobians[2] = np.array([[0.0], [-1.0]])
        return e

    return gtsam.CustomFactor(noise, [pose, landmark, surface], error)


def surface_prior(surface: int, sigma: float) -> gtsam.NonlinearFactor:
    """The prior that holds a class's surface offset at 0 (the centroid at the centre) with `sigma` metres."""
    if not sigma > 0:
        raise InputError(f"backend.calibration_surface_sigma must be above 0, found {sigma}")
    return gtsam.PriorFactorVector(surface, np.zeros(1), gtsam.noiseModel.Isotropic.Sigma(1, sigma))


def calibration_prior(sigma: float, at: np.ndarray = NO_CORRECTION) -> gtsam.NonlinearFactor:
    """The prior that holds the calibration at `at` (no correction) with `sigma` on each scale."""
    if not sigma > 0:
        raise InputError(f"backend.calibration_sigma must be above 0, found {sigma}")
    return gtsam.PriorFactorPoint2(CALIBRATION, gtsam.Point2(*at), gtsam.noiseModel.Isotropic.Sigma(2, sigma))


def chi_square_threshold(significance: float) -> float:
    """The chi-square quantile with 2 degrees of freedom at `significance`: -2 ln(1 - p), in closed form."""
    return -2.0 * math.log1p(-significance)


class Surfaces:
    """The surface offset variables of one solve: a key per object class, handed out in the order the
    classes are first observed (so that a solve's keys depend on its records only)."""

    def __init__(self) -> None:
        self.keys: dict[str, int] = {}

    def key(self, label: str) -> tuple[int, bool]:
        """The class's key, and whether it is new (its variable and prior still to be added)."""
        if label in self.keys:
            return self.keys[label], False
        self.keys[label] = SURFACE0 + len(self.keys)
        return self.keys[label], True

    def copy(self) -> Surfaces:
        out = Surfaces()
        out.keys = dict(self.keys)
        return out

    def offsets(self, values: Callable[[int], np.ndarray]) -> dict[str, float]:
        """Each class's offset (metres, sorted by class) from `values` (a key's estimate)."""
        return {label: round(float(values(key)[0]), 4) for label, key in sorted(self.keys.items())}


def calibration_estimate(estimate: np.ndarray, covariance: np.ndarray, significance: float,
                         tolerance: float, surfaces: dict[str, float] | None = None) -> dict:
    """The solved calibration as settings.json records it: the scales of distance and turns, their
    marginal sigmas, the test statistic (the Mahalanobis distance of the estimate from no correction,
    squared, under the marginal covariance plus `tolerance` squared on each scale), the threshold it is
    held to at `significance`, and whether it is applied (above it); with `surfaces`, each class's
    surface offset (metres)."""
    k, cov = np.asarray(estimate, float), np.asarray(covariance, float)
    off = k - NO_CORRECTION
    try:
        statistic = float(off @ np.linalg.solve(cov + tolerance**2 * np.eye(2), off))
    except np.linalg.LinAlgError:  # a singular marginal: nothing can be told from no correction
        statistic = 0.0
    threshold = chi_square_threshold(significance)
    return {"distance_scale": round(float(k[0]), 6), "turn_scale": round(float(k[1]), 6),
            "distance_scale_sigma": round(float(np.sqrt(max(cov[0, 0], 0.0))), 6),
            "turn_scale_sigma": round(float(np.sqrt(max(cov[1, 1], 0.0))), 6),
            "tolerance": tolerance, "statistic": round(statistic, 3), "threshold": round(threshold, 3),
            "applied": bool(statistic > threshold), **({} if surfaces is None else {"surface_offsets": surfaces})}


def calibration_summary(k: dict, truth: dict | None = None) -> str:
    """What a calibration_estimate found and whether it is applied, in one line (run's, the page's); with
    `truth` (a simulation's: slam.sim.odometry.true_calibration) the scales that undo its wheels beside it."""
    found = (f"the wheels' distances x {k['distance_scale']:.4f} +- {k['distance_scale_sigma']:.4f}, "
             f"turns x {k['turn_scale']:.4f} +- {k['turn_scale_sigma']:.4f}")
    if truth is not None:
        found += f" (the simulator's: x {truth['distance_scale']:.4f}, x {truth['turn_scale']:.4f})"
    if k.get("surface_offsets"):
        found += "; visible surfaces nearer than the centres by " + ", ".join(
            f"{label} {100 * v:.1f} cm" for label, v in k["surface_offsets"].items())
    test = f"test {k['statistic']:.1f} {'>' if k['applied'] else '<='} {k['threshold']:.2f}"
    verdict = f"applied ({test})" if k["applied"] else f"not beyond chance ({test}): not applied, the answer is plain SLAM's"
    return f"self-calibration: {found}; {verdict}"


def guarded(solution: Solution, plain: Callable[[], Solution]) -> Solution:
    """`solution` unless it self-calibrated and its calibration is not applied; then plain SLAM's
    (`plain()`: the same front-end and settings with self-calibration off), its back-end record the
    self-calibration's (what it found and why it is not applied). A solution without a calibration
    (self-calibration off, or no frame to solve it from) is as it is."""
    found = solution.settings["backend"].get("calibration_estimate")
    if found is None or found["applied"]:
        return solution
    answer = plain()
    return replace(answer, settings={**answer.settings, "backend": solution.settings["backend"]})

