"""Trajectory metrics as pure functions on arrays, matching evo's definitions.

ATE is evo's APE on the translation part; RPE is evo's RPE on the translation part with a
delta of one frame. Association, Umeyama alignment and the statistics follow evo so that the
same files and options give the same numbers (checked against evo in the tests). Beneath ATE, the
pieces every ATE in slamscope is made of (the run's, the app's, the training's and the dataset's):
an alignment (`fit_alignment`, `planar_alignment`), the per-pose position errors after it
(`position_errors`) and their mean (`mean_error`). Beside them, the landmarks' position error against
a simulated world (metrics.json's and map.json's landmark_error).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from slam.core.geometry import quat_to_matrix
from slam.core.types import Landmark
from slam.io.formats import match_stamps

ALIGNMENTS = ("none", "se2", "se3")
STAT_NAMES = ("max", "mean", "median", "min", "rmse", "sse", "std")
MIN_OBSERVATIONS = 3  # landmarks seen fewer times are not scored against the true objects


def umeyama(x: np.ndarray, y: np.ndarray, dims: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Rigid transform (R, t) minimising |y - (R x + t)|^2 over points (N,3).

    dims=3: full SE(3) (Umeyama 1991, as evo). dims=2: SE(2), a rotation about z and a
    translation in x-y only, for planar robots.
    """
    r_full, t_full = np.eye(3), np.zeros(3)
    xs, ys = x[:, :dims].T, y[:, :dims].T
    mean_x, mean_y = xs.mean(axis=1), ys.mean(axis=1)
    cov = (ys - mean_y[:, None]) @ (xs - mean_x[:, None]).T / xs.shape[1]
    u, d, v = np.linalg.svd(cov)
    if np.count_nonzero(d > np.finfo(d.dtype).eps) < dims - 1:
        raise ValueError("degenerate point set: the alignment is not possible")
    s = np.eye(dims)
    if np.linalg.det(u) * np.linalg.det(v) < 0.0:
        s[-1, -1] = -1
    r = u @ s @ v
    r_full[:dims, :dims] = r
    t_full[:dims] = mean_y - r @ mean_x
    return r_full, t_full


@dataclass
class Stats:
    max: float
    mean: float
    median: float
    min: float
    rmse: float
    sse: float
    std: float

    @classmethod
    def of(cls, errors: np.ndarray) -> Stats:
        e = np.asarray(errors, dtype=float)
        return cls(
            max=float(np.max(e)),
            mean=float(np.mean(e)),
            median=float(np.median(e)),
            min=float(np.min(e)),
            rmse=float(np.sqrt(np.mean(e**2))),
            sse=float(np.sum(e**2)),
            std=float(np.std(e)),
        )

    def as_dict(self) -> dict[str, float]:
        return {k: getattr(self, k) for k in STAT_NAMES}


@dataclass
class TrajectoryError:
    """Per-pose errors and their statistics, with what was compared and how."""

    name: str
    alignment: str
    stats: Stats
    errors: np.ndarray
    stamps: np.ndarray
    pairs: int
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    translation: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def table(self) -> str:
        """evo-style table."""
        aligned = {"none": "(not aligned)", "se2": "(with SE(2) Umeyama alignment)", "se3": "(with SE(3) Umeyama alignment)"}
        lines = [f"{self.name} w.r.t. translation part (m)", aligned[self.alignment], ""]
        lines += [f"{k:>10}\t{v:.6f}" for k, v in self.stats.as_dict().items()]
        return "\n".join(lines)

    def summary(self) -> dict:
        return {"alignment": self.alignment, "pairs": self.pairs, **self.stats.as_dict()}


def _check_alignment(align: str) -> None:
    if align not in ALIGNMENTS:
        raise ValueError(f"alignment must be one of {', '.join(ALIGNMENTS)}, not {align!r}")


def fit_alignment(est: np.ndarray, ref: np.ndarray, align: str) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of `align` that puts positions `est` on `ref` (N,3, paired row by row): the identity for
    "none", else Umeyama's SE(2) ("se2") or SE(3) ("se3"); ValueError where the points are degenerate."""
    _check_alignment(align)
    if align == "none":
        return np.eye(3), np.zeros(3)
    return umeyama(est, ref, dims=2 if align == "se2" else 3)


