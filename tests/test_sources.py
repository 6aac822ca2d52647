"""Readers: TUM folders, .tgz archives read in place and ROS1 bags written with rosbags, all giving
the same frames; the whole pipeline runs through each; bad input is named."""

from __future__ import annotations

import shutil
import tarfile
from pathlib import Path

import numpy as np
import pytest
from bagfixture import write_bag
from conftest import assert_clean_error, slamscope, tum_file

from slam.core.camera import FREIBURG1, FREIBURG2, FREIBURG3
from slam.core.errors import InputError
from slam.core.progress import SILENT
from slam.io.sources import open_sequence
from slam.pipeline import RunSettings, run
from slam.sim.simulate import SimulationSettings, simulate


@pytest.fixture(scope="module")
def real_path_sequence(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Simulated frames along the real pioneer_360 ground truth, objects generated around it."""
    gt = tum_file("rgbd_dataset_freiburg2_pioneer_360-groundtruth.txt")
    out = tmp_path_factory.mktemp("seq") / "pioneer360-sim"
    return simulate(SimulationSettings(world="around", trajectory_from=str(gt), frames=60, seed=5), out, progress=SILENT)


@pytest.fixture(scope="module")
def tum_folder(real_path_sequence: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same frames as a TUM benchmark folder: no odometry, no world, depth stamps 5 ms late."""
    out = tmp_path_factory.mktemp("tum") / "rgbd_dataset_freiburg2_sim"
    out.mkdir()
    shutil.copytree(real_path_sequence / "rgb", out / "rgb")
    shutil.copytree(real_path_sequence / "depth", out / "depth")
    shutil.copy(real_path_sequence / "rgb.txt", out / "rgb.txt")
    shutil.copy(real_path_sequence / "groundtruth.txt", out / "groundtruth.txt")
    lines = []
    for line in (real_path_sequence / "depth.txt").read_text().splitlines():
        if line.startswith("#"):
            lines.append(line)
            continue
        t, name = line.split()
        lines.append(f"{float(t) + 0.005:.6f} {name}")
    (out / "depth.txt").write_text("\n".join(lines) + "\n")
    (out / "accelerometer.txt").write_text("# accelerometer data\n1311876800.0 0.1 -9.8 0.2\n1311876800.1 0.1 -9.7 0.2\n")
    return out


@pytest.fixture(scope="module")
def tgz(tum_folder: Path) -> Path:
    archive = tum_folder.parent / f"{tum_folder.name}.tgz"
    with tarfile.open(archive, "w:gz") as tar:
        tar.add(tum_folder, arcname=tum_folder.name)
    return archive


@pytest.fixture(scope="module")
def bag(real_path_sequence: Path) -> Path:
    return write_bag(real_path_sequence, real_path_sequence.parent / "pioneer360-sim.bag")


def test_tum_folder_associates_rgb_and_depth_itself(tum_folder: Path, real_path_sequence: Path) -> None:
    seq, sim = open_sequence(tum_folder), open_sequence(real_path_sequence)
    assert len(seq) == len(sim) == 60
    assert np.allclose(seq.stamps, sim.stamps)
    assert seq.odometry is None and seq.odometry_source == "none"
    assert seq.camera == FREIBURG2  # accelerometer.txt (unused) is no obstacle
    assert np.allclose(seq.ground_truth, sim.ground_truth, atol=1e-6, equal_nan=True)
    assert np.array_equal(seq.frame(10).depth(), sim.frame(10).depth())


def test_intrinsics_from_the_name_or_a_file(tum_folder: Path, tmp_path: Path) -> None:
    from slam.io.camera_file import camera_for

    assert camera_for("rgbd_dataset_freiburg1_xyz") == FREIBURG1
    assert camera_for("rgbd_dataset_freiburg3_long_office") == FREIBURG3
    cam = tmp_path / "camera.txt"
    cam.write_text("525.0 525.0 319.5 239.5\n")
    assert open_sequence(tum_folder, camera_file=cam).camera.fx == 525.0
    cam.write_text("525.0 525.0\n")
    with pytest.raises(InputError, match="camera.txt:1"):
        open_sequence(tum_folder, camera_file=cam)


def test_distortion_moves_the_back_projected_rays() -> None:
    grid_d, grid_p = FREIBURG2.normalized_grid(), FREIBURG3.normalized_grid()
    assert grid_d.shape == (480, 640, 2)
    corner_shift = np.abs(grid_d[0, 0] - (np.array([0, 0]) - [FREIBURG2.cx, FREIBURG2.cy]) / [FREIBURG2.fx, FREIBURG2.fy])
    assert corner_shift.max() > 0.01  # freiburg2's distortion matters at the corners
    assert np.allclose(grid_p[240, 320], [(320 - FREIBURG3.cx) / FREIBURG3.fx, (240 - FREIBURG3.cy) / FREIBURG3.fy])


def test_archive_gives_the_folders_frames(tgz: Path, tum_folder: Path) -> None:
    arch, folder = open_sequence(tgz), open_sequence(tum_folder)
    assert len(arch) == len(folder) and arch.name == "rgbd_dataset_freiburg2_sim"
    for i in (0, 17, 59):
        assert np.array_equal(arch.frame(i).rgb(), folder.frame(i).rgb())
        assert np.array_equal(arch.frame(i).depth(), folder.frame(i).depth())
    assert np.allclose(arch.ground_truth, folder.ground_truth, equal_nan=True)


def test_bag_gives_the_sequences_frames_odometry_and_ground_truth(bag: Path, real_path_sequence: Path) -> None:
    b, sim = open_sequence(bag), open_sequence(real_path_sequence)
    assert len(b) == len(sim) and b.odometry_source == "wheel"
    assert np.allclose(b.stamps, sim.stamps, atol=1e-6)
    assert np.allclose(b.odometry, sim.odometry, atol=1e-6)
    assert np.allclose(b.ground_truth, sim.ground_truth, atol=1e-6, equal_nan=True)
    assert b.camera.fx == pytest.approx(sim.camera.fx) and b.world == sim.world
    for i in (3, 42):
        assert np.array_equal(b.frame(i).rgb(), sim.frame(i).rgb())
        assert np.allclose(b.frame(i).depth(), sim.frame(i).depth(), atol=1e-6)
        assert np.array_equal(b.frame(i).instances(), sim.frame(i).instances())


def test_bag_with_millimetre_depth(real_path_sequence: Path, tmp_path: Path) -> None:
    path = write_bag(real_path_sequence, tmp_path / "mm.bag", depth_encoding="16UC1", simulated_extras=False)
    b, sim = open_sequence(path), open_sequence(real_path_sequence)
    assert np.allclose(b.frame(5).depth(), sim.frame(5).depth(), atol=0.0006)
    assert b.world is None and b.frame(5).instances() is None


def test_pipeline_runs_through_folder_archive_and_bag(tum_folder: Path, tgz: Path, bag: Path, tmp_path: Path) -> None:
    results = {}
    for name, path in (("folder", tum_folder), ("tgz", tgz), ("bag", bag)):
        settings = RunSettings(detector_name="simulated") if name == "bag" else RunSettings(detector_name="yolo")
        metrics, _ = run(path, tmp_path / name, settings, cache_dir=tmp_path / "cache", progress=SILENT)
        results[name] = metrics
        assert metrics["frames"] == 60 and (tmp_path / name / "estimate.txt").exists()
    # TUM folders carry no wheel odometry: the run says it used visual odometry and aligns in the plane.
    assert results["folder"]["odometry_source"].startswith("visual") and results["folder"]["alignment"] == "se2"
    assert results["tgz"]["slam"]["ate_mean"] == pytest.approx(results["folder"]["slam"]["ate_mean"], abs=1e-9)
    assert results["bag"]["odometry_source"] == "wheel" and results["bag"]["observations"] > 0
    # Visual odometry on these frames follows the real path to within a few decimetres.
    assert results["folder"]["odometry"]["ate_mean"] < 0.5


def test_bag_without_images_or_depth(real_path_sequence: Path, tmp_path: Path) -> None:
    no_images = write_bag(real_path_sequence, tmp_path / "noimg.bag", images=False, depth=False)
    with pytest.raises(InputError, match="no image topic /camera/rgb/image_color"):
        open_sequence(no_images)
    no_depth = write_bag(real_path_sequence, tmp_path / "nodepth.bag", depth=False)
    assert_clean_error(slamscope("run", str(no_depth), "--out", str(tmp_path / "run")), "nodepth.bag",
                       "no depth topic /camera/depth/image")
    other = write_bag(real_path_sequence, tmp_path / "other.bag", rgb_topic="/kinect/rgb")
    assert len(open_sequence(other, topics={"rgb": "/kinect/rgb"})) == 60


def test_unreadable_archive_and_bag(tmp_path: Path) -> None:
    bad = tmp_path / "broken.tgz"
    bad.write_bytes(b"\x1f\x8b\x08 this is not gzip")
    assert_clean_error(slamscope("run", str(bad), "--out", str(tmp_path / "run")), "broken.tgz", "not a readable archive")
    badbag = tmp_path / "broken.bag"
    badbag.write_bytes(b"#ROSBAG V2.0\nnonsense")
    assert_clean_error(slamscope("run", str(badbag), "--out", str(tmp_path / "run")), "broken.bag", "not a readable ROS bag")
    assert not (tmp_path / "run").exists()


def test_ground_truth_that_does_not_overlap(tum_folder: Path, tmp_path: Path) -> None:
    copy = tmp_path / "shifted"
    shutil.copytree(tum_folder, copy)
    lines = []
    for line in (copy / "groundtruth.txt").read_text().splitlines():
        if line.startswith("#"):
            lines.append(line)
            continue
        t, *rest = line.split()
        lines.append(" ".join([f"{float(t) + 1000:.6f}", *rest]))
    (copy / "groundtruth.txt").write_text("\n".join(lines) + "\n")
    assert_clean_error(slamscope("run", str(copy), "--out", str(tmp_path / "run")), "groundtruth.txt", "does not overlap")


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_ros2_bags_through_the_any_reader(bag: Path, real_path_sequence: Path, tmp_path: Path, storage: str) -> None:
    from rosbags.convert import convert

    dst = tmp_path / f"ros2-{storage}"
    convert([bag], dst, storage, 8, None, "file", None, None, [], [], [], [])
    b, sim = open_sequence(dst), open_sequence(real_path_sequence)
    assert len(b) == len(sim) and b.odometry_source == "wheel"
    assert np.allclose(b.ground_truth, sim.ground_truth, atol=1e-6, equal_nan=True)
    assert np.array_equal(b.frame(7).rgb(), sim.frame(7).rgb())
    if storage == "mcap":
        assert len(open_sequence(next(dst.glob("*.mcap")))) == len(sim)
