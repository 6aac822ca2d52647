"""`slamscope simulate`: write a TUM-format RGB-D sequence of a world along a trajectory."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import numpy as np

from slam.core.camera import SIMULATED, Camera
from slam.core.errors import InputError
from slam.core.geometry import camera_poses_from_base, yaw_quat
from slam.core.progress import TERMINAL, Progress
from slam.core.sequence import DEPTH_SCALE, Frame
from slam.core.trajectory import TumTrajectory
from slam.io.formats import format_file_list, format_tum_trajectory, read_json, to_json
from slam.io.outputs import OutputKind, atomic_directory, register_output
from slam.presets import PAPER_ODOMETRY, check_preset
from slam.sim.odometry import OdometryNoise, noisy_odometry, true_calibration
from slam.sim.render import DepthNoise, Renderer
from slam.sim.trajectory import CAMERA_RATE, TRAJECTORY_KINDS, loop_trajectory, random_trajectory, trajectory_from_tum
from slam.sim.world import World, generate_world_around, load_world

# zlib's fastest level and one fixed PNG filter per image kind: libpng's default tries all five filters on
# every row, most of the encoding's time. The pixels are the same (every PNG is lossless); on the demo's
# frames (bench/bench_render.py) encoding takes 12.5 ms a frame from 36, decoding 6.4 ms from 8.7, and the
# files are no larger (colour 13 kB, depth 269 kB, instances 5 kB).
PNG_FAST = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]
PNG_DEPTH = [cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE,
             cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP]  # noisy 16-bit depth: each row against the one above
PNG_PARAMETERS = {"rgb": PNG_FAST, "depth": PNG_DEPTH, "instances": PNG_FAST}  # by the folder each kind goes to


SEQUENCE = register_output(OutputKind("sequence", "a simulated sequence", ("simulation.json", "rgb.txt", "depth.txt")))


@dataclass
class SimulationSettings:
    world: str = "paper-room"
    trajectory: str = "loop"
    trajectory_from: str | None = None
    frames: int = 900
    seed: int = 0
    start_time: float = 0.0
    depth_noise: DepthNoise = field(default_factory=DepthNoise)
    odometry_noise: OdometryNoise = field(default_factory=OdometryNoise)
    preset: str | None = None  # slam.presets: the bundle the noise settings started from

    def as_dict(self) -> dict:
        """The settings as simulation.json and a dataset record them (OdometryNoise.as_dict: the error
        sources that are off left out)."""
        return {**asdict(self), "odometry_noise": self.odometry_noise.as_dict()}


def apply_simulation_preset(settings: SimulationSettings, name: str) -> SimulationSettings:
    """The preset's odometry error sources (slam.presets); flags given after it override single values."""
    check_preset(name)
    for key, value in PAPER_ODOMETRY.items():
        setattr(settings.odometry_noise, key, value)
    settings.preset = name
    return settings


def make_trajectory(settings: SimulationSettings, world: World | None) -> tuple[np.ndarray, np.ndarray]:
    """(stamps, base poses) for the settings; `world` is None when it is to be generated around."""
    if settings.trajectory_from:
        stamps, poses = trajectory_from_tum(settings.trajectory_from)
        if settings.frames:
            stamps, poses = stamps[: settings.frames], poses[: settings.frames]
        return stamps, poses
    if settings.trajectory not in TRAJECTORY_KINDS:
        kinds = ", ".join(TRAJECTORY_KINDS)
        raise InputError(f"unknown trajectory {settings.trajectory!r}; expected one of {kinds} or --trajectory-from FILE")
    if world is None:
        raise InputError("--world around needs --trajectory-from FILE (the objects are placed around a given path)")
    make = loop_trajectory if settings.trajectory == "loop" else random_trajectory
    poses = make(world, settings.frames, settings.seed)
    return settings.start_time + np.arange(len(poses)) / CAMERA_RATE, poses