def planar_alignment(est: np.ndarray, ref: np.ndarray, min_pairs: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """The SE(2) alignment of planar poses `est` onto `ref` ((N,3) x, y, theta, frame by frame) over the
    frames where `ref` has a pose (no nan): the identity where fewer than `min_pairs` have one, or where
    their positions are degenerate (a best effort, for drawing and the app's errors)."""
    ok = ~np.isnan(ref).any(axis=1)
    if ok.sum() < min_pairs:
        return np.eye(3), np.zeros(3)
    try:
        return fit_alignment(np.column_stack([est[ok, :2], np.zeros(ok.sum())]),
                             np.column_stack([ref[ok, :2], np.zeros(ok.sum())]), "se2")
    except ValueError:
        return np.eye(3), np.zeros(3)


def aligned_poses(poses: np.ndarray, rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Planar poses (N,3) moved by a planar alignment (R, t) (their yaw turned with them); as they are
    where it is the identity."""
    if np.allclose(rotation, np.eye(3)) and not translation.any():
        return poses
    yaw = np.arctan2(rotation[1, 0], rotation[0, 0])
    xy = poses[:, :2] @ rotation[:2, :2].T + translation[:2]
    return np.column_stack([xy, poses[:, 2] + yaw])


def position_errors(est: np.ndarray, ref: np.ndarray, rotation: np.ndarray | None = None,
                    translation: np.ndarray | None = None) -> np.ndarray:
    """Each pose's position error |ref - (R est + t)| (metres), row by row over the columns given (x-y of
    planar poses, or x-y-z); no alignment where `rotation` is None; nan where either has no pose."""
    if rotation is not None:
        d = est.shape[1]
        est = est @ rotation[:d, :d].T + translation[:d]
    return np.linalg.norm(ref - est, axis=1)


def mean_error(errors: np.ndarray | None) -> float | None:
    """The mean of per-pose errors over the poses that have one (nan: no reference there); None where
    none has."""
    if errors is None or np.isnan(errors).all():
        return None
    return float(np.nanmean(errors))


def ate(
    stamps_ref: np.ndarray,
    xyz_ref: np.ndarray,
    stamps_est: np.ndarray,
    xyz_est: np.ndarray,
    align: str = "none",
    max_diff: float = 0.02,
) -> TrajectoryError:
    """Absolute trajectory error (evo's APE, translation part) after association and alignment."""
    _check_alignment(align)
    i_ref, i_est = match_stamps(stamps_ref, stamps_est, max_diff)
    if len(i_ref) == 0:
        raise ValueError(f"no timestamps match within {max_diff} s")
    ref, est = xyz_ref[i_ref], xyz_est[i_est]
    r, t = fit_alignment(est, ref, align)
    errors = position_errors(est, ref, *((r, t) if align != "none" else ()))
    return TrajectoryError("APE", align, Stats.of(errors), errors, stamps_est[i_est], len(i_ref), r, t)


def se3_matrices(xyz: np.ndarray, quat: np.ndarray) -> np.ndarray:
    """(N,4,4) SE(3) matrices of poses given as positions (N,3) and TUM quaternions (N,4)."""
    t = np.tile(np.eye(4), (len(xyz), 1, 1))
    t[:, :3, :3] = quat_to_matrix(quat)
    t[:, :3, 3] = xyz
    return t


def rpe(
    stamps_ref: np.ndarray,
    xyz_ref: np.ndarray,
    quat_ref: np.ndarray,
    stamps_est: np.ndarray,
    xyz_est: np.ndarray,
    quat_est: np.ndarray,
    delta: int = 1,
    max_diff: float = 0.02,
) -> TrajectoryError:
    """Relative pose error (evo's RPE, translation part) over pose pairs `delta` frames apart.

    RPE is invariant to a global rigid alignment, so none is applied.
    """
    i_ref, i_est = match_stamps(stamps_ref, stamps_est, max_diff)
    if len(i_ref) <= delta:
        raise ValueError(f"need more than {delta} matched poses for RPE, found {len(i_ref)}")
    q = se3_matrices(xyz_ref[i_ref], quat_ref[i_ref])
    p = se3_matrices(xyz_est[i_est], quat_est[i_est])
    a, b = np.arange(0, len(q) - delta, delta), np.arange(delta, len(q), delta)
    rel_q = np.linalg.inv(q[a]) @ q[b]
    rel_p = np.linalg.inv(p[a]) @ p[b]
    e = np.linalg.inv(rel_q) @ rel_p
    errors = np.linalg.norm(e[:, :3, 3], axis=1)
    return TrajectoryError("RPE", "none", Stats.of(errors), errors, stamps_est[i_est][b], len(errors))


def landmark_object_distances(landmarks: Sequence[Landmark], world: dict | None,
                              min_observations: int = MIN_OBSERVATIONS) -> dict[int, float]:
    """Each landmark's distance (x-y) to the nearest true object of its label in a simulated world, by
    landmark id, for the landmarks seen at least `min_observations` times that have such an object."""
    if not world:
        return {}
    objects = world["objects"]
    out = {}
    for lm in landmarks:
        x, y = lm.position[0], lm.position[1]
        same = [np.hypot(o["x"] - x, o["y"] - y) for o in objects if o["label"] == lm.label]
        if same and lm.observations >= min_observations:
            out[lm.id] = float(min(same))
    return out


def landmark_position_errors(landmarks: Sequence[Landmark], world: dict | None,
                             min_observations: int = MIN_OBSERVATIONS) -> dict | None:
    """Landmarks against the true objects of a simulated world: the statistics of
    `landmark_object_distances`; None where there is nothing to score."""
    dists = landmark_object_distances(landmarks, world, min_observations)
    if not dists:
        return None
    d = np.array(list(dists.values()))
    return {"landmarks_scored": len(d), "mean": float(d.mean()), "median": float(np.median(d)), "max": float(d.max()),
            "true_objects": len(world["objects"])}
