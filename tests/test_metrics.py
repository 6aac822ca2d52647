"""ATE/RPE equal evo's on the same files and options (evo is a test-only dependency)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import tum_file
from evo.core import metrics as evo_metrics
from evo.core import sync
from evo.tools import file_interface

from slam.eval.metrics import aligned_poses, ate, mean_error, planar_alignment, position_errors, rpe, umeyama
from slam.io.formats import match_stamps, read_tum_trajectory

SEQUENCES = ["360", "slam", "slam2"]


def _files(seq: str) -> tuple:
    return (tum_file(f"rgbd_dataset_freiburg2_pioneer_{seq}-groundtruth.txt"),
            tum_file(f"freiburg2_pioneer_{seq}-rgbdslam.txt"))


def _evo_ape(gt_path, est_path, align: bool) -> dict:
    ref = file_interface.read_tum_trajectory_file(str(gt_path))
    est = file_interface.read_tum_trajectory_file(str(est_path))
    ref, est = sync.associate_trajectories(ref, est, max_diff=0.02)
    if align:
        est.align(ref)
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    return ape.get_all_statistics()


@pytest.mark.parametrize("seq", SEQUENCES)
@pytest.mark.parametrize("align", ["none", "se3"])
def test_ate_equals_evo_ape(seq: str, align: str) -> None:
    gt_path, est_path = _files(seq)
    gt, est = read_tum_trajectory(gt_path), read_tum_trajectory(est_path)
    ours = ate(gt.stamps, gt.xyz, est.stamps, est.xyz, align, max_diff=0.02).stats.as_dict()
    theirs = _evo_ape(gt_path, est_path, align == "se3")
    for key in ("max", "mean", "median", "min", "rmse", "sse", "std"):
        assert ours[key] == pytest.approx(theirs[key], abs=1e-6), key


def test_rpe_equals_evo_rpe() -> None:
    gt_path, est_path = _files("360")
    gt, est = read_tum_trajectory(gt_path), read_tum_trajectory(est_path)
    ours = rpe(gt.stamps, gt.xyz, gt.quat, est.stamps, est.xyz, est.quat, delta=1).stats.as_dict()
    ref = file_interface.read_tum_trajectory_file(str(gt_path))
    e = file_interface.read_tum_trajectory_file(str(est_path))
    ref, e = sync.associate_trajectories(ref, e, max_diff=0.02)
    m = evo_metrics.RPE(evo_metrics.PoseRelation.translation_part, delta=1, delta_unit=evo_metrics.Unit.frames,
                        all_pairs=False)
    m.process_data((ref, e))
    for key, value in m.get_all_statistics().items():
        assert ours[key] == pytest.approx(value, abs=1e-6), key


def test_known_mean_ate_of_rgbdslam_on_pioneer_360() -> None:
    """shared/data/README: evo_ape -a --t_max_diff 0.02 gives 0.88 m on pioneer_360."""
    gt_path, est_path = _files("360")
    gt, est = read_tum_trajectory(gt_path), read_tum_trajectory(est_path)
    assert ate(gt.stamps, gt.xyz, est.stamps, est.xyz, "se3").stats.mean == pytest.approx(0.88, abs=0.005)


def test_associate_keeps_pairs_within_max_diff() -> None:
    ref = np.array([0.0, 0.1, 0.2, 0.3, 0.4])
    est = np.array([0.005, 0.13, 0.31, 0.9])
    i_ref, i_est = match_stamps(ref, est, 0.02)
    assert list(i_ref) == [0, 3] and list(i_est) == [0, 2]


def test_se2_alignment_recovers_a_planar_rigid_motion() -> None:
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-3, 3, (50, 2)), np.zeros(50)])
    a = 0.7
    r = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    moved = pts @ r.T + np.array([1.0, -2.0, 0.0])
    r_est, t_est = umeyama(pts, moved, dims=2)
    assert np.allclose(r_est, r, atol=1e-9) and np.allclose(t_est, [1.0, -2.0, 0.0], atol=1e-9)
    stamps = np.arange(50.0)
    assert ate(stamps, moved, stamps, pts, "se2").stats.max < 1e-9
    assert ate(stamps, moved, stamps, pts, "none").stats.mean > 1.0


def test_planar_alignment_and_position_errors_as_the_app_uses_them() -> None:
    """The app's ATE: the SE(2) alignment over the frames with ground truth, the per-frame errors after
    it (nan where there is none) and their mean; the identity where too few frames have ground truth."""
    rng = np.random.default_rng(1)
    truth = np.column_stack([rng.uniform(-3, 3, (40, 2)), rng.uniform(-np.pi, np.pi, 40)])
    a, shift = -0.4, np.array([0.5, 2.0])
    c, s = np.cos(a), np.sin(a)
    est = np.column_stack([truth[:, :2] @ np.array([[c, -s], [s, c]]).T + shift, truth[:, 2] + a])
    truth[[3, 7]] = np.nan  # frames without ground truth
    r, t = planar_alignment(est, truth)
    moved = aligned_poses(est, r, t)
    errors = position_errors(moved[:, :2], truth[:, :2])
    assert np.isnan(errors[[3, 7]]).all() and np.nanmax(errors) < 1e-9
    assert np.allclose(np.delete(moved, [3, 7], axis=0), np.delete(truth, [3, 7], axis=0), atol=1e-9)
    assert mean_error(errors) < 1e-9 and mean_error(np.full(4, np.nan)) is None
    # The same errors as position_errors with the alignment given to it, and as ate with se2.
    assert np.allclose(position_errors(est[:, :2], truth[:, :2], r, t), errors, equal_nan=True)
    ok = ~np.isnan(truth).any(axis=1)
    stamps = np.arange(40.0)
    xyz = np.column_stack([truth[ok, :2], np.zeros(ok.sum())])
    assert ate(stamps[ok], xyz, stamps, np.column_stack([est[:, :2], np.zeros(40)]), "se2").stats.mean \
        == pytest.approx(mean_error(errors), abs=1e-12)
    few = np.full_like(truth, np.nan)
    few[:2] = truth[:2]
    r, t = planar_alignment(est, few)
    assert np.array_equal(r, np.eye(3)) and not t.any() and aligned_poses(est, r, t) is est


def test_evaluate_command_matches_evo(tmp_path) -> None:
    gt_path, est_path = _files("slam")
    out = subprocess.run([sys.executable, "-m", "app.cli", "evaluate", str(gt_path), str(est_path), "--align", "se3",
                          "--json"], capture_output=True, text=True, check=True)
    result = json.loads(out.stdout)
    assert result["ate"]["alignment"] == "se3"
    assert result["ate"]["mean"] == pytest.approx(_evo_ape(gt_path, est_path, True)["mean"], abs=1e-6)
    table = subprocess.run([sys.executable, "-m", "app.cli", "evaluate", str(gt_path), str(est_path)],
                           capture_output=True, text=True, check=True).stdout
    for key in ("max", "mean", "median", "min", "rmse", "sse", "std", "not aligned"):
        assert key in table