def simulate(settings: SimulationSettings, out: str | Path, progress: Progress = TERMINAL,
             on_frame: Callable[[Path, int], None] | None = None) -> Path:
    """Write the sequence folder atomically; the same settings give the same files. `progress` hears the
    step "simulating" as it goes (the app's page shows it while it prepares the demo). `on_frame(folder,
    i)` hears each frame as its images are on disk, in the folder being written (whose lists, poses,
    world and camera are written first, so that it reads as a sequence of the frames so far; its
    simulation.json comes last, and the folder moves to `out` when all is written)."""
    if settings.frames < 2 and not settings.trajectory_from:
        raise InputError(f"--frames must be at least 2, found {settings.frames}")
    world = None if settings.world == "around" else load_world(settings.world)
    stamps, poses = make_trajectory(settings, world)
    if world is None:
        world = generate_world_around(poses[:, :2], settings.seed)
    camera = SIMULATED
    renderer = Renderer(world, camera, settings.depth_noise)
    odometry = noisy_odometry(poses, settings.odometry_noise, np.random.default_rng([settings.seed, 2]))
    names = [f"{t:.6f}.png" for t in stamps]
    world_file = settings.world if settings.world.endswith(".json") else None
    with atomic_directory(out, SEQUENCE, [settings.trajectory_from, world_file]) as tmp:
        for sub in ("rgb", "depth", "instances"):
            (tmp / sub).mkdir()
        _write_texts(tmp, stamps, names, poses, odometry, world, camera)
        # The PNGs are encoded on threads of their own (OpenCV lets the GIL go) while the next frame
        # renders: the same images, the same files, a third of a frame's time no longer in line.
        with progress.step("simulating", len(poses)) as advance, ThreadPoolExecutor(2, thread_name_prefix="png") as writer:
            pending: deque[tuple[int, list[Future]]] = deque()  # per frame in flight, its three writes

            def written() -> None:  # the oldest frame in flight, on disk
                i, writes = pending.popleft()
                for done in writes:
                    done.result()
                if on_frame is not None:
                    on_frame(tmp, i)

            for i in range(len(poses)):
                rgb, depth, instances = renderer.render(poses[i], np.random.default_rng([settings.seed, 1, i]))
                pending.append((i, [writer.submit(_write_png, tmp / kind / names[i], image, PNG_PARAMETERS[kind])
                                    for kind, image in _images(rgb, depth, instances)]))
                while len(pending) > 2:  # two frames in flight at most: memory stays flat
                    written()
                advance()
            while pending:
                written()
        (tmp / "simulation.json").write_text(to_json({"generator": "slamscope simulate", **settings.as_dict(),
                                                      "camera": camera.as_dict(), "rate_hz": CAMERA_RATE}))
    return Path(out)


def _write_texts(folder: Path, stamps: np.ndarray, names: list[str], poses: np.ndarray, odometry: np.ndarray,
                 world: World, camera: Camera) -> None:
    """The sequence's files lists, ground truth, odometry, world and camera."""
    (folder / "rgb.txt").write_text(format_file_list(stamps, [f"rgb/{n}" for n in names], "color images"))
    (folder / "depth.txt").write_text(format_file_list(stamps, [f"depth/{n}" for n in names], "depth maps"))
    xyz, quat = camera_poses_from_base(poses)
    (folder / "groundtruth.txt").write_text(format_tum_trajectory(
        TumTrajectory(stamps, xyz, quat), "ground truth: camera optical frame in the world (TUM convention)"))
    odo_xyz = np.column_stack([odometry[:, :2], np.zeros(len(odometry))])
    (folder / "odometry.txt").write_text(format_tum_trajectory(
        TumTrajectory(stamps, odo_xyz, yaw_quat(odometry[:, 2])),
        "wheel odometry: robot base in the odom frame (which starts at the true first pose)"))
    (folder / "world.json").write_text(to_json(world.as_dict()))
    (folder / "camera.json").write_text(to_json(camera.as_dict()))


