"""Checks against the data itself: a run's sequence, images, worlds, checkpoints, sessions, models
and output folders that are not what they should be give one line naming the file (or key, or flag)
and exit code 2, never a traceback, a library's own warning lines, or a silent wrong result.

Each case drives the real command line (in-process `app.cli.main`, or a subprocess where the
library's output goes around Python) on sequences simulated here.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import stat
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import assert_clean_error, refused, slamscope

from app.cli import main
from slam.core.errors import InputError
from slam.core.geometry import yaw_quat
from slam.core.progress import SILENT
from slam.core.trajectory import TumTrajectory
from slam.io.formats import format_tum_trajectory
from slam.io.png import check_png_bytes, check_png_file
from slam.sim.simulate import SimulationSettings, simulate

REPO = Path(__file__).resolve().parent.parent
SHIPPED = REPO / "model" / "shipped" / "pioneer.pt"



def free_port() -> str:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return str(s.getsockname()[1])


@pytest.fixture(scope="module")
def sims(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Two 40-frame simulations whose frame times are the same (every simulation starts at t = 0,
    30 Hz) but whose trajectories and odometry are not, and a run made from the first."""
    root = tmp_path_factory.mktemp("sims")
    a = simulate(SimulationSettings(world="paper-room", trajectory="loop", frames=40, seed=1), root / "seqA", progress=SILENT)
    b = simulate(SimulationSettings(world="paper-room", trajectory="loop", frames=40, seed=2), root / "seqB", progress=SILENT)
    assert main(["run", str(a), "--out", str(root / "runA"), "--quiet", "--cache-dir", str(root / "cache")]) == 0
    return {"a": a, "b": b, "run": root / "runA", "cache": root / "cache"}


# -- 1. a run's sequence is checked against the run's own data, not just its frame times -----------

def test_export_map_refuses_another_sequence_with_the_same_frame_times(sims: dict[str, Path], tmp_path: Path,
                                                                       capfd: pytest.CaptureFixture) -> None:
    out = tmp_path / "map"
    refused(capfd, ["export-map", str(sims["run"]), "--sequence", str(sims["b"]), "--out", str(out), "--every", "20",
                    "--quiet"], str(sims["b"]), "does not match the run", "odometry",
            "expected the sequence the run was made from")
    assert not out.exists()


def test_export_rerun_refuses_another_sequence_with_the_same_frame_times(sims: dict[str, Path], tmp_path: Path,
                                                                         capfd: pytest.CaptureFixture) -> None:
    out = tmp_path / "run.rrd"
    refused(capfd, ["export-rerun", str(sims["run"]), "--sequence", str(sims["b"]), "--out", str(out), "--quiet"],
            str(sims["b"]), "does not match the run")
    assert not out.exists()


def test_a_moved_copy_of_the_runs_own_sequence_is_accepted(sims: dict[str, Path], tmp_path: Path) -> None:
    moved = tmp_path / "elsewhere" / "seqA"
    shutil.copytree(sims["a"], moved)
    assert main(["export-map", str(sims["run"]), "--sequence", str(moved), "--out", str(tmp_path / "map"), "--every", "20",
                 "--quiet"]) == 0


# -- 2. colour images of simulated sequences are checked although the simulated detector never decodes them

