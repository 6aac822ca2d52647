"""Fuzzing the readers of users' files: random bytes and mutations of valid files give the readers'
InputError (one line naming the file) or a result, never another exception.

Readers: rgb.txt / depth.txt (slam.fileio.read_file_list), groundtruth.txt / odometry.txt
(slam.fileio.read_tum_trajectory), a whole TUM folder's lists as slam.sources opens them (the
rgb/depth association, the ground truth and odometry at the frames), ORB-SLAM2's associations.txt,
world JSON (slam.sim.world), session JSON (app.session), a checkpoint's JSON (model.checkpoint),
camera files (JSON, ORB-SLAM2 YAML, TUM's line), run folders' and sessions' settings (slam.limits)
and the odometry `correct` reads beside an estimate. Derandomised and bounded, so that
CI sees the same examples every run and the whole file takes well under a minute.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.session import read_session
from model.checkpoint import load_checkpoint
from slam.core.errors import InputError
from slam.core.geometry import camera_poses_from_base, yaw_quat
from slam.core.trajectory import TumTrajectory
from slam.io.camera_file import load_camera_file
from slam.io.formats import format_file_list, format_tum_trajectory, read_file_list, read_tum_trajectory
from slam.io.sources import open_sequence
from slam.limits import LIMITS
from slam.pipeline import RunSettings, run_settings_from_dict
from slam.sim.world import load_world

REPO = Path(__file__).resolve().parent.parent
FUZZ = settings(max_examples=200, deadline=None, database=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# Tokens that break number parsing in interesting ways (NaN, overflow, subnormals, Python-only syntax).
TOKENS = ["nan", "NaN", "inf", "-inf", "1e309", "-1", "0", "", "abc", "1e-320", "9" * 400, "0x10", "1_0", "\x00",
          "é", "#", ",", "  ", "\t", "\r", "null", "[", "{", "\"", "true", "-0", "1.5", "1e5", "-1e5"]


def _trajectory(n: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Stamps and planar base poses of a gentle arc (what a short simulated sequence holds)."""
    t = np.arange(n) / 30.0
    theta = 0.3 * t
    return t, np.column_stack([np.cos(theta) * t, np.sin(theta) * t, theta])


def _lists() -> dict[str, bytes]:
    """The four TUM lists of a 40-frame sequence, written by the project's own writers."""
    stamps, poses = _trajectory()
    names = [f"{s:.6f}.png" for s in stamps]
    xyz, quat = camera_poses_from_base(poses)
    base = TumTrajectory(stamps, np.column_stack([poses[:, :2], np.zeros(len(poses))]), yaw_quat(poses[:, 2]))
    return {"rgb.txt": format_file_list(stamps, [f"rgb/{n}" for n in names], "color images").encode(),
            "depth.txt": format_file_list(stamps, [f"depth/{n}" for n in names], "depth maps").encode(),
            "groundtruth.txt": format_tum_trajectory(TumTrajectory(stamps, xyz, quat), "ground truth").encode(),
            "odometry.txt": format_tum_trajectory(base, "wheel odometry").encode()}


LISTS = _lists()
WORLD = (REPO / "slam" / "sim" / "worlds" / "paper-room.json").read_bytes()
SESSION = (REPO / "sessions" / "threshold-tuning.json").read_bytes()
CHECKPOINT = REPO / "model" / "shipped" / "pioneer.pt"


@st.composite
def mutated_bytes(draw: st.DrawFn, valid: bytes) -> bytes:
    """`valid` with a few byte- and line-level edits: flips, insertions, deletions, a cut, a line
    doubled, dropped or swapped, a field replaced by a hostile token."""
    data = bytearray(valid)
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["flip", "insert", "delete", "cut", "lines", "token"]))
        at = draw(st.integers(0, max(0, len(data) - 1)))
        if op == "flip" and data:
            data[at] ^= draw(st.integers(1, 255))
        elif op == "insert":
            data[at:at] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del data[at:at + draw(st.integers(1, 64))]
        elif op == "cut":
            del data[at:]
        elif op == "lines":
            lines = bytes(data).split(b"\n")
            i, j = draw(st.integers(0, len(lines) - 1)), draw(st.integers(0, len(lines) - 1))
            how = draw(st.sampled_from(["double", "drop", "swap"]))
            if how == "double":
                lines.insert(i, lines[i])
            elif how == "drop":
                del lines[i]
            else:
                lines[i], lines[j] = lines[j], lines[i]
            data = bytearray(b"\n".join(lines))
        elif op == "token":
            lines = bytes(data).split(b"\n")
            i = draw(st.integers(0, len(lines) - 1))
            fields = lines[i].split(b" ")
            k = draw(st.integers(0, len(fields) - 1))
            fields[k] = draw(st.sampled_from(TOKENS)).encode()
            lines[i] = b" ".join(fields)
            data = bytearray(b"\n".join(lines))
    return bytes(data)


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.integers(-(10 ** 400), 10 ** 400)
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12) | st.sampled_from(TOKENS),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=8)