def _images(rgb: np.ndarray, depth: np.ndarray, instances: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """A rendered frame's three images as their PNGs hold them (OpenCV's BGR; depth in 1/DEPTH_SCALE m)."""
    return [("rgb", rgb[:, :, ::-1]), ("depth", np.rint(depth * DEPTH_SCALE).astype(np.uint16)), ("instances", instances)]


def _write_png(path: Path, image: np.ndarray, how: list[int] = PNG_FAST) -> None:
    """Encoded in memory (`how`: OpenCV's PNG parameters), written by Python: a full disk is one OSError,
    where cv2.imwrite's libpng printed lines of its own and returned False."""
    ok, data = cv2.imencode(".png", image, how)
    if not ok:
        raise OSError(f"{path}: OpenCV could not encode the image")
    path.write_bytes(data.tobytes())


class SimulatedSequence:
    """The sequence `simulate` would write, rendered in memory frame by frame instead (for building
    training sets without writing images). Frames equal the written ones, depth quantised the same,
    with `render_step` 1; with k > 1 a ray per k x k block of pixels (slam.sim.render), about k^2
    times cheaper. `threads`: the ray caster's (0: all cores)."""

    def __init__(self, settings: SimulationSettings, render_step: int = 1, threads: int = 0) -> None:
        self.settings, self.render_step = settings, render_step
        world = None if settings.world == "around" else load_world(settings.world)
        self.stamps, self.poses = make_trajectory(settings, world)
        self.world_model = world or generate_world_around(self.poses[:, :2], settings.seed)
        self.world = self.world_model.as_dict()
        self.camera = SIMULATED
        self.name = f"sim-{self.world_model.name}-{settings.trajectory}-seed{settings.seed}"
        self.renderer = Renderer(self.world_model, self.camera, settings.depth_noise, render_step, threads)
        self.odometry = noisy_odometry(self.poses, settings.odometry_noise, np.random.default_rng([settings.seed, 2]))
        self.odometry_source = "wheel"
        self.ground_truth = self.poses.copy()
        self.path = None  # rendered in memory
        self.ground_truth_camera = None
        self.depth_scale = None  # depth is rendered in metres (quantised as the PNGs would be)
        self.warnings: list[str] = []
        self._cached: tuple[int, tuple] | None = None
        self._visible: dict[int, dict[int, np.ndarray]] = {}

    concurrent_reads = False  # frames are rendered, and the last kept, one at a time

    def __len__(self) -> int:
        return len(self.stamps)

    def _render(self, index: int, colour: bool) -> tuple[np.ndarray | None, np.ndarray, np.ndarray]:
        # Colour is shaded only when asked for (the simulated detector needs depth and ids only).
        if self._cached is None or self._cached[0] != index or (colour and self._cached[1][0] is None):
            rng = np.random.default_rng([self.settings.seed, 1, index])
            rgb, depth, instances = self.renderer.render(self.poses[index], rng, colour=colour, depth_scale=DEPTH_SCALE)
            self._cached = (index, (rgb, depth, instances))
        return self._cached[1]

    def frame(self, index: int) -> Frame:
        return Frame(index, float(self.stamps[index]), self.name, lambda: self._render(index, True)[0],
                     lambda: self._render(index, False)[1], lambda: self._render(index, False)[2])

    def visible_centroids(self, index: int) -> dict[int, np.ndarray]:
        """Frame `index`'s objects' visible parts' true centroids (Renderer.visible_centroids), kept."""
        if index not in self._visible:
            self._visible[index] = self.renderer.visible_centroids(self.poses[index])
        return self._visible[index]

    def observation_errors(self, records: list) -> dict[str, np.ndarray]:
        """Per observation of these front-end records (slam.types.FrameRecord) of a sequence of
        these settings, at any render step: `frame`, `instance` (the true object's id), `point`
        (the observed point in the world: the true pose plus the range and bearing), `to_visible`
        (its distance to the true centroid of the object's visible part) and `to_centre` (to the
        object's centre). False positives are left out."""
        centres = {o.id: np.array([o.x, o.y]) for o in self.world_model.objects}
        rows: list[tuple[float, ...]] = []
        for r in records:
            x, y, theta = self.poses[r.index]
            for o in r.observations:
                obj = r.detections[o.detection].instance
                if obj < 0:  # a false positive
                    continue
                visible = self.visible_centroids(r.index)[obj][:2]
                p = np.array([x + o.range * np.cos(theta + o.bearing), y + o.range * np.sin(theta + o.bearing)])
                rows.append((r.index, obj, *p, np.linalg.norm(p - visible), np.linalg.norm(p - centres[obj])))
        a = np.array(rows, dtype=float).reshape(-1, 6)
        return {"frame": a[:, 0].astype(int), "instance": a[:, 1].astype(int), "point": a[:, 2:4],
                "to_visible": a[:, 4], "to_centre": a[:, 5]}

    def fingerprint(self) -> str:
        import hashlib
        import json

        key = self.settings.as_dict()
        if self.render_step != 1:  # other frames; the full render keeps the fingerprint (and caches) it had
            key["render_step"] = self.render_step
        return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def simulated_wheels_calibration(sequence: object) -> dict | None:
    """The true calibration of a simulated sequence's wheels (slam.sim.odometry.true_calibration), from its
    settings (made in memory) or its simulation.json; None for a recording, or a simulation whose record
    does not say (the truth is shown beside self-calibration's estimate only where it is known)."""
    if isinstance(sequence, SimulatedSequence):
        return true_calibration(sequence.settings.as_dict()["odometry_noise"])
    path = getattr(sequence, "path", None)
    if path is None or not (Path(path) / "simulation.json").is_file():
        return None
    try:
        record = read_json(Path(path) / "simulation.json")
    except InputError:
        return None
    return true_calibration(record.get("odometry_noise")) if isinstance(record, dict) else None