def _damage(path: Path, how: str) -> None:
    if how == "missing":
        path.unlink()
    elif how == "truncated":  # cut inside the image data: libpng then prints "libpng error: Read Error"
        path.write_bytes(path.read_bytes()[: path.stat().st_size * 9 // 10])
    else:  # resized
        cv2.imwrite(str(path), np.zeros((240, 320, 3), np.uint8))


@pytest.mark.parametrize("how,needle", [("missing", "not found"), ("truncated", "truncated"), ("resized", "320x240")])
def test_the_png_checks_name_missing_truncated_and_resized_images(sims: dict[str, Path], tmp_path: Path, how: str,
                                                                  needle: str) -> None:
    image = tmp_path / "frame.png"
    shutil.copy(sorted((sims["a"] / "rgb").iterdir())[10], image)
    _damage(image, how)
    with pytest.raises(InputError, match=needle) as e:
        check_png_file(image, (640, 480), "colour image")
    assert str(image) in str(e.value)
    if how != "missing":
        with pytest.raises(InputError, match=needle):
            check_png_bytes(image.read_bytes(), str(image), (640, 480), "colour image")


def test_a_flipped_byte_fails_the_png_checksum(sims: dict[str, Path]) -> None:
    data = bytearray(sorted((sims["a"] / "rgb").iterdir())[10].read_bytes())
    check_png_bytes(bytes(data), "frame.png", (640, 480))  # whole: no error
    data[len(data) // 2] ^= 0x40
    with pytest.raises(InputError, match="fails its checksum"):
        check_png_bytes(bytes(data), "frame.png", (640, 480))


@pytest.mark.parametrize("how,needle", [("missing", "not found"), ("truncated", "truncated"), ("resized", "320x240")])
def test_run_names_a_damaged_colour_image_of_a_simulated_sequence(sims: dict[str, Path], tmp_path: Path,
                                                                  capfd: pytest.CaptureFixture, how: str, needle: str) -> None:
    seq = tmp_path / "seq"
    shutil.copytree(sims["a"], seq)
    name = (seq / "rgb.txt").read_text().splitlines()[2 + 10].split()[1]
    _damage(seq / name, how)
    refused(capfd, ["run", str(seq), "--out", str(tmp_path / "run"), "--quiet", "--cache-dir", str(tmp_path / "cache")],
            name, needle)


# -- 3. worlds ---------------------------------------------------------------------------------

def _world(tmp_path: Path, change) -> Path:
    d = json.loads((REPO / "slam" / "sim" / "worlds" / "paper-room.json").read_text())
    change(d)
    path = tmp_path / "bad-world.json"
    path.write_text(json.dumps(d))
    return path


@pytest.mark.parametrize("change,needles", [
    (lambda d: d["objects"][2]["size"].__setitem__(0, 0), ["object 3", "size must be 3 positive numbers"]),
    (lambda d: d["objects"][2]["size"].__setitem__(1, -0.5), ["object 3", "size must be 3 positive numbers"]),
    (lambda d: d.__setitem__("bounds", [6.5, -5.0, -6.5, 5.0]), ["bounds", "inverted"]),
    (lambda d: d["objects"][4].__setitem__("x", math.nan), ["object 5", "x must be a number", "nan"]),
    (lambda d: d["objects"][4].__setitem__("id", 1), ["object id 1 is used twice"]),
    (lambda d: d["objects"][4].__setitem__("id", 70000), ["objects[4]", "id must be an integer 1-65535"]),
    (lambda d: d.__setitem__("wall_height", 0), ["wall_height", "positive"]),
])
def test_a_bad_world_file_is_named_with_its_object(tmp_path: Path, capfd: pytest.CaptureFixture, change,
                                                   needles: list[str]) -> None:
    world = _world(tmp_path, change)
    out = tmp_path / "seq"
    refused(capfd, ["simulate", "--world", str(world), "--frames", "2", "--out", str(out)], str(world), *needles)
    assert not out.exists()


# -- 4. and 9. checkpoints --------------------------------------------------------------------------

def _estimate(tmp_path: Path, n: int = 60) -> Path:
    t = np.arange(n) / 30.0
    poses = np.column_stack([0.3 * t, 0.1 * t, 0.05 * t])
    path = tmp_path / "estimate.txt"
    path.write_text(format_tum_trajectory(TumTrajectory(t, np.column_stack([poses[:, :2], np.zeros(n)]),
                                                        yaw_quat(poses[:, 2]))))
    return path


def _checkpoint(tmp_path: Path, meta: str | None = None) -> Path:
    pt = tmp_path / "m.pt"
    shutil.copy(SHIPPED, pt)
    pt.with_suffix(".json").write_text(SHIPPED.with_suffix(".json").read_text() if meta is None else meta)
    return pt


def _without(key: str) -> str:
    meta = json.loads(SHIPPED.with_suffix(".json").read_text())
    del meta[key]
    return json.dumps(meta)


def _with_setting(key: str, value: object) -> str:
    meta = json.loads(SHIPPED.with_suffix(".json").read_text())
    meta["settings"][key] = value
    return json.dumps(meta)


@pytest.mark.parametrize("meta,needles", [
    ("{\"settings\": {", ["m.json:1", "not valid JSON"]),
    (_without("settings"), ["m.json", "no \"settings\""]),
    ("[1, 2]", ["m.json", "no \"settings\""]),
    (_without("normaliser"), ["m.json", "normaliser"]),
    (_with_setting("window", "abc"), ["m.json", "settings.window must be an integer"]),
    (_with_setting("window", 10 ** 9), ["m.json", "settings.window must be an integer 1-1000"]),
    (_with_setting("architecture", "transformer"), ["m.json", "settings.architecture must be one of"]),
    (_with_setting("gain", math.nan), ["m.json", "settings.gain must be a number 0-1"]),
])
def test_a_broken_checkpoint_json_is_one_line(tmp_path: Path, capfd: pytest.CaptureFixture, meta: str,
                                              needles: list[str]) -> None:
    model = _checkpoint(tmp_path, meta)
    refused(capfd, ["correct", str(_estimate(tmp_path)), "--model", str(model), "--out", str(tmp_path / "out.txt")],
            *needles)
    assert not (tmp_path / "out.txt").exists()


def test_a_torchscript_file_as_checkpoint_is_one_line_without_torchs_warning(tmp_path: Path) -> None:
    # torch warns ("looks like a TorchScript archive") before it refuses one with weights_only: the
    # warning goes through Python's warnings to stderr, so the real command line runs in a subprocess.
    import torch

    model = _checkpoint(tmp_path)
    torch.jit.save(torch.jit.script(torch.nn.Linear(3, 3)), str(model))
    result = slamscope("correct", str(_estimate(tmp_path)), "--model", str(model), "--out", str(tmp_path / "out.txt"))
    assert_clean_error(result, str(model), "not a readable checkpoint", "TorchScript")


# -- 5. and 6. the app: sessions and --model, refused before the front-end runs and the server starts

def _session(tmp_path: Path, sequence: Path, **changes) -> Path:
    d = json.loads((REPO / "sessions" / "threshold-tuning.json").read_text())
    d["sequence"] = str(sequence)
    for key, value in changes.items():
        group, _, name = key.partition("__")
        if group == "tuning":  # schema 1 kept the live values in a "tuning" object of their own; still read
            d["schema"] = 1
            d.setdefault("tuning", {})
        if name:
            d[group][name] = value
        else:
            d[group] = value
    path = tmp_path / "bad-session.json"
    path.write_text(json.dumps(d))
    return path


@pytest.mark.parametrize("changes,needles", [
    ({"tuning__threshold": "abc"}, ["\"threshold\"", "0.05-4.0", "'abc'"]),
    ({"tuning__threshold": -1}, ["\"threshold\"", "0.05-4.0", "-1"]),
    ({"tuning__threshold": math.nan}, ["\"threshold\"", "nan"]),
    ({"tuning__miss_rate": 2}, ["\"miss_rate\"", "0.0-0.9"]),
    ({"settings__association": {"threshold": "abc"}}, ["settings.association.threshold", "a distance above 0", "'abc'"]),
    ({"settings__association": {"threshold": -1}}, ["settings.association.threshold", "a distance above 0", "-1"]),
    ({"settings__association": {"threshold": 0}}, ["settings.association.threshold", "above 0"]),
    ({"settings__detector": {"miss_rate": 2}}, ["settings.detector.miss_rate", "a probability in [0, 1]"]),
    ({"bookmarks": [3]}, ["bookmarks[0]"]),
    ({"layers": ["odometry"]}, ["\"layers\""]),
    ({"frame": "ten"}, ["\"frame\""]),
    ({"model": str(Path("/nonexistent/m.pt"))}, ["\"model\"", "m.pt", "not found"]),
])
def test_a_bad_session_value_is_refused_before_anything_runs(sims: dict[str, Path], tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture,
                                                             changes: dict, needles: list[str]) -> None:
    cache = tmp_path / "cache"
    monkeypatch.setenv("SLAMSCOPE_CACHE", str(cache))
    session = _session(tmp_path, sims["a"], **changes)
    refused(capfd, ["app", str(session), "--port", free_port(), "--exit-after", "0"], str(session), *needles)
    assert not list(cache.glob("frontend-*"))  # refused before the front-end ran


@pytest.mark.parametrize("model,needles", [
    ("/nonexistent.pt", ["/nonexistent.pt", "not found"]),
    ("no-such-model", ["no shipped model 'no-such-model'"]),
    ("NOT_A_CHECKPOINT", ["not a readable checkpoint"]),
])
def test_app_refuses_a_bad_model_before_the_server_starts(sims: dict[str, Path], tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture,
                                                          model: str, needles: list[str]) -> None:
    cache = tmp_path / "cache"
    monkeypatch.setenv("SLAMSCOPE_CACHE", str(cache))
    if model == "NOT_A_CHECKPOINT":  # a text file where the weights should be, its metadata beside it
        path = _checkpoint(tmp_path)
        path.write_text("these are not weights\n")
        model = str(path)
    refused(capfd, ["app", str(sims["a"]), "--model", model, "--port", free_port(), "--exit-after", "0"], *needles)
    assert not list(cache.glob("frontend-*"))


# -- 7. output and cache folders that cannot be written ------------------------------------------------

@pytest.fixture()
def unwritable(tmp_path: Path) -> Path:
    """A folder nothing can be made in: read-only by its mode, or (as root, whom modes do not stop)
    /sys, where even root cannot make folders; skipped where neither holds."""
    folder = tmp_path / "readonly"
    folder.mkdir()
    folder.chmod(0o555)
    for candidate in (folder, Path("/sys")):
        try:
            (candidate / "slamscope-probe").mkdir()
        except OSError:
            yield candidate
            break
        (candidate / "slamscope-probe").rmdir()
    else:
        pytest.skip("no folder here refuses writes (running as root without /sys)")
    folder.chmod(0o755)


@pytest.mark.parametrize("where", ["under-a-file", "unwritable"])
def test_run_into_a_folder_that_cannot_be_written_is_one_line(sims: dict[str, Path], tmp_path: Path, where: str,
                                                              request: pytest.FixtureRequest,
                                                              capfd: pytest.CaptureFixture) -> None:
    if where == "under-a-file":
        (tmp_path / "afile").write_text("a file, not a folder\n")
        out = tmp_path / "afile" / "sub" / "run"
    else:
        out = request.getfixturevalue("unwritable") / "slamscope-test" / "run"
    refused(capfd, ["run", str(sims["a"]), "--out", str(out), "--quiet", "--cache-dir", str(sims["cache"])], str(out))


def test_a_cache_that_cannot_be_written_is_one_line(sims: dict[str, Path], tmp_path: Path, unwritable: Path,
                                                    monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture) -> None:
    cache = unwritable / "slamscope-cache"
    monkeypatch.setenv("SLAMSCOPE_CACHE", str(cache))
    out = tmp_path / "run"
    refused(capfd, ["run", str(sims["a"]), "--out", str(out), "--quiet"], str(cache))
    assert not out.exists()


# -- 8. a run folder's records/ has the permissions of the rest of the run ---------------------------

def test_records_get_the_run_folders_permissions(sims: dict[str, Path]) -> None:
    run = sims["run"]
    mode = stat.S_IMODE(os.stat(run).st_mode)
    assert stat.S_IMODE(os.stat(run / "records").st_mode) == mode
    for f in (run / "records").iterdir():
        assert stat.S_IMODE(os.stat(f).st_mode) == stat.S_IMODE(os.stat(run / "estimate.txt").st_mode)


# -- 9. OpenCV's own lines on a broken image -----------------------------------------------------------

@pytest.mark.parametrize("how", ["missing", "truncated"])
def test_decoding_a_broken_png_prints_nothing_of_opencvs(sims: dict[str, Path], tmp_path: Path, how: str,
                                                         capfd: pytest.CaptureFixture) -> None:
    from slam.io.reading import decode_rgb

    image = tmp_path / "frame.png"
    shutil.copy(sorted((sims["a"] / "rgb").iterdir())[10], image)
    _damage(image, how)
    capfd.readouterr()
    with pytest.raises(InputError, match=str(image)):
        decode_rgb(image, str(image))
    captured = capfd.readouterr()
    assert captured.err == "" and captured.out == "", captured.err  # no "libpng error", no "[ WARN:0@...] imread_"
