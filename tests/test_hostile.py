"""The second hostile sweep (issue 21), inputs: every value a user's file or flag gives is checked where
it enters, and a bad one is one line naming the file (or key, or flag) and exit code 2, or the result
is correct. Settings (one table, slam.limits, for flags, sessions and run folders), camera files, depth
images, the front-end cache's key, timestamps, correct's trajectories, experiment's methods, score's
held-out check and evaluate's arithmetic. Each case drives the real command line on sequences
simulated here (tests/test_hostile_outputs.py: outputs, signals, processes, the server and the page)."""

from __future__ import annotations

import json
import math
import shutil
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import circle_pairs, refused, slamscope

from app.cli import main
from app.session import read_session
from slam.core.camera import Camera
from slam.core.errors import InputError
from slam.core.geometry import yaw_quat
from slam.core.trajectory import TumTrajectory
from slam.io.camera_file import load_camera_file
from slam.io.formats import format_tum_trajectory, read_tum_trajectory
from slam.limits import ALIGNMENTS, LIMITS, PRESET_NAMES
from slam.pipeline import RunSettings, run_settings_from_dict

REPO = Path(__file__).resolve().parent.parent
SESSION = REPO / "sessions" / "threshold-tuning.json"
CAMERA = {"width": 640, "height": 480, "fx": 520.9, "fy": 521.0, "cx": 325.1, "cy": 249.7}


def _copy(seq: Path, out: Path, odometry: bool = True, truth: bool = True) -> Path:
    """The sequence as a user's folder (not slamscope's output), with or without wheel odometry and ground truth."""
    shutil.copytree(seq, out)
    (out / "slamscope-output.json").unlink()
    if not odometry:
        (out / "odometry.txt").unlink()
    if not truth:
        (out / "groundtruth.txt").unlink()
    return out


def _frames(folder: Path, listing: str = "depth.txt") -> list[str]:
    return [ln.split()[1] for ln in (folder / listing).read_text().splitlines() if ln and not ln.startswith("#")]


# -- 1. one table of limits for every run setting -----------------------------------------------------------

def _flat(d: dict, prefix: str = "") -> set[str]:
    out = set()
    for k, v in d.items():
        out |= _flat(v, f"{prefix}{k}.") if isinstance(v, dict) and k not in ("topics",) else {f"{prefix}{k}"}
    return out


def test_every_run_setting_has_its_rule() -> None:
    from slam.eval.metrics import ALIGNMENTS as METRIC_ALIGNMENTS
    from slam.presets import PRESETS

    assert _flat(asdict(RunSettings())) == set(LIMITS)
    assert ALIGNMENTS == METRIC_ALIGNMENTS and PRESET_NAMES == PRESETS
    for key, rule in LIMITS.items():  # the defaults pass their own rules
        stage, _, name = key.partition(".")
        default = getattr(getattr(RunSettings(), stage), name) if name else getattr(RunSettings(), stage)
        assert rule.holds(default if not isinstance(default, Path) else str(default)), key


# (group.key, a value the CLI would refuse, what the message says)
BAD_SETTINGS = [
    ("segmentation.stride", 0, "a whole number from 1 to 1000"),
    ("backend.huber_k", 0, "a Huber threshold"),
    ("backend.odom_sigma_xy", 0, "a sigma in"),
    ("backend.odom_sigma_theta", 0.0, "a sigma in"),
    ("backend.prior_sigma_xy", 0, "a sigma in"),
    ("backend.measurement_scale", 1e308, "a scale in"),
    ("backend.odometry_scale", 0, "a scale in"),
    ("backend.relinearize_skip", 0, "a whole number from 1"),
    ("segmentation.cluster_tolerance", 0, "a distance above 0"),
    ("segmentation.min_box_iou", 5, "a share in [0, 1]"),
    ("backend.robust", "tukey", "one of 'none', 'huber', 'cauchy'"),
    ("backend.calibration_kernel", "tukey", "one of 'none', 'huber', 'cauchy'"),
    ("backend.calibration_significance", 1.0, "a probability in [0, 1)"),
    ("backend.calibration_tolerance", 0.7, "a scale error in [0, 0.5]"),
    ("backend.calibration_surface_sigma", 0, "a sigma above 0 metres"),
    ("backend.calibration_surface", "on", "true or false"),
    ("association.threshold", -1, "a distance above 0"),
    ("association.gate", 0, "a chi-square gate above 0"),
    ("detector.miss_rate", 1.5, "a probability in [0, 1]"),
    ("restamp", 1e12, "at most 1000"),
    ("depth_scale", -5, "units per metre above 0"),
    ("observation.min_range", 20.0, "below observation.max_range"),
    ("yolo.input_size", 16, "from 32 to 4096"),
    ("align", "se4", "null or one of"),
    ("association.mahalanobis", "yes", "true or false"),
]


