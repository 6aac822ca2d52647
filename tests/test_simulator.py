"""The simulator writes real TUM-format sequences, reproducibly from the seed."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import tum_file

from slam.core.camera import SIMULATED
from slam.core.geometry import base_poses_from_camera, camera_poses_from_base, wrap_angle
from slam.core.progress import SILENT
from slam.io.formats import read_json, read_tum_trajectory
from slam.io.sources import open_sequence
from slam.sim.odometry import OdometryNoise, noisy_odometry
from slam.sim.render import Renderer
from slam.sim.simulate import SimulationSettings, simulate
from slam.sim.trajectory import follow_waypoints, loop_trajectory, trajectory_from_tum
from slam.sim.world import generate_world_around, load_world


def _digest(folder: Path) -> str:
    h = hashlib.sha256()
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            h.update(p.relative_to(folder).as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def test_paper_room_has_the_papers_objects() -> None:
    world = load_world("paper-room")
    labels = [o.label for o in world.objects]
    assert labels.count("tvmonitor") == 19 and labels.count("bottle") == 18
    xmin, ymin, xmax, ymax = world.bounds
    assert (xmax - xmin, ymax - ymin) == (13.0, 10.0)
    office = {o.label for o in load_world("office").objects}
    assert {"chair", "diningtable", "pottedplant", "person"} <= office


def test_same_seed_same_files_other_seed_other_files(tmp_path: Path) -> None:
    a = simulate(SimulationSettings(frames=6, seed=5), tmp_path / "a", progress=SILENT)
    b = simulate(SimulationSettings(frames=6, seed=5), tmp_path / "b", progress=SILENT)
    c = simulate(SimulationSettings(frames=6, seed=6), tmp_path / "c", progress=SILENT)
    assert _digest(a) == _digest(b)
    assert _digest(a) != _digest(c)


def test_sequence_is_tum_format(short_sequence: Path) -> None:
    for name in ("rgb.txt", "depth.txt", "groundtruth.txt", "odometry.txt", "world.json", "simulation.json"):
        assert (short_sequence / name).is_file(), name
    depth_name = (short_sequence / "depth.txt").read_text().splitlines()[2].split()[1]
    depth = cv2.imread(str(short_sequence / depth_name), cv2.IMREAD_UNCHANGED)
    rgb = cv2.imread(str(short_sequence / depth_name.replace("depth", "rgb")), cv2.IMREAD_UNCHANGED)
    assert depth.dtype == np.uint16 and depth.shape == (480, 640)
    assert rgb.shape == (480, 640, 3)
    metres = depth[depth > 0] / 5000.0
    assert metres.min() >= 0.5 and metres.max() <= 5.0  # the Kinect's range
    sim = read_json(short_sequence / "simulation.json")
    assert sim["seed"] == 3 and sim["frames"] == 120 and "odometry_noise" in sim


def test_ground_truth_is_the_camera_optical_frame(short_sequence: Path) -> None:
    gt = read_tum_trajectory(short_sequence / "groundtruth.txt")
    seq = open_sequence(short_sequence)
    assert np.allclose(gt.xyz[:, 2], 0.59)  # the mount's height
    # The optical axis (camera z) is horizontal and points where the base heads.
    from slam.core.geometry import quat_to_matrix

    z_axis = quat_to_matrix(gt.quat)[:, :, 2]
    assert np.allclose(z_axis[:, 2], 0.0, atol=1e-6)
    heading = np.arctan2(z_axis[:, 1], z_axis[:, 0])
    assert np.allclose(wrap_angle(heading - seq.ground_truth[:, 2]), 0.0, atol=1e-5)


def test_camera_base_round_trip() -> None:
    poses = np.array([[1.0, 2.0, 0.3], [-4.0, 0.5, -2.9], [0.0, 0.0, np.pi - 1e-3]])
    xyz, quat = camera_poses_from_base(poses)
    back = base_poses_from_camera(xyz, quat)
    assert np.allclose(back[:, :2], poses[:, :2]) and np.allclose(wrap_angle(back[:, 2] - poses[:, 2]), 0)


def test_depth_matches_the_geometry_and_noise_grows_with_range() -> None:
    world = load_world("paper-room")
    renderer = Renderer(world, SIMULATED)
    # Facing the east wall (x = 6.5) from x = 3.0: the camera is 0.1 m ahead of the base.
    pose = np.array([3.0, -3.0, 0.0])
    rng = np.random.default_rng(0)
    _, depth, instances = renderer.render(pose, rng)
    centre = depth[230:250, 310:340]
    expected = 6.5 - 3.1
    assert instances[240, 325] == 0
    assert np.median(centre[centre > 0]) == pytest.approx(expected, abs=0.02)
    renderer.noise.lateral_px = 0.0
    near = renderer.render(np.array([5.0, -3.0, 0.0]), np.random.default_rng(1))[1][200:280, 280:360]
    far = renderer.render(np.array([2.5, -3.0, 0.0]), np.random.default_rng(1))[1][200:280, 280:360]
    assert np.std(far[far > 0]) > 2 * np.std(near[near > 0])


def test_generated_world_keeps_clear_of_the_path() -> None:
    t = np.linspace(0, 2 * np.pi, 400)
    path = np.column_stack([3 * np.cos(t), 2 * np.sin(t)])
    world = generate_world_around(path, seed=4, count=25)
    assert len(world.objects) == 25
    for o in world.objects:
        assert np.min(np.hypot(path[:, 0] - o.x, path[:, 1] - o.y)) - o.radius >= 0.5
    again = generate_world_around(path, seed=4, count=25)
    assert [o.as_dict() for o in again.objects] == [o.as_dict() for o in world.objects]


def test_unicycle_speed_and_turn_rate_are_pioneer_like() -> None:
    poses = loop_trajectory(load_world("paper-room"), 1500, seed=2)
    step = np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1])) * 30.0
    turn = np.abs(wrap_angle(np.diff(poses[:, 2]))) * 30.0
    assert step.max() <= 0.5 + 1e-9 and np.percentile(step, 50) >= 0.15
    assert turn.max() <= 0.8 + 1e-9
    assert np.all(load_world("paper-room").clearance(poses[:, :2]) > 0.4)


def test_trajectory_from_real_tum_ground_truth() -> None:
    path = tum_file("rgbd_dataset_freiburg2_pioneer_slam-groundtruth.txt")
    stamps, poses = trajectory_from_tum(path)
    gt = read_tum_trajectory(path)
    assert np.allclose(np.diff(stamps), 1 / 30.0)
    assert stamps[0] == gt.stamps[0] and stamps[-1] <= gt.stamps[-1]
    # The base is MOUNT_FORWARD behind the camera and the pioneer drives ~43 m.
    length = np.sum(np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1])))
    assert 35 < length < 50
    cam = np.interp(stamps[100], gt.stamps, gt.xyz[:, 0])
    assert abs(cam - poses[100, 0]) < 0.11


def test_odometry_noise_has_a_systematic_part() -> None:
    poses = follow_waypoints(np.array([[0, 0], [4, 0], [4, 4], [0, 4]], float), 1200, np.random.default_rng(0))
    exact = noisy_odometry(poses, OdometryNoise(0, 0, 0, 0, 0.0, 0.0), np.random.default_rng(1))
    assert np.allclose(exact, poses, atol=1e-9)
    # Only the systematic part: the same drift whatever the seed.
    sys_only = OdometryNoise(0, 0, 0, 0, 0.02, 0.05)
    a = noisy_odometry(poses, sys_only, np.random.default_rng(1))
    b = noisy_odometry(poses, sys_only, np.random.default_rng(2))
    assert np.allclose(a, b) and np.linalg.norm(a[-1, :2] - poses[-1, :2]) > 0.2
    random_only = OdometryNoise(0.05, 0.02, 0.05, 0.01, 0.0, 0.0)
    c = noisy_odometry(poses, random_only, np.random.default_rng(1))
    d = noisy_odometry(poses, random_only, np.random.default_rng(2))
    assert not np.allclose(c, d)


def test_in_memory_sequence_equals_the_written_one(short_sequence: Path) -> None:
    from slam.sim.simulate import SimulatedSequence

    written = open_sequence(short_sequence)
    live = SimulatedSequence(SimulationSettings(world="paper-room", trajectory="loop", frames=120, seed=3))
    assert len(live) == len(written)
    assert np.allclose(live.odometry, written.odometry, atol=1e-5)
    assert np.allclose(live.ground_truth, written.ground_truth, atol=1e-5)
    for i in (0, 77):
        a, b = live.frame(i), written.frame(i)
        assert np.array_equal(a.rgb(), b.rgb())
        assert np.allclose(a.depth(), b.depth(), atol=1e-6)
        assert np.array_equal(a.instances(), b.instances())


def test_the_written_pngs_hold_the_rendered_pixels_with_their_fixed_filters(tmp_path: Path) -> None:
    """simulate's PNGs (one fixed filter per kind, RLE for depth) decode to exactly what the renderer
    drew: colour, depth in 1/DEPTH_SCALE m, instance ids."""
    import cv2

    from slam.core.camera import SIMULATED
    from slam.core.sequence import DEPTH_SCALE
    from slam.sim.render import Renderer
    from slam.sim.simulate import PNG_PARAMETERS, SimulationSettings, _images, _write_png, make_trajectory
    from slam.sim.world import load_world

    settings = SimulationSettings(frames=40, seed=5)
    world = load_world(settings.world)
    _, poses = make_trajectory(settings, world)
    renderer = Renderer(world, SIMULATED, settings.depth_noise)
    for i in (0, 25):
        rgb, depth, instances = renderer.render(poses[i], np.random.default_rng([settings.seed, 1, i]))
        for kind, image in _images(rgb, depth, instances):
            path = tmp_path / f"{kind}{i}.png"
            _write_png(path, image, PNG_PARAMETERS[kind])
            back = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            assert back.dtype == image.dtype and np.array_equal(back, image), kind
        held = cv2.imread(str(tmp_path / f"depth{i}.png"), cv2.IMREAD_UNCHANGED)
        assert np.array_equal(held, np.rint(depth * DEPTH_SCALE).astype(np.uint16)) and held.any()