def _paths(value: object, prefix: tuple = ()) -> Iterator[tuple]:
    """Every place in a JSON value (as a tuple of keys and indices), the value itself first."""
    yield prefix
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            yield from _paths(v, (*prefix, i))


@st.composite
def mutated_json(draw: st.DrawFn, valid: bytes) -> bytes:
    """`valid` JSON with a few places replaced by any JSON value (NaN, huge integers, wrong types
    included) or removed, then written out, sometimes with byte-level edits on top."""
    data = json.loads(valid)
    for _ in range(draw(st.integers(1, 3))):
        places = list(_paths(data))
        place = draw(st.sampled_from(places))
        if not place:
            data = draw(JSON_VALUES)
            continue
        parent = data
        for key in place[:-1]:
            parent = parent[key]
        if draw(st.booleans()) and isinstance(parent, dict):
            del parent[place[-1]]
        else:
            parent[place[-1]] = draw(JSON_VALUES)
    text = json.dumps(data).encode()
    return draw(mutated_bytes(text)) if draw(st.integers(0, 4)) == 0 else text


def hostile(valid: bytes, is_json: bool = False) -> st.SearchStrategy[bytes]:
    """Random bytes, random text, or `valid` mutated."""
    mutation = mutated_json(valid) if is_json else mutated_bytes(valid)
    return st.one_of(st.binary(max_size=600), st.text(max_size=300).map(str.encode), mutation, mutation, mutation)


def only_input_errors(read: Callable[[], object]) -> None:
    try:
        read()
    except InputError as e:
        assert str(e).strip(), "an InputError says what was wrong"


@pytest.fixture(scope="module")
def scratch() -> Iterator[Path]:
    # One folder for every example (hypothesis runs examples in one test call; tmp_path is per call).
    folder = Path(tempfile.mkdtemp(prefix="slamscope-fuzz-"))
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


@FUZZ
@given(data=st.data())
def test_file_lists_and_trajectories(scratch: Path, data: st.DataObject) -> None:
    name = data.draw(st.sampled_from(sorted(LISTS)))
    path = scratch / name
    path.write_bytes(data.draw(hostile(LISTS[name])))
    only_input_errors(lambda: read_file_list(path) if name in ("rgb.txt", "depth.txt") else read_tum_trajectory(path))


@FUZZ
@given(data=st.data())
def test_a_tum_folder_with_one_damaged_list(scratch: Path, data: st.DataObject) -> None:
    folder = scratch / "seq"
    folder.mkdir(exist_ok=True)
    for name, valid in LISTS.items():
        (folder / name).write_bytes(valid)
    name = data.draw(st.sampled_from(sorted(LISTS)))
    (folder / name).write_bytes(data.draw(hostile(LISTS[name])))
    only_input_errors(lambda: open_sequence(folder))


@FUZZ
@given(data=st.data())
def test_world_json(scratch: Path, data: st.DataObject) -> None:
    path = scratch / "world.json"
    path.write_bytes(data.draw(hostile(WORLD, is_json=True)))
    only_input_errors(lambda: load_world(str(path)))


@FUZZ
@given(data=st.data())
def test_session_json(scratch: Path, data: st.DataObject) -> None:
    path = scratch / "session.json"
    path.write_bytes(data.draw(hostile(SESSION, is_json=True)))
    only_input_errors(lambda: read_session(path))


@settings(FUZZ, max_examples=80)
@given(data=st.data())
def test_checkpoint_json(scratch: Path, data: st.DataObject) -> None:
    pt = scratch / "model.pt"
    if not pt.exists():
        shutil.copy(CHECKPOINT, pt)
    pt.with_suffix(".json").write_bytes(data.draw(hostile(CHECKPOINT.with_suffix(".json").read_bytes(), is_json=True)))
    only_input_errors(lambda: load_checkpoint(pt))



# -- issue 21: camera files, run folders' and sessions' settings, associations.txt, correct's odometry ----

CAMERA_JSON = json.dumps({"width": 640, "height": 480, "fx": 520.9, "fy": 521.0, "cx": 325.1, "cy": 249.7,
                          "distortion": [0.23, -0.78, -0.003, 0.0, 0.91], "depth_scale": 5000}).encode()