def _with(settings: dict, key: str, value: object) -> dict:
    out = json.loads(json.dumps(settings))
    group, _, name = key.partition(".")
    if name:
        out.setdefault(group, {})[name] = value
    else:
        out[group] = value
    return out


@pytest.mark.parametrize("key,value,expected", BAD_SETTINGS, ids=[f"{k}={v}" for k, v, _ in BAD_SETTINGS])
def test_a_session_with_a_value_the_cli_refuses_is_refused(tmp_path: Path, capfd: pytest.CaptureFixture, key: str,
                                                           value: object, expected: str) -> None:
    d = json.loads(SESSION.read_text())
    d["settings"] = _with(d["settings"], key, value)
    d["sequence"] = str(REPO / "sessions")  # any path: the session is refused before it is opened
    path = tmp_path / "s.json"
    path.write_text(json.dumps(d))
    refused(capfd, ["app", str(path), "--port", "0"], str(path), f'"settings.{key}" must be ', expected)


@pytest.mark.parametrize("key,value,expected", BAD_SETTINGS, ids=[f"{k}={v}" for k, v, _ in BAD_SETTINGS])
def test_a_run_folder_with_a_value_the_cli_refuses_is_refused(small_run: dict[str, Path], tmp_path: Path,
                                                              capfd: pytest.CaptureFixture, key: str, value: object,
                                                              expected: str) -> None:
    rundir = tmp_path / "run"
    shutil.copytree(small_run["run"], rundir)
    settings = json.loads((rundir / "settings.json").read_text())
    (rundir / "settings.json").write_text(json.dumps(_with(settings, key, value)))
    refused(capfd, ["export-map", str(rundir), "--out", str(tmp_path / "map"), "--quiet"],
            str(rundir / "settings.json"), f'"{key}" must be ', expected)
    assert not (tmp_path / "map").exists()


@pytest.mark.parametrize("flag,value,key", [("--cluster-tolerance", "0", "segmentation.cluster_tolerance"),
                                            ("--assoc-threshold", "-1", "association.threshold"),
                                            ("--restamp", "1e12", "restamp"), ("--depth-scale", "-5", "depth_scale"),
                                            ("--gate", "0", "association.gate"),
                                            ("--false-positives", "1e9", "detector.false_positive_rate")])
def test_the_flag_and_the_files_say_the_same(flag: str, value: str, key: str, capsys: pytest.CaptureFixture) -> None:
    """One validator: the flag's message quotes the very rule a session's or a run folder's value meets."""
    with pytest.raises(SystemExit) as exit_:
        main(["run", "SEQ", "--out", "R", flag, value])
    assert exit_.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    rule = LIMITS[key]
    expected = getattr(rule, "rule", rule).expected
    assert len(err) == 1 and flag in err[0] and expected in err[0], err
    with pytest.raises(InputError, match=key.replace(".", r"\.")):
        run_settings_from_dict(_with(asdict(RunSettings()) | {"camera_file": None}, key, float(value)), "settings.json")


@pytest.mark.parametrize("schema", [0, -1, True, 1.0])
def test_a_session_schema_below_1_is_refused(tmp_path: Path, schema: object) -> None:
    d = json.loads(SESSION.read_text())
    d["schema"] = schema
    path = tmp_path / "s.json"
    path.write_text(json.dumps(d))
    with pytest.raises(InputError, match="expected an integer \"schema\" from 1"):
        read_session(path)


# -- 2. camera files ------------------------------------------------------------------------------------

