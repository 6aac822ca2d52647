"""Real recordings from other sensors (issue 11, section 3): ORB-SLAM2-style folders from a RealSense
(millimetre depth in depths/, associations.txt, stamps out of order, an ORB-SLAM2 camera YAML),
degenerate frames that must never end a run (zero depth, a black image, a 2 m jump, a landmark seen
once at range ~0), and handheld (non-planar) cameras.

Every fixture is built here: a short simulated sequence rewritten into each layout, with real
open3d odometry and gtsam back-ends (no mocks)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import gtsam
import numpy as np
import pytest
from conftest import assert_clean_error, slamscope

from slam.backend.batch import batch_solve
from slam.backend.factors import BackendSettings, odometry_noise
from slam.backend.isam2 import ISAM2Backend
from slam.backend.solve import resolve, solve
from slam.core.errors import InputError
from slam.core.geometry import camera_poses_from_base, matrix_to_quat, quat_to_matrix
from slam.core.progress import SILENT
from slam.core.trajectory import TumTrajectory
from slam.core.types import Association, FrameRecord, FrontEnd, Observation
from slam.frontend.detect import SimulatedDetectorSettings
from slam.frontend.visual_odometry import RgbdOdometry, VisualOdometrySettings
from slam.io.camera_file import load_camera_file
from slam.io.formats import format_tum_trajectory, read_tum_trajectory
from slam.io.sources import depth_scale_hint, open_sequence
from slam.pipeline import RunSettings, run
from slam.sim.simulate import SimulationSettings, simulate

FRAMES = 20


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """20 frames of paper-room (objects in view from the first frame)."""
    out = tmp_path_factory.mktemp("seq") / "paper"
    return simulate(SimulationSettings(world="paper-room", trajectory="loop", frames=FRAMES, seed=3), out, progress=SILENT)


def _frames(folder: Path, listing: str) -> list[str]:
    return [ln.split()[1] for ln in (folder / listing).read_text().splitlines() if ln and not ln.startswith("#")]


def handheld(base: Path, out: Path, wheel_odometry: bool = False) -> Path:
    """The simulated sequence as a folder without wheel odometry (so the run uses visual odometry)."""
    shutil.copytree(base, out)
    (out / "slamscope-output.json").unlink(missing_ok=True)
    if not wheel_odometry:
        (out / "odometry.txt").unlink()
    return out


def _run(sequence: Path, tmp: Path, settings: RunSettings | None = None) -> tuple[dict, Path]:
    out = tmp / f"run-{sequence.name}"
    metrics, _ = run(sequence, out, settings or RunSettings(), use_cache=False, progress=SILENT)
    return metrics, out


def _records(out: Path) -> list[dict]:
    return [json.loads(line) for line in (out / "records" / "frames.jsonl").read_text().splitlines()]


# --- the ORB-SLAM2 / RealSense layout -----------------------------------------------------------------


@pytest.fixture(scope="module")
def realsense(base: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The layout ORB-SLAM2 users make from a RealSense: depth in millimetres under depths/, lists
    whose stamps are each frame's time since the one before (not increasing, as the capture script
    of Taeyoung96/Make-ORB-SLAM2-RGBD-dataset writes them), associations.txt, no ground truth, no
    odometry, an ORB-SLAM2 camera YAML."""
    out = tmp_path_factory.mktemp("rs") / "realsense"
    (out / "rgb").mkdir(parents=True)
    (out / "depths").mkdir()
    shutil.copytree(base / "instances", out / "instances")  # the simulated detector reads the object ids
    shutil.copy(base / "world.json", out / "world.json")
    rgb_lines, depth_lines, assoc = ["# rgb maps"], ["# depth maps"], []
    rng = np.random.default_rng(0)
    for i, (rgb, depth) in enumerate(zip(_frames(base, "rgb.txt"), _frames(base, "depth.txt"), strict=True)):
        name = Path(depth).name
        shutil.copy(base / rgb, out / "rgb" / name)
        metres = cv2.imread(str(base / depth), cv2.IMREAD_UNCHANGED).astype(np.float64) / 5000.0
        cv2.imwrite(str(out / "depths" / name), np.rint(metres * 1000.0).astype(np.uint16))
        stamp = f"{0.0166 + rng.normal(0, 0.004):.10f}".zfill(16) if i else "0.00585412979126"
        rgb_lines.append(f"{stamp} rgb/{name}")
        depth_lines.append(f"{stamp} depths/{name}")
        assoc.append(f"{stamp} rgb/{name} {stamp} depths/{name}")
    (out / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (out / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    (out / "associations.txt").write_text("\n".join(assoc) + "\n")
    (out / "camera.yaml").write_text(
        "%YAML:1.0\n\n# ORB-SLAM2 settings\nCamera.fx: 520.9\nCamera.fy: 521.0\nCamera.cx: 325.1\nCamera.cy: 249.7\n\n"
        "Camera.k1: 0.0\nCamera.k2: 0.0\nCamera.p1: 0.0\nCamera.p2: 0.0\nCamera.k3: 0.0\n\nCamera.fps: 30.0\n"
        "Camera.bf: 40.0\nCamera.RGB: 1\nThDepth: 40.0\nDepthMapFactor: 1000.0\n")
    (out / "camera.json").write_text(json.dumps({"width": 640, "height": 480, "fx": 520.9, "fy": 521.0, "cx": 325.1,
                                                 "cy": 249.7}))
    return out


def test_stamps_out_of_order_name_the_line_and_the_restamp_option(realsense: Path) -> None:
    r = slamscope("run", str(realsense), "--out", str(realsense.parent / "run-unordered"), "--quiet")
    assert_clean_error(r, "associations.txt:", "increasing order", "--restamp HZ")
    assert not (realsense.parent / "run-unordered").exists()


def test_realsense_layout_runs_with_depth_scale_and_restamp(realsense: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    r = slamscope("run", str(realsense), "--out", str(out), "--depth-scale", "1000", "--camera",
                  str(realsense / "camera.json"), "--restamp", "30", "--quiet", cache=tmp_path / "cache")
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr and "depth looks like" not in r.stderr
    assert "odometry: visual" in r.stdout and "visual odometry failures: 0 of 20 frames" in r.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["frames"] == FRAMES and metrics["landmarks"] > 0 and metrics["visual_odometry"]["failures"] == 0
    stamps = [rec["stamp"] for rec in _records(out)]
    assert stamps == pytest.approx(np.arange(FRAMES) / 30.0)
    settings = json.loads((out / "settings.json").read_text())
    assert settings["depth_scale"] == 1000.0 and settings["restamp"] == 30.0


def test_depth_scale_from_the_flag_the_camera_file_or_the_default(realsense: Path, base: Path, tmp_path: Path) -> None:
    truth = open_sequence(base).frame(3).depth()
    flag = open_sequence(realsense, realsense / "camera.json", depth_scale=1000, restamp=30)
    assert flag.depth_scale == 1000 and np.allclose(flag.frame(3).depth(), truth, atol=6e-4)  # mm rounding
    yaml = open_sequence(realsense, realsense / "camera.yaml", restamp=30)  # DepthMapFactor: 1000
    assert yaml.depth_scale == 1000 and yaml.camera.fx == 520.9 and yaml.camera.distortion == ()
    own = tmp_path / "own.json"
    own.write_text(json.dumps({**json.loads((realsense / "camera.json").read_text()), "depth_scale": 1000}))
    assert open_sequence(realsense, own, restamp=30).depth_scale == 1000
    assert open_sequence(realsense, own, depth_scale=500, restamp=30).depth_scale == 500  # the flag wins
    assert open_sequence(base).depth_scale == 5000  # TUM's, as before


def test_a_plainly_wrong_depth_scale_is_named(realsense: Path, base: Path, tmp_path: Path) -> None:
    # A handheld capture of a desk, as the RealSense one: a slanted surface 0.6-1.0 m away, in millimetres.
    desk = tmp_path / "desk"
    (desk / "rgb").mkdir(parents=True)
    (desk / "depths").mkdir()
    rows = np.linspace(600, 1000, 480)[:, None] * np.ones((1, 640))
    for i in range(3):
        cv2.imwrite(str(desk / "rgb" / f"{i}.png"), np.full((480, 640, 3), 90, np.uint8))
        cv2.imwrite(str(desk / "depths" / f"{i}.png"), np.rint(rows + 10 * i).astype(np.uint16))
    (desk / "associations.txt").write_text("".join(f"{i / 30:.6f} rgb/{i}.png {i / 30:.6f} depths/{i}.png\n"
                                                   for i in range(3)))
    hint = depth_scale_hint(open_sequence(desk))  # read as TUM's 5000 per metre: 0.16 m
    assert hint is not None and "depth looks like millimetres: try --depth-scale 1000" in hint and "\n" not in hint
    assert depth_scale_hint(open_sequence(desk, depth_scale=1000)) is None
    assert depth_scale_hint(open_sequence(realsense, realsense / "camera.yaml", restamp=30)) is None
    assert depth_scale_hint(open_sequence(base)) is None
    too_far = depth_scale_hint(open_sequence(base, depth_scale=100))  # TUM's depth read at 100 per metre: 128 m
    assert too_far is not None and "--depth-scale 5000" in too_far
    # A run says so as it starts and keeps it in metrics.json (a world without objects: the simulated
    # detector, which finds nothing, stands in for YOLO).
    (desk / "world.json").write_text(json.dumps({"objects": []}))
    (desk / "instances").mkdir()
    for i in range(3):
        cv2.imwrite(str(desk / "instances" / f"{i}.png"), np.zeros((480, 640), np.uint16))
    metrics, _ = _run(desk, tmp_path)
    assert any("depth looks like millimetres: try --depth-scale 1000" in w for w in metrics["warnings"])


def test_orbslam_yaml_and_bad_camera_files_are_named(tmp_path: Path) -> None:
    good = tmp_path / "d435.yaml"
    good.write_text("%YAML:1.0\nCamera.fx: 615.0\nCamera.fy: 615.0\nCamera.cx: 320.0\nCamera.cy: 240.0\n"
                    "Camera.k1: 0.1\nCamera.k2: -0.2\nCamera.p1: 0.0\nCamera.p2: 0.0\nDepthMapFactor: 1000.0\n")
    cam = load_camera_file(good)
    assert (cam.camera.fx, cam.camera.cx, cam.depth_scale) == (615.0, 320.0, 1000.0)
    assert cam.camera.distortion == (0.1, -0.2, 0.0, 0.0, 0.0) and (cam.camera.width, cam.camera.height) == (640, 480)
    missing = tmp_path / "missing.yaml"
    missing.write_text("%YAML:1.0\nCamera.fx: 615.0\nCamera.fy: 615.0\nCamera.cx: 320.0\n")
    with pytest.raises(InputError, match=r"missing.yaml: no Camera.cy"):
        load_camera_file(missing)
    zero = tmp_path / "zero.json"
    zero.write_text(json.dumps({"width": 640, "height": 480, "fx": 1, "fy": 1, "cx": 1, "cy": 1, "depth_scale": 0}))
    with pytest.raises(InputError, match=r"zero.json: depth_scale must be a number of depth units per metre above 0"):
        load_camera_file(zero)
    r = slamscope("run", str(tmp_path), "--out", str(tmp_path / "run"), "--depth-scale", "0")
    assert_clean_error(r, "--depth-scale")


def test_restamp_pairs_lists_by_line_and_sets_recorded_poses_aside(base: Path, tmp_path: Path) -> None:
    seq = handheld(base, tmp_path / "lists", wheel_odometry=True)
    lines = (seq / "rgb.txt").read_text().splitlines()
    lines[4], lines[5] = lines[5], lines[4]  # out of order: without --restamp, refused with the line
    (seq / "rgb.txt").write_text("\n".join(lines) + "\n")
    (seq / "depth.txt").write_text("\n".join(lines).replace("rgb/", "depth/") + "\n")
    with pytest.raises(InputError, match=r"rgb.txt:6: .* increasing order, or re-stamp .* --restamp HZ"):
        open_sequence(seq)
    s = open_sequence(seq, restamp=15)
    assert len(s) == FRAMES and np.allclose(s.stamps, np.arange(FRAMES) / 15)
    assert s.frame(3).load_depth is not None and Path(s._depth[3]).name == Path(s._rgb[3]).name
    # The recorded poses' clock is not the new one: not used, and said so.
    assert s.ground_truth is None and s.odometry is None and s.odometry_source == "none"
    assert any("groundtruth.txt and odometry.txt not used" in w for w in s.warnings)


# --- degenerate frames --------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def degenerate(base: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path, Path]:
    """Frame 5 has no depth at all, frame 10 a black colour image, frame 14 an object whose depth reads
    8 cm (a finger on the lens). The code before this issue ended the run at the black frame
    (IndeterminateSystemException: the odometry was NaN)."""
    seq = handheld(base, tmp_path_factory.mktemp("degenerate") / "degenerate")
    depth, rgb = _frames(seq, "depth.txt"), _frames(seq, "rgb.txt")
    cv2.imwrite(str(seq / depth[5]), np.zeros((480, 640), np.uint16))
    cv2.imwrite(str(seq / rgb[10]), np.zeros((480, 640, 3), np.uint8))
    instances = cv2.imread(str(seq / "instances" / Path(depth[14]).name), cv2.IMREAD_UNCHANGED)
    ids, counts = np.unique(instances[instances > 0], return_counts=True)
    near = cv2.imread(str(seq / depth[14]), cv2.IMREAD_UNCHANGED)
    near[instances == ids[np.argmax(counts)]] = 400  # 0.08 m at 5000 per metre
    cv2.imwrite(str(seq / depth[14]), near)
    metrics, out = _run(seq, seq.parent)
    return metrics, out, seq


def test_a_frame_of_zero_depth_gets_a_weak_motion_prior(degenerate: tuple[dict, Path, Path]) -> None:
    metrics, out, _ = degenerate
    vo = metrics["visual_odometry"]
    assert 5 in vo["frames"] and vo["reasons"].get("no depth") == 1
    records = _records(out)
    assert records[5]["odometry_failure"].startswith("no depth")
    assert records[5]["odometry"] == records[4]["odometry"]  # no motion, not a confident one: see the prior
    s = BackendSettings()
    assert np.allclose(odometry_noise(s, np.zeros(3), weak=True).sigmas(), [s.weak_sigma_xy] * 2 + [s.weak_sigma_theta])
    # The frame after registers against frame 4 (the last good one): the chain goes on.
    assert records[6].get("odometry_failure") is None
    assert any("visual odometry failed on" in w for w in metrics["warnings"])


def test_a_black_image_never_ends_the_run(degenerate: tuple[dict, Path, Path]) -> None:
    metrics, out, _ = degenerate
    assert metrics["frames"] == FRAMES and (out / "estimate.txt").is_file()
    assert 10 in metrics["visual_odometry"]["frames"] and metrics["visual_odometry"]["reasons"]["no image contrast"] == 1
    assert metrics["visual_odometry"]["failures"] == 2  # frames 5 and 10, nothing else
    estimate = read_tum_trajectory(out / "estimate.txt")
    assert np.isfinite(estimate.xyz).all()
    assert metrics["slam"]["ate_mean"] < 0.1  # SE(2)-aligned; the weak priors did not throw the trajectory off


def test_an_observation_at_an_implausible_range_is_rejected(degenerate: tuple[dict, Path, Path]) -> None:
    metrics, out, _ = degenerate
    record = _records(out)[14]
    observed = {o["detection"] for o in record["observations"]}
    near = [k for k, c in enumerate(record["clusters"]) if c is not None and np.hypot(*c["centroid"][:2]) < 0.25]
    assert near and not set(near) & observed
    assert metrics["observations_rejected"] >= 1


@pytest.fixture(scope="module")
def jump(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    """The camera teleports 2 m forward between frames 7 and 8 (frames dropped). open3d's odometry
    reports a few centimetres there with success, which the code before took as the motion."""
    tmp = tmp_path_factory.mktemp("jump")
    n = 16
    x = 0.015 * np.arange(n) + np.where(np.arange(n) >= 8, 2.0, 0.0)
    xyz, quat = camera_poses_from_base(np.column_stack([x, np.zeros(n), np.zeros(n)]))
    (tmp / "path.txt").write_text(format_tum_trajectory(TumTrajectory(np.arange(n) / 30.0, xyz, quat)))
    seq = simulate(SimulationSettings(world="around", trajectory_from=str(tmp / "path.txt"), frames=n, seed=4),
                   tmp / "jump", progress=SILENT)
    (seq / "odometry.txt").unlink()
    # Only the odometry matters here; with nothing detected the objects 0.5 m away are not clustered (slow).
    return _run(seq, tmp, RunSettings(detector=SimulatedDetectorSettings(miss_rate=1.0, false_positive_rate=0.0)))


def test_a_2m_jump_is_caught_and_gets_a_weak_prior(jump: tuple[dict, Path]) -> None:
    metrics, out = jump
    assert metrics["visual_odometry"]["frames"] == [8]
    records = _records(out)
    assert "depth does not confirm" in records[8]["odometry_failure"]
    assert records[8]["odometry"] == records[7]["odometry"]
    steps = np.linalg.norm(np.diff([r["odometry"][:2] for r in records], axis=0), axis=1)
    assert steps.max() < 0.05  # the bad registration's motion was not taken


def test_an_odometry_jump_beyond_a_frames_reach_is_a_failure(base: Path) -> None:
    seq = open_sequence(base)
    # Frames 0 and 6 are ~8 cm apart; allowed 1 cm a frame, the registration is a jump.
    vo = RgbdOdometry(seq.camera, VisualOdometrySettings(max_step=0.01))
    assert vo.step(seq.frame(0).rgb(), seq.frame(0).depth()).failure is None
    step = vo.step(seq.frame(6).rgb(), seq.frame(6).depth())
    assert step.failure is not None and step.failure.startswith("jump (") and np.all(step.delta == 0)


# --- the back-end's last line of defence ----------------------------------------------------------------


def _obs(k: int, rng: float, bearing: float, label: str = "bottle") -> Observation:
    return Observation(k, label, rng, bearing, 0.05, 0.02)


def _edge_case() -> tuple[list[np.ndarray], list[list[Observation]], list[list[Association]]]:
    """Three frames seeing a bottle; frame 1 also sees a cup once at range 0 (the near edge of the
    sensor's range), which leaves the cup's bearing undetermined."""
    odometry = [np.zeros(3), np.array([0.1, 0.0, 0.0]), np.array([0.2, 0.0, 0.0])]
    obs = [[_obs(0, 2.0, 0.3)], [_obs(0, 1.9, 0.31), _obs(1, 0.0, 0.0, "cup")], [_obs(0, 1.8, 0.33)]]
    assocs = [[Association(0, 0, True, np.nan)], [Association(0, 0, False, 0.1), Association(1, 1, True, np.nan)],
              [Association(0, 0, False, 0.1)]]
    return odometry, obs, assocs


def test_isam2_repairs_a_landmark_seen_once_at_the_edge() -> None:
    odometry, obs, assocs = _edge_case()
    backend = ISAM2Backend()
    for i in range(3):
        delta = None if i == 0 else odometry[i] - odometry[i - 1]
        backend.add_frame(delta, odometry[i], obs[i], assocs[i])  # the code before: RuntimeError at frame 1
        if i == 1:
            assert backend.dropped == {1} and backend.removed == {1}
    assert [(r.frame, r.variable) for r in backend.repairs] == [(1, "l1")]
    assert backend.landmark_ids == [0] and np.isfinite(backend.trajectory()).all()
    assert backend.landmark_positions()[0] == pytest.approx([2.0 * np.cos(0.3), 2.0 * np.sin(0.3)], abs=0.05)


def test_batch_repairs_a_landmark_seen_once_at_the_edge() -> None:
    odometry, obs, assocs = _edge_case()
    guess = {0: np.array([1.91, 0.59]), 1: np.array([0.1, 0.0])}  # the cup's guess: the pose itself
    result = batch_solve(np.diff(odometry, axis=0), odometry[0], np.array(odometry), obs, assocs, guess,
                         covariances=True)
    assert [(r.frame, r.variable) for r in result.repairs] == [(1, "l1")]
    assert set(result.landmarks) == set(result.covariances) == {0}
    assert np.isfinite(result.poses).all() and not np.allclose(result.poses, odometry)  # it did optimise


def test_solve_and_resolve_carry_on_past_an_indeterminate_frame() -> None:
    odometry, obs, _ = _edge_case()
    records = [FrameRecord(i, i / 30, odometry[i], [], [], obs[i]) for i in range(3)]
    frontend = FrontEnd(records, {}, "edge")
    for solution in (solve(frontend), resolve(frontend, np.array(odometry))):
        assert [lm.label for lm in solution.landmarks] == ["bottle"]
        assert [r.variable for r in solution.repairs] == ["l1"]
        assert all(a.landmark in {lm.id for lm in solution.landmarks} for r in solution.records for a in r.associations)


def test_indeterminate_errors_are_told_apart_from_others() -> None:
    from slam.backend.factors import indeterminate_variable

    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    graph.add(gtsam.BetweenFactorPose2(gtsam.symbol("x", 0), gtsam.symbol("x", 7), gtsam.Pose2(),
                                       gtsam.noiseModel.Isotropic.Sigma(3, 1.0)))
    values.insert(gtsam.symbol("x", 0), gtsam.Pose2())
    values.insert(gtsam.symbol("x", 7), gtsam.Pose2())
    with pytest.raises(RuntimeError) as caught:  # no prior: a gauge freedom gtsam cannot eliminate
        graph.linearize(values).eliminateMultifrontal()
    assert indeterminate_variable(caught.value) in {("x", 0), ("x", 7)}
    assert indeterminate_variable(RuntimeError("something else")) is None
    assert indeterminate_variable(ValueError("Indeterminate linear system (Symbol: x1)")) is None


# --- handheld cameras ---------------------------------------------------------------------------------------


def test_a_non_planar_ground_truth_is_warned_about(base: Path, tmp_path: Path) -> None:
    seq = handheld(base, tmp_path / "bobbing", wheel_odometry=True)
    gt = read_tum_trajectory(seq / "groundtruth.txt")
    t = np.linspace(0, 2 * np.pi, len(gt))
    pitch = np.radians(30) * np.sin(t)
    tilt = np.array([[[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]] for a in pitch])
    quat = matrix_to_quat(quat_to_matrix(gt.quat) @ tilt)  # about the camera's x axis: looking up and down
    xyz = gt.xyz + np.column_stack([np.zeros((len(gt), 2)), 0.45 * np.sin(t)])
    (seq / "groundtruth.txt").write_text(format_tum_trajectory(TumTrajectory(gt.stamps, xyz, quat)))
    metrics, _ = _run(seq, tmp_path)
    planar = metrics["planarity"]
    assert planar["source"] == "ground truth" and not planar["planar"]
    assert planar["height_offset_max_m"] == pytest.approx(0.45, abs=0.02) and planar["pitch_max_deg"] > 25
    warning = next(w for w in metrics["warnings"] if "not on a planar robot" in w)
    assert "ground truth" in warning and "0.45 m off its mean height" in warning and "pitches up to 3" in warning
    assert metrics["frames"] == FRAMES  # it still runs


def test_a_rolling_handheld_camera_is_warned_about_from_visual_odometry(base: Path, tmp_path: Path) -> None:
    """No ground truth: the figures come from the visual odometry's SE(3) estimate. Turning every
    image about the principal point is what a camera rolling about its optical axis sees."""
    seq = handheld(base, tmp_path / "rolling")
    (seq / "groundtruth.txt").unlink()
    cam = json.loads((seq / "camera.json").read_text())
    for i, (rgb, depth) in enumerate(zip(_frames(seq, "rgb.txt"), _frames(seq, "depth.txt"), strict=True)):
        turn = cv2.getRotationMatrix2D((cam["cx"], cam["cy"]), 30.0 * i / (FRAMES - 1), 1.0)
        for path, interpolation in ((seq / rgb, cv2.INTER_LINEAR), (seq / depth, cv2.INTER_NEAREST),
                                    (seq / "instances" / Path(depth).name, cv2.INTER_NEAREST)):
            image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            cv2.imwrite(str(path), cv2.warpAffine(image, turn, (640, 480), flags=interpolation))
    metrics, _ = _run(seq, tmp_path)
    planar = metrics["planarity"]
    assert planar["source"] == "visual odometry" and not planar["planar"]
    assert planar["roll_max_deg"] == pytest.approx(30, abs=4) and planar["height_offset_max_m"] < 0.3
    assert any("not on a planar robot (from the visual odometry)" in w for w in metrics["warnings"])