CAMERA_YAML = (b"%YAML:1.0\nCamera.fx: 520.9\nCamera.fy: 521.0\nCamera.cx: 325.1\nCamera.cy: 249.7\nCamera.k1: 0.23\n"
               b"Camera.k2: -0.78\nCamera.p1: -0.003\nCamera.p2: 0.0\nCamera.k3: 0.91\nCamera.width: 640\n"
               b"Camera.height: 480\nDepthMapFactor: 5000.0\n")
CAMERA_LINE = b"520.9 521.0 325.1 249.7 0.23 -0.78 -0.003 0.0 0.91\n"
RUN_SETTINGS = json.dumps(json.loads(json.dumps(asdict(RunSettings()), default=str))).encode()


@FUZZ
@given(data=st.data())
def test_camera_files(scratch: Path, data: st.DataObject) -> None:
    name, valid = data.draw(st.sampled_from([("camera.json", CAMERA_JSON), ("camera.yaml", CAMERA_YAML),
                                             ("camera.txt", CAMERA_LINE)]))
    path = scratch / name
    path.write_bytes(data.draw(hostile(valid, is_json=name.endswith(".json"))))
    try:
        camera = load_camera_file(path).camera
    except InputError as e:
        assert str(e).strip()
        return
    # What is accepted is a camera OpenCV and the back-projection can use.
    assert camera.fx > 0 and camera.fy > 0 and 0 <= camera.cx <= camera.width and 0 <= camera.cy <= camera.height
    assert len(camera.distortion) in (0, 4, 5, 8, 12, 14) and all(math.isfinite(d) for d in camera.distortion)


@FUZZ
@given(data=st.data())
def test_run_folder_and_session_settings(scratch: Path, data: st.DataObject) -> None:
    """settings.json (and a session's "settings", read by the same function): a bad value is one InputError
    naming the file and the key; what passes makes RunSettings whose every value is within its rule."""
    path = scratch / "settings.json"
    path.write_bytes(data.draw(hostile(RUN_SETTINGS, is_json=True)))
    try:
        d = json.loads(path.read_text())
        settings = run_settings_from_dict(d, path)
    except (ValueError, UnicodeDecodeError, RecursionError):
        return  # not JSON: the readers' JSON errors are tested elsewhere
    except InputError as e:
        assert str(path) in str(e)
        return
    flat = json.loads(json.dumps(asdict(settings), default=str))
    for key, rule in LIMITS.items():
        group, _, name = key.partition(".")
        value = flat[group][name] if name else flat[group]
        assert rule.holds(value), (key, value)


def _associations() -> bytes:
    rgb = [ln.split() for ln in LISTS["rgb.txt"].decode().splitlines() if not ln.startswith("#")]
    depth = [ln.split() for ln in LISTS["depth.txt"].decode().splitlines() if not ln.startswith("#")]
    return "".join(f"{a[0]} {a[1]} {b[0]} {b[1]}\n" for a, b in zip(rgb, depth, strict=True)).encode()


ASSOCIATIONS = _associations()


@FUZZ
@given(data=st.data())
def test_associations_txt(scratch: Path, data: st.DataObject) -> None:
    folder = scratch / "orbslam"
    folder.mkdir(exist_ok=True)
    (folder / "associations.txt").write_bytes(data.draw(hostile(ASSOCIATIONS)))
    (folder / "groundtruth.txt").write_bytes(LISTS["groundtruth.txt"])
    try:
        sequence = open_sequence(folder)
    except InputError as e:
        assert str(e).strip()
        return
    stamps = np.asarray(sequence.stamps)
    assert len(stamps) and np.isfinite(stamps).all() and (np.diff(stamps) >= 1e-3).all()  # each frame its own time


@settings(FUZZ, max_examples=40)
@given(data=st.data())
def test_the_odometry_of_correct(scratch: Path, data: st.DataObject) -> None:
    from model.correction import correct_file

    estimate, odometry, out = scratch / "estimate.txt", scratch / "odometry.txt", scratch / "corrected.txt"
    estimate.write_bytes(LISTS["odometry.txt"])
    odometry.write_bytes(data.draw(hostile(LISTS["odometry.txt"])))
    out.unlink(missing_ok=True)
    try:
        correct_file(estimate, out, "paper-room", odometry)
    except InputError as e:
        assert str(e).strip()
        assert not out.exists()
        return
    assert np.isfinite(read_tum_trajectory(out).xyz).all()