BAD_CAMERAS = [
    ({"fx": -615}, "fx must be a focal length in pixels above 0"),
    ({"fx": 0}, "fx must be a focal length"),
    ({"fx": math.nan}, "fx must be a focal length"),
    ({"fx": True}, "fx must be a focal length"),
    ({"fx": 1e300}, "at most 100000"),
    ({"fy": "521"}, "fy must be a focal length"),
    ({"cx": 5000}, "cx must be the principal point's column, inside the image (0-640"),
    ({"cy": -1}, "cy must be the principal point's row"),
    ({"width": 640.5}, "width must be a whole number of pixels"),
    ({"width": 0}, "width must be a whole number of pixels from 1"),
    ({"height": None}, "height must be a whole number"),
    ({"distortion": ["a"]}, "distortion must be a list of 4, 5, 8, 12 or 14 numbers"),
    ({"distortion": [0.1] * 15}, "distortion must be a list of 4, 5, 8, 12 or 14 numbers"),
    ({"distortion": [0.1, 0.2]}, "distortion must be a list of 4, 5, 8, 12 or 14 numbers"),
    ({"distortion": 0.1}, "distortion must be a list"),
    ({"depth_scale": 0}, "depth_scale must be a number of depth units per metre above 0"),
]


@pytest.mark.parametrize("change,needle", BAD_CAMERAS, ids=[json.dumps(c) for c, _ in BAD_CAMERAS])
def test_a_bad_camera_json_is_one_line_before_the_run(small_run: dict[str, Path], tmp_path: Path,
                                                      capfd: pytest.CaptureFixture, change: dict, needle: str) -> None:
    camera = tmp_path / "camera.json"
    camera.write_text(json.dumps({**CAMERA, **change}))
    refused(capfd, ["run", str(small_run["seq"]), "--camera", str(camera), "--out", str(tmp_path / "run"), "--quiet",
                    "--no-cache"], str(camera), needle)
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize("count", [4, 5, 8, 12, 14])
def test_every_distortion_model_opencv_takes_is_read_and_used(tmp_path: Path, count: int) -> None:
    camera = tmp_path / "camera.json"
    camera.write_text(json.dumps({**CAMERA, "distortion": [0.01] * count}))
    read = load_camera_file(camera).camera
    assert len(read.distortion) == count
    grid = read.normalized_grid()  # OpenCV undistorts with it: no cv2.error
    assert grid.shape == (480, 640, 2) and np.isfinite(grid).all()


ORBSLAM = ("Camera.fx: 520.9\nCamera.fy: 521.0\nCamera.cx: 325.1\nCamera.cy: 249.7\nCamera.k1: 0.1\n"
           "Camera.k2: -0.2\nCamera.p1: 0.0\nCamera.p2: 0.0\nDepthMapFactor: 1000.0\n")


def test_an_orbslam_yaml_without_its_header_line_is_read_as_with_it(tmp_path: Path) -> None:
    with_header, without = tmp_path / "a.yaml", tmp_path / "b.yaml"
    with_header.write_text("%YAML:1.0\n" + ORBSLAM)
    without.write_text(ORBSLAM)
    a, b = load_camera_file(with_header), load_camera_file(without)
    assert a == b and b.depth_scale == 1000.0 and b.camera.distortion == (0.1, -0.2, 0.0, 0.0, 0.0)


@pytest.mark.parametrize("text,needles", [
    ("%YAML:1.0\nCamera.fx: [520.9\nCamera.fy: :: 1\n", ["c.yaml:3", "not an OpenCV YAML file"]),
    ("Camera.fx: [520.9\nCamera.fy: :: 1\n", ["c.yaml:2", "not an OpenCV YAML file"]),
    ("%YAML:1.0\nCamera.fy: 521.0\n", ["no Camera.fx"]),
    ("%YAML:1.0\nCamera.fx: abc\nCamera.fy: 1\nCamera.cx: 1\nCamera.cy: 1\n", ["Camera.fx must be a number"]),
    (ORBSLAM.replace("Camera.fx: 520.9", "Camera.fx: -520.9"), ["fx must be a focal length"]),
    (ORBSLAM + "Camera.width: 640.5\n", ["width must be a whole number"]),
    ("\x00\xff\xfe", ["c.yaml"]),
])
def test_a_broken_camera_yaml_is_one_line_and_no_opencv_lines(small_run: dict[str, Path], tmp_path: Path,
                                                              capfd: pytest.CaptureFixture, text: str,
                                                              needles: list[str]) -> None:
    camera = tmp_path / "c.yaml"
    camera.write_bytes(text.encode("latin-1"))
    refused(capfd, ["run", str(small_run["seq"]), "--camera", str(camera), "--out", str(tmp_path / "run"), "--quiet",
                    "--no-cache"], *needles)


