"""(estimate, ground truth) pairs from another system's real trajectories in TUM format, e.g. TUM's
RGBD-SLAM on the freiburg2 pioneer sequences, so the correction can be trained and tested on them.

Both files hold the camera's optical frame. The estimate starts in its own frame (RGBD-SLAM's first
pose is the identity), so it is put in the ground truth's world by the one transform that makes its
first pose coincide with the ground truth's at that time: the known start pose, as on a robot. No
fit over the whole trajectory (that would use the answer). Both are then reduced to planar base
poses through the mount, like everything else here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from model.dataset import TrajectoryPair, write_dataset
from slam.core.errors import InputError
from slam.core.geometry import base_poses_from_camera, matrix_to_quat
from slam.eval.metrics import se3_matrices
from slam.io.formats import match_stamps, read_tum_trajectory
from slam.io.reading import MAX_STAMP_DIFF, planar_at


def pair_from_tum(estimate: str | Path, ground_truth: str | Path, name: str | None = None) -> TrajectoryPair:
    """The estimate anchored at its first pose that has ground truth, both as planar base poses at the
    estimate's stamps; poses with no ground truth within 0.02 s (gaps) are left out."""
    estimate, ground_truth = Path(estimate), Path(ground_truth)
    est, gt = read_tum_trajectory(estimate), read_tum_trajectory(ground_truth)
    i_gt, i_est = match_stamps(gt.stamps, est.stamps, MAX_STAMP_DIFF)
    if len(i_est) == 0:
        raise InputError(f"{estimate}: no pose within {MAX_STAMP_DIFF} s of a pose of {ground_truth}")
    k = int(np.argmin(i_est))
    first, at = int(i_est[k]), int(i_gt[k])
    t_est = se3_matrices(est.xyz, est.quat)
    anchor = se3_matrices(gt.xyz[at][None], gt.quat[at][None])[0] @ np.linalg.inv(t_est[first])
    in_world = anchor @ t_est
    slam = base_poses_from_camera(in_world[:, :3, 3], matrix_to_quat(in_world[:, :3, :3]))
    truth = planar_at(gt.stamps, gt.xyz, gt.quat, est.stamps, str(ground_truth), camera_frame=True)
    keep = ~np.isnan(truth).any(axis=1)
    keep[:first] = False
    label = name or estimate.stem
    params = {"source": "tum", "estimate": estimate.name, "ground_truth": ground_truth.name,
              "anchor": "first pose with ground truth", "poses_without_ground_truth": int((~keep).sum())}
    return TrajectoryPair(label, est.stamps[keep], slam[keep], truth[keep], params)


def write_tum_dataset(out: str | Path, pairs_of_files: list[tuple[str, str]]) -> list[TrajectoryPair]:
    """A dataset folder (same layout as `slamscope dataset`) from (estimate, ground truth) file pairs."""
    pairs = [pair_from_tum(e, g) for e, g in pairs_of_files]
    names = [p.name for p in pairs]
    if len(set(names)) != len(names):
        raise InputError(f"two estimates share a file name ({', '.join(names)}); names identify the trajectories")
    write_dataset(Path(out), pairs, {"generator": "slamscope dataset --tum", "world": "real"},
                  [f for pair in pairs_of_files for f in pair])
    return pairs
