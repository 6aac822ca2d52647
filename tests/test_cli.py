"""The command line: the main paths work, bad input gives one clear line and exit code 2."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import assert_clean_error, slamscope, tum_file


def test_simulate_run_evaluate_end_to_end(tmp_path: Path) -> None:
    seq, out = tmp_path / "seq", tmp_path / "run"
    r = slamscope("simulate", "--world", "office", "--trajectory", "loop", "--frames", "40", "--seed", "1", "--out", str(seq))
    assert r.returncode == 0, r.stderr
    r = slamscope("run", str(seq), "--out", str(out), "--quiet", cache=tmp_path / "cache")
    assert r.returncode == 0, r.stderr
    assert "[slam]" in r.stdout and "rmse" in r.stdout and "(not aligned)" in r.stdout
    r = slamscope("evaluate", str(out / "groundtruth.txt"), str(out / "estimate.txt"), "--json")
    assert r.returncode == 0 and '"ate"' in r.stdout


def test_simulate_around_a_real_trajectory(tmp_path: Path) -> None:
    gt = tum_file("rgbd_dataset_freiburg2_pioneer_360-groundtruth.txt")
    r = slamscope("simulate", "--world", "around", "--trajectory-from", str(gt), "--frames", "30", "--seed", "2",
                  "--out", str(tmp_path / "seq"))
    assert r.returncode == 0, r.stderr
    assert len((tmp_path / "seq" / "rgb.txt").read_text().splitlines()) == 32  # two comment lines


@pytest.mark.parametrize("args,needles", [
    (["simulate", "--world", "moon", "--out", "X"], ["unknown world 'moon'", "paper-room"]),
    (["simulate", "--trajectory", "spiral", "--out", "X"], ["unknown trajectory 'spiral'"]),
    (["simulate", "--world", "around", "--out", "X"], ["--trajectory-from"]),
    (["simulate", "--trajectory-from", "missing.txt", "--out", "X"], ["missing.txt", "not found"]),
    (["run", "no/such/folder", "--out", "X"], ["no/such/folder"]),
    (["evaluate", "a.txt", "b.txt"], ["a.txt", "not found"]),
    (["run"], ["sequence"]),
])
def test_bad_arguments(tmp_path: Path, args: list[str], needles: list[str]) -> None:
    args = [str(tmp_path / a) if a == "X" else a for a in args]
    assert_clean_error(slamscope(*args), *needles)
    assert not (tmp_path / "X").exists()


def _copy(short_sequence: Path, tmp_path: Path) -> Path:
    seq = tmp_path / "seq"
    shutil.copytree(short_sequence, seq)
    return seq


def test_malformed_trajectory_line_is_named(tmp_path: Path, short_sequence: Path) -> None:
    seq = _copy(short_sequence, tmp_path)
    lines = (seq / "groundtruth.txt").read_text().splitlines()
    lines[5] = "0.1 0.2 oops"
    (seq / "groundtruth.txt").write_text("\n".join(lines) + "\n")
    out = tmp_path / "run"
    assert_clean_error(slamscope("run", str(seq), "--out", str(out)), "groundtruth.txt:6", "expected 8 numbers")
    assert not out.exists()


def test_timestamps_out_of_order_are_named(tmp_path: Path, short_sequence: Path) -> None:
    seq = _copy(short_sequence, tmp_path)
    lines = (seq / "rgb.txt").read_text().splitlines()
    lines[4], lines[5] = lines[5], lines[4]
    (seq / "rgb.txt").write_text("\n".join(lines) + "\n")
    assert_clean_error(slamscope("run", str(seq), "--out", str(tmp_path / "run")), "rgb.txt:6", "increasing order")


def test_missing_file_list(tmp_path: Path, short_sequence: Path) -> None:
    seq = _copy(short_sequence, tmp_path)
    (seq / "depth.txt").unlink()
    assert_clean_error(slamscope("run", str(seq), "--out", str(tmp_path / "run")), "no depth.txt")


def test_wrong_depth_png_type_leaves_an_existing_run_untouched(tmp_path: Path, short_sequence: Path) -> None:
    seq = _copy(short_sequence, tmp_path)
    name = (seq / "depth.txt").read_text().splitlines()[30].split()[1]
    cv2.imwrite(str(seq / name), np.zeros((480, 640, 3), np.uint8))
    out = tmp_path / "run"
    out.mkdir()  # an earlier run folder (as written before output markers), which a run may replace
    for own in ("settings.json", "estimate.txt"):
        (out / own).write_text("{}\n")
    (out / "metrics.json").write_text("{\"previous\": true}\n")
    assert_clean_error(slamscope("run", str(seq), "--out", str(out), "--quiet", cache=tmp_path / "cache"), name,
                       "16-bit single-channel depth PNG", "uint8 with 3 channel")
    assert (out / "metrics.json").read_text() == "{\"previous\": true}\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "seq"]  # no partial run, no cache entry


def test_evaluate_without_overlap(tmp_path: Path) -> None:
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("0.0 0 0 0 0 0 0 1\n1.0 1 0 0 0 0 0 1\n")
    b.write_text("5.0 0 0 0 0 0 0 1\n6.0 1 0 0 0 0 0 1\n")
    assert_clean_error(slamscope("evaluate", str(a), str(b)), "a.txt", "no timestamps match")


def test_demo_simulates_once_then_reuses(tmp_path: Path) -> None:
    first = slamscope("demo", "--frames", "40", cache=tmp_path)
    assert first.returncode == 0, first.stderr
    assert "simulating the demo sequence" in first.stdout and "[slam]" in first.stdout
    second = slamscope("demo", "--frames", "40", cache=tmp_path)
    assert second.returncode == 0 and "simulating" not in second.stdout
    assert (tmp_path / "demo" / "run-seed7-40" / "metrics.json").is_file()


def test_fetch_weights_refuses_a_bad_checksum(tmp_path: Path) -> None:
    folder = tmp_path / "weights" / "yolov3-tiny"
    folder.mkdir(parents=True)
    for name in ("yolov3-tiny.weights", "yolov3-tiny.cfg", "coco.names"):
        (folder / name).write_bytes(b"x")
    assert_clean_error(slamscope("fetch-weights", "--cache-dir", str(tmp_path)), "yolov3-tiny.weights", "md5")