@pytest.mark.parametrize("line,needle", [("520.9 521 325 249.7 0.1 0.2", "4 or 9 numbers"),
                                         ("-520.9 521 325 249.7", "fx must be a focal length"),
                                         ("520.9 521 9999 249.7", "cx must be the principal point"),
                                         ("nan 521 325 249.7", "fx must be a focal length")])
def test_a_bad_tum_camera_line_is_one_line(tmp_path: Path, line: str, needle: str) -> None:
    camera = tmp_path / "camera.txt"
    camera.write_text(line + "\n")
    with pytest.raises(InputError, match=needle) as e:
        load_camera_file(camera)
    assert str(camera) in str(e.value)


# -- 3. depth ------------------------------------------------------------------------------------------

@pytest.mark.parametrize("frame,detected", [(5, True), (0, False)])
def test_a_depth_png_of_another_size_is_named(small_run: dict[str, Path], tmp_path: Path, capfd: pytest.CaptureFixture,
                                              frame: int, detected: bool) -> None:
    seq = _copy(small_run["seq"], tmp_path / "seq")
    if not detected:  # a frame without a detection: its instances are blank, so nothing is detected there
        inst = seq / "instances" / Path(_frames(seq)[frame]).name
        cv2.imwrite(str(inst), np.zeros((480, 640), np.uint16))
    name = _frames(seq)[frame]
    cv2.imwrite(str(seq / name), np.full((240, 320), 5000, np.uint16))
    refused(capfd, ["run", str(seq), "--out", str(tmp_path / "run"), "--quiet", "--no-cache"], name,
            "the depth image is 320x240; expected 640x480")


def test_a_one_frame_sequence_is_refused(small_run: dict[str, Path], tmp_path: Path, capfd: pytest.CaptureFixture) -> None:
    seq = _copy(small_run["seq"], tmp_path / "seq", odometry=False)
    for listing in ("rgb.txt", "depth.txt"):
        lines = (seq / listing).read_text().splitlines()
        (seq / listing).write_text("\n".join([ln for ln in lines if ln.startswith("#")] + [lines[3]]) + "\n")
    refused(capfd, ["run", str(seq), "--out", str(tmp_path / "run"), "--quiet", "--no-cache"], str(seq),
            "has 1 frame; expected a sequence of at least 2 frames")


@pytest.fixture(scope="module")
def blank(small_run: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sequence without wheel odometry (so visual odometry runs) and with every depth PNG zero."""
    seq = _copy(small_run["seq"], tmp_path_factory.mktemp("blank") / "blank", odometry=False)
    for name in _frames(seq):
        cv2.imwrite(str(seq / name), np.zeros((480, 640), np.uint16))
    return seq


@pytest.mark.parametrize("truth", [True, False])
def test_all_zero_depth_says_so_and_counts_every_failure(blank: Path, tmp_path: Path, truth: bool) -> None:
    seq = blank
    if not truth:
        seq = tmp_path / "blank-no-truth"
        shutil.copytree(blank, seq)
        (seq / "groundtruth.txt").unlink()
    r = slamscope("run", str(seq), "--out", str(tmp_path / "run"), "--quiet", "--no-cache")
    assert r.returncode == 0 and "Traceback" not in r.stderr, r.stderr
    assert "hold no reading at all" in r.stderr
    assert "visual odometry failures: 29 of 30 frames" in r.stdout  # every frame after the first: no motion measured
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["visual_odometry"]["failures"] == 29 and metrics["landmarks"] == 0
    if truth:  # the estimate never moved: no alignment is possible, and the ATE says it is unaligned
        assert metrics["alignment"] == "none" and "alignment is not possible" in r.stderr
        assert np.isfinite(metrics["slam"]["ate_mean"])


def test_a_wrong_depth_scale_is_warned_from_the_depths_distribution(small_run: dict[str, Path], tmp_path: Path) -> None:
    # A simulated sequence (5000 per metre) read at 1000: a median of ~12 m, most of it beyond any RGB-D camera.
    r = slamscope("run", str(small_run["seq"]), "--out", str(tmp_path / "run"), "--depth-scale", "1000", "--quiet",
                  "--no-cache")
    assert r.returncode == 0 and "depth looks like TUM's 5000 per metre: try --depth-scale 5000" in r.stderr, r.stderr
    # The same depth in millimetres (a RealSense's) read at 200 per metre: a median of ~10 m.
    mm = _copy(small_run["seq"], tmp_path / "realsense")
    for name in _frames(mm):
        metres = cv2.imread(str(mm / name), cv2.IMREAD_UNCHANGED).astype(np.float64) / 5000.0
        cv2.imwrite(str(mm / name), np.rint(metres * 1000.0).astype(np.uint16))
    from slam.io.sources import depth_scale_hint, open_sequence

    hint = depth_scale_hint(open_sequence(mm, depth_scale=200))
    assert hint is not None and "depth looks like millimetres: try --depth-scale 1000" in hint
    assert depth_scale_hint(open_sequence(mm, depth_scale=1000)) is None
    assert depth_scale_hint(open_sequence(small_run["seq"])) is None


# -- 4. the front-end cache's key covers the images ---------------------------------------------------------

def test_a_depth_image_changed_in_place_is_not_served_from_the_cache(small_run: dict[str, Path], tmp_path: Path) -> None:
    seq, cache = _copy(small_run["seq"], tmp_path / "seq"), tmp_path / "cache"
    assert main(["run", str(seq), "--out", str(tmp_path / "a"), "--quiet", "--cache-dir", str(cache)]) == 0
    before = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert before["landmarks"] > 0
    for name in _frames(seq):  # zeroed in place: the lists, and so the old key, unchanged
        cv2.imwrite(str(seq / name), np.zeros((480, 640), np.uint16))
    assert main(["run", str(seq), "--out", str(tmp_path / "b"), "--quiet", "--cache-dir", str(cache)]) == 0
    after = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert after["landmarks"] == 0 and after["observations"] == 0
    assert len(list(cache.glob("frontend-*"))) == 2


# -- 5. timestamps ----------------------------------------------------------------------------------------

def test_restamp_beyond_a_kilohertz_is_refused(small_run: dict[str, Path], capsys: pytest.CaptureFixture) -> None:
    with pytest.raises(SystemExit):
        main(["run", str(small_run["seq"]), "--out", "R", "--restamp", "1e12"])
    assert "--restamp" in capsys.readouterr().err
    from slam.io.reading import checked_rate

    with pytest.raises(InputError, match="at most 1000"):
        checked_rate(1e12)
    assert checked_rate(1000) == 1000.0


@pytest.mark.parametrize("listing", ["associations.txt", "rgb.txt", "depth.txt"])
def test_a_line_listed_twice_is_refused(small_run: dict[str, Path], tmp_path: Path, capfd: pytest.CaptureFixture,
                                        listing: str) -> None:
    seq = _copy(small_run["seq"], tmp_path / "seq")
    if listing == "associations.txt":
        rgb, depth = [ln.split() for ln in (seq / "rgb.txt").read_text().splitlines() if not ln.startswith("#")], \
            [ln.split() for ln in (seq / "depth.txt").read_text().splitlines() if not ln.startswith("#")]
        lines = [f"{a[0]} {a[1]} {b[0]} {b[1]}" for a, b in zip(rgb, depth, strict=True)]
    else:
        lines = (seq / listing).read_text().splitlines()
    lines.insert(8, lines[7])
    (seq / listing).write_text("\n".join(lines) + "\n")
    line = refused(capfd, ["run", str(seq), "--out", str(tmp_path / "run"), "--quiet", "--no-cache"], listing)
    assert "listed again" in line or "expected each frame at its own time" in line


# -- 6. correct's trajectories ------------------------------------------------------------------------------

def _trajectory(path: Path, x: np.ndarray, n: int = 60) -> Path:
    t = np.arange(n) / 30.0
    path.write_text(format_tum_trajectory(TumTrajectory(t, np.column_stack([x, 0.1 * t, np.zeros(n)]),
                                                        yaw_quat(np.zeros(n)))))
    return path


STEPS = {"i*1e300": lambda i: i * 1e300, "constant 1e300": lambda i: np.full(len(i), 1e300),
         "50 m a frame": lambda i: 50.0 * i}


@pytest.mark.parametrize("which", ["estimate", "odometry"])
@pytest.mark.parametrize("case", sorted(STEPS))
def test_correct_refuses_a_trajectory_no_robot_drives(tmp_path: Path, capfd: pytest.CaptureFixture, which: str,
                                                      case: str) -> None:
    good = _trajectory(tmp_path / "good.txt", 0.3 * np.arange(60) / 30.0)
    bad = _trajectory(tmp_path / "bad.txt", STEPS[case](np.arange(60).astype(float)))
    est, odo = (bad, good) if which == "estimate" else (good, bad)
    out = tmp_path / "out.txt"
    line = refused(capfd, ["correct", str(est), "--odometry", str(odo), "--model", "paper-room", "--out", str(out)],
                   str(bad))
    assert "from the origin" in line or "m/s" in line or "not finite" in line, line
    assert not out.exists()


def test_correct_never_writes_nan_rows(small_run: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "c.txt"
    assert main(["correct", str(small_run["run"] / "estimate.txt"), "--odometry", str(small_run["run"] / "odometry.txt"),
                 "--model", "paper-room", "--out", str(out)]) == 0
    assert np.isfinite(read_tum_trajectory(out).xyz).all() and "nan" not in out.read_text()


def test_correct_of_a_run_folder_refuses_an_odometry_it_would_ignore(small_run: dict[str, Path], tmp_path: Path,
                                                                      capfd: pytest.CaptureFixture) -> None:
    odo = _trajectory(tmp_path / "odo.txt", np.zeros(60))
    refused(capfd, ["correct", str(small_run["run"]), "--odometry", str(odo), "--out", str(tmp_path / "c.txt")],
            f"--odometry {odo}", "a run folder brings its own wheel odometry")


def test_an_odometry_a_model_does_not_read_is_said_to_be_unused(small_run: dict[str, Path], tmp_path: Path,
                                                                capfd: pytest.CaptureFixture) -> None:
    capfd.readouterr()
    assert main(["correct", str(small_run["run"] / "estimate.txt"), "--odometry", str(small_run["run"] / "odometry.txt"),
                 "--model", "pioneer", "--out", str(tmp_path / "c.txt")]) == 0
    assert "not used: pioneer.pt reads no odometry" in capfd.readouterr().err


# -- 7. experiment's methods, score's held-out trajectories --------------------------------------------------

@pytest.mark.parametrize("methods,needle", [("", "no method"), (",", "no method"), (" , ,", "no method"),
                                            ("stacked,stacked", "'stacked' is listed twice"),
                                            ("shallow:5,shallow", "'shallow' is listed twice")])
def test_experiment_refuses_an_empty_or_repeated_method_list(tmp_path: Path, capfd: pytest.CaptureFixture,
                                                             methods: str, needle: str) -> None:
    refused(capfd, ["experiment", str(tmp_path), "--out", str(tmp_path / "e"), "--methods", methods], "--methods", needle)
    assert not (tmp_path / "e").exists()


def test_score_warns_of_the_models_own_training_trajectories(tmp_path: Path, capfd: pytest.CaptureFixture) -> None:
    from model.dataset import write_dataset

    shipped = REPO / "model" / "shipped" / "pioneer.json"
    trained_on = json.loads(shipped.read_text())["train"][:2]
    pairs = circle_pairs(0, 3)
    for pair, name in zip(pairs, [*trained_on, "held-out"], strict=True):
        pair.name = name
    write_dataset(tmp_path / "ds", pairs, {"generator": "test"})
    capfd.readouterr()
    assert main(["score", str(tmp_path / "ds"), "--model", f"pioneer={shipped.with_suffix('.pt')}", "--out",
                 str(tmp_path / "s")]) == 0
    err = capfd.readouterr().err
    assert "trained or validated on 2 of these 3 trajectories" in err and trained_on[0] in err
    assert "not held out" in (tmp_path / "s" / "scores.md").read_text()


# -- 8. evaluate ------------------------------------------------------------------------------------------

def test_evaluate_lets_no_numpy_warning_through(small_run: dict[str, Path], tmp_path: Path,
                                                capfd: pytest.CaptureFixture) -> None:
    est = read_tum_trajectory(small_run["run"] / "estimate.txt")
    big = tmp_path / "big.txt"
    big.write_text(format_tum_trajectory(TumTrajectory(est.stamps, est.xyz * 1e200, est.quat)))
    refused(capfd, ["evaluate", str(small_run["run"] / "groundtruth.txt"), str(big)], "positions too large to compute with")


def test_a_camera_is_what_its_file_says(tmp_path: Path) -> None:
    """The checks leave a good file as it was (integral floats as JSON may write them included)."""
    camera = tmp_path / "camera.json"
    camera.write_text(json.dumps({**CAMERA, "width": 640.0, "distortion": [0.0] * 5, "depth_scale": 1000}))
    read = load_camera_file(camera)
    assert read.camera == Camera(640, 480, 520.9, 521.0, 325.1, 249.7, (0.0,) * 5) and read.depth_scale == 1000.0
