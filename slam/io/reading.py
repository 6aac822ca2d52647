"""What the sequence readers share (the TUM folder in slam.sources, the archive in slam.tumarchive,
the bag in slam.bagreader): the frame, image decoding, camera files, TUM's stamped file lists and
their association, and recorded poses at the frames' stamps. It imports no reader, so each of them
imports it and slam.sources picks among them."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from slam.errors import InputError
from slam.fileio import TumTrajectory, _check_increasing, _data_lines, read_json, read_tum_trajectory
from slam.geometry import base_poses_from_camera, interpolate_planar, yaw_poses
from slam.metrics import associate
from slam.pngcheck import SIGNATURE as PNG_SIGNATURE
from slam.pngcheck import check_png_bytes
from slam.types import FREIBURG1, FREIBURG2, FREIBURG3, Camera

DEPTH_SCALE = 5000.0  # depth PNG units per metre: TUM's (and the simulator's); RealSense and most others write 1000
MAX_STAMP_DIFF = 0.02  # seconds, for rgb/depth/ground-truth association
# ORB-SLAM2's pairing of colour and depth images, made by TUM's associate.py (the second name is
# what some guides write).
ASSOCIATION_FILES = ("associations.txt", "association.txt")


@dataclass
class Frame:
    """One RGB-D frame; its images are decoded on first use, from wherever the sequence keeps them."""

    index: int
    stamp: float
    source: str  # where the frame lives (folder, archive or bag), for messages
    load_rgb: Callable[[], np.ndarray]
    load_depth: Callable[[], np.ndarray]
    load_instances: Callable[[], np.ndarray | None] | None = None

    def rgb(self) -> np.ndarray:
        """(H,W,3) uint8, RGB order."""
        return self.load_rgb()

    def depth(self) -> np.ndarray:
        """(H,W) float32 metres, 0 = no reading."""
        return self.load_depth()

    def instances(self) -> np.ndarray | None:
        """(H,W) uint16 object ids of a simulated sequence (0 = walls and floor), else None."""
        return None if self.load_instances is None else self.load_instances()


def _decode(data: bytes | Path, flags: int, name: str, what: str) -> np.ndarray | None:
    """An image decoded; a PNG is checked whole first, because OpenCV's libpng prints lines of its own
    on stderr for a broken one (and OpenCV a warning for a missing file) before returning None."""
    if isinstance(data, Path):
        try:
            data = data.read_bytes()
        except FileNotFoundError:
            raise InputError(f"{name}: file not found; expected the {what}") from None
        except OSError as e:
            raise InputError(f"{name}: cannot read the {what} ({e.strerror})") from None
    if data.startswith(PNG_SIGNATURE):
        check_png_bytes(data, name, what=what)
    return cv2.imdecode(np.frombuffer(data, np.uint8), flags)


def decode_rgb(data: bytes | Path, name: str) -> np.ndarray:
    img = _decode(data, cv2.IMREAD_COLOR, name, "colour image")
    if img is None:
        raise InputError(f"{name}: cannot read the colour image (missing or not an image)")
    return np.ascontiguousarray(img[:, :, ::-1])


def decode_depth_png(data: bytes | Path, name: str, scale: float = DEPTH_SCALE) -> np.ndarray:
    """A 16-bit depth PNG in metres, `scale` units per metre (0 stays 0: no reading)."""
    img = _decode(data, cv2.IMREAD_UNCHANGED, name, "depth image")
    if img is None:
        raise InputError(f"{name}: cannot read the depth image (missing or not an image)")
    if img.dtype != np.uint16 or img.ndim != 2:
        channels = 1 if img.ndim == 2 else img.shape[2]
        raise InputError(f"{name}: expected a 16-bit single-channel depth PNG ({scale:g} per metre), "
                         f"found {img.dtype} with {channels} channel(s)")
    return img.astype(np.float32) / scale


def decode_instances(data: bytes | Path, name: str) -> np.ndarray:
    img = _decode(data, cv2.IMREAD_UNCHANGED, name, "instance image")
    if img is None or img.dtype != np.uint16 or img.ndim != 2:
        raise InputError(f"{name}: expected a 16-bit single-channel instance PNG")
    return img


def camera_for(name: str, camera_file: Path | None = None) -> Camera:
    """A camera file (see load_camera_file), else the freiburg intrinsics the sequence's name says
    (freiburg2 when it says none)."""
    if camera_file is not None:
        return read_camera_file(camera_file)
    low = name.lower()
    if "freiburg1" in low or "fr1" in low:
        return FREIBURG1
    if "freiburg3" in low or "fr3" in low:
        return FREIBURG3
    return FREIBURG2


@dataclass(frozen=True)
class CameraFile:
    """What a camera file says: the intrinsics and, where it gives one, the depth PNGs' units per metre."""

    camera: Camera
    depth_scale: float | None = None


def read_camera_file(path: Path) -> Camera:
    return load_camera_file(path).camera


def load_camera_file(path: Path) -> CameraFile:
    """JSON like camera.json (an optional "depth_scale" key), an ORB-SLAM2 settings YAML (Camera.fx,
    .fy, .cx, .cy, .k1, .k2, .p1, .p2, .k3, DepthMapFactor), or one line 'fx fy cx cy [d0 d1 d2 d3 d4]'."""
    path = Path(path)
    if path.suffix == ".json":
        return camera_file_from_dict(read_json(path), path)
    if path.suffix in (".yaml", ".yml"):
        return _read_orbslam_settings(path)
    try:
        lines = [ln.split() for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
        values = [float(v) for v in lines[0]]
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except (IndexError, ValueError):
        raise InputError(f"{path}:1: expected 'fx fy cx cy [d0 d1 d2 d3 d4]'") from None
    if len(values) not in (4, 9):
        raise InputError(f"{path}:1: expected 4 or 9 numbers 'fx fy cx cy [d0 d1 d2 d3 d4]', found {len(values)}")
    return CameraFile(Camera(640, 480, *values[:4], tuple(values[4:])))


def camera_file_from_dict(d: dict, where: str | Path) -> CameraFile:
    """A camera.json's content: Camera.as_dict()'s keys and an optional "depth_scale"."""
    try:
        camera = Camera.from_dict(d)
    except (KeyError, TypeError, ValueError, AttributeError):
        raise InputError(f"{where}: expected width, height, fx, fy, cx, cy (and distortion, depth_scale)") from None
    scale = d.get("depth_scale")
    return CameraFile(camera, None if scale is None else checked_depth_scale(scale, f"{where}: depth_scale"))


def checked_depth_scale(value: object, what: str) -> float:
    """A depth scale (units per metre) must be a finite number above zero."""
    try:
        scale = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        scale = float("nan")
    if isinstance(value, bool) or not np.isfinite(scale) or scale <= 0:
        raise InputError(f"{what} must be a number of depth units per metre above 0 (e.g. 1000, 5000), found {value!r}")
    return scale


def _read_orbslam_settings(path: Path) -> CameraFile:
    """ORB-SLAM2's settings file: OpenCV FileStorage YAML (a '%YAML:1.0' header), read by OpenCV itself."""
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    expected = "expected ORB-SLAM2's camera settings (OpenCV YAML with a %YAML:1.0 header: Camera.fx, Camera.fy, ...)"
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error as e:
        reason = str(e).strip().splitlines()[-1] if str(e).strip() else "unreadable"
        raise InputError(f"{path}: not an OpenCV YAML file ({reason}); {expected}") from None
    if not storage.isOpened():
        raise InputError(f"{path}: cannot be read as OpenCV YAML; {expected}")

    def number(key: str, default: float | None = None) -> float:
        node = storage.getNode(key)
        if node.empty() or node.isNone():
            if default is None:
                raise InputError(f"{path}: no {key}; {expected}")
            return default
        if not (node.isReal() or node.isInt()):
            raise InputError(f"{path}: {key} must be a number; {expected}")
        return float(node.real())

    try:
        fx, fy, cx, cy = (number(f"Camera.{k}") for k in ("fx", "fy", "cx", "cy"))
        distortion = tuple(number(f"Camera.{k}", 0.0) for k in ("k1", "k2", "p1", "p2", "k3"))
        # ORB-SLAM2's own example files give no image size; its cameras (TUM, RealSense) are 640 x 480.
        width, height = int(number("Camera.width", 640)), int(number("Camera.height", 480))
        factor = storage.getNode("DepthMapFactor")
        scale = None if factor.empty() or factor.isNone() else checked_depth_scale(number("DepthMapFactor"),
                                                                                  f"{path}: DepthMapFactor")
    finally:
        storage.release()
    return CameraFile(Camera(width, height, fx, fy, cx, cy, distortion if any(distortion) else ()), scale)


def _planar_at(path: Path, stamps: np.ndarray, what: str, camera_frame: bool, text: str | None = None) -> np.ndarray:
    """A TUM trajectory file as planar base poses at `stamps`, nan outside its time range."""
    traj = read_tum_trajectory(path, text)
    return planar_at(traj.stamps, traj.xyz, traj.quat, stamps, f"{path}: the {what}", camera_frame)


def planar_at(t: np.ndarray, xyz: np.ndarray, quat: np.ndarray, stamps: np.ndarray, what: str,
              camera_frame: bool) -> np.ndarray:
    """Poses (camera optical frame, or base frame) as planar base poses at `stamps`, nan outside their time range."""
    traj = TumTrajectory(t, xyz, quat)
    planar = base_poses_from_camera(traj.xyz, traj.quat) if camera_frame else yaw_poses(traj.xyz, traj.quat)
    out = interpolate_planar(traj.stamps, planar, stamps)
    # No pose within MAX_STAMP_DIFF of a frame (before, after, or in a gap of the ground truth): none there.
    nearest = np.clip(np.searchsorted(traj.stamps, stamps), 1, len(traj.stamps) - 1) if len(traj.stamps) > 1 else None
    if nearest is None:
        gap = np.abs(stamps - traj.stamps[0])
    else:
        gap = np.minimum(np.abs(traj.stamps[nearest] - stamps), np.abs(traj.stamps[nearest - 1] - stamps))
    outside = gap > MAX_STAMP_DIFF
    out[outside] = np.nan
    if outside.all():
        raise InputError(f"{what} does not overlap the frames' timestamps "
                         f"({traj.stamps[0]:.3f}-{traj.stamps[-1]:.3f} vs {stamps[0]:.3f}-{stamps[-1]:.3f})")
    return out


ASSOCIATION_FIELDS = "rgb_timestamp rgb_file depth_timestamp depth_file"


def _stamped_lines(path: Path, text: str | None, fields: str) -> tuple[list[float], list[list[str]], list[int]]:
    """A list of stamped files in file order (rgb.txt: 'timestamp filename'; associations.txt:
    ASSOCIATION_FIELDS): every timestamp field parsed, the order not checked yet."""
    names = fields.split()
    stamps, rows, numbers = [], [], []
    for number, row in _data_lines(path, text):
        if len(row) < len(names):
            raise InputError(f"{path}:{number}: expected '{fields}', found {' '.join(row)!r}")
        for k, name in enumerate(names):
            if name.endswith("timestamp"):
                try:
                    value = float(row[k])
                except ValueError:
                    raise InputError(f"{path}:{number}: expected a timestamp, found {row[k]!r}") from None
                if k == 0:
                    stamps.append(value)
        rows.append(row)
        numbers.append(number)
    if not rows:
        raise InputError(f"{path}: no entries; expected lines '{fields}'")
    return stamps, rows, numbers


def _in_order(path: Path, stamps: list[float], numbers: list[int]) -> None:
    try:
        _check_increasing(path, stamps, numbers)
    except InputError as e:
        # Capture scripts that write the time since the previous frame (or a clock that jumps) give
        # lists that cannot be timed, but whose order is right: the frame index can stand in.
        raise InputError(f"{e}, or re-stamp the frames by their order with --restamp HZ (e.g. --restamp 30)") from None


def associated_file_lists(rgb: Path, depth: Path, where: str | Path, rgb_text: str | None = None,
                          depth_text: str | None = None, *, associations: Path | None = None,
                          associations_text: str | None = None,
                          restamp: float | None = None) -> tuple[np.ndarray, list[str], list[str]]:
    """The frames' stamps (the colour images') and each frame's colour and depth file names.

    From `associations` (ORB-SLAM2's associations.txt, ASSOCIATION_FIELDS a line) where given, else
    rgb.txt and depth.txt associated within MAX_STAMP_DIFF; lists are read from disk or from `*_text`.
    With `restamp` (Hz) the listed stamps are not used: frame i is stamped i / restamp, and rgb.txt
    and depth.txt pair line by line."""
    if associations is not None:
        stamps, rows, numbers = _stamped_lines(associations, associations_text, ASSOCIATION_FIELDS)
        if restamp is None:
            _in_order(associations, stamps, numbers)
        out = np.array(stamps), [r[1] for r in rows], [r[3] for r in rows]
    else:
        (rgb_stamps, rgb_rows, rgb_numbers), (depth_stamps, depth_rows, depth_numbers) = (
            _stamped_lines(rgb, rgb_text, "timestamp filename"), _stamped_lines(depth, depth_text, "timestamp filename"))
        if restamp is not None:
            if len(rgb_rows) != len(depth_rows):
                raise InputError(f"{where}: with --restamp, rgb.txt and depth.txt pair line by line, but they list "
                                 f"{len(rgb_rows)} and {len(depth_rows)} images; give an associations.txt")
            i_rgb = i_depth = np.arange(len(rgb_rows))
        else:
            _in_order(rgb, rgb_stamps, rgb_numbers)
            _in_order(depth, depth_stamps, depth_numbers)
            i_rgb, i_depth = associate(np.array(rgb_stamps), np.array(depth_stamps), MAX_STAMP_DIFF)
            if len(i_rgb) == 0:
                raise InputError(f"{where}: no rgb.txt and depth.txt timestamps match within {MAX_STAMP_DIFF} s")
        out = (np.array(rgb_stamps)[i_rgb], [rgb_rows[i][1] for i in i_rgb], [depth_rows[i][1] for i in i_depth])
    if restamp is not None:
        out = (np.arange(len(out[1])) / checked_rate(restamp), out[1], out[2])
    return out


def checked_rate(hz: object) -> float:
    rate = float(hz) if isinstance(hz, int | float) and not isinstance(hz, bool) else float("nan")
    if not np.isfinite(rate) or rate <= 0:
        raise InputError(f"--restamp must be a frame rate in Hz above 0 (e.g. 30), found {hz!r}")
    return rate


def depth_scale_for(flag: float | None, camera_file: CameraFile | None) -> float:
    """Depth units per metre: the flag's, else the camera file's, else TUM's DEPTH_SCALE."""
    if flag is not None:
        return checked_depth_scale(flag, "--depth-scale")
    if camera_file is not None and camera_file.depth_scale is not None:
        return camera_file.depth_scale
    return DEPTH_SCALE


def reading_digest(camera: Camera, camera_file: Path | None, depth_scale: float, restamp: float | None) -> str:
    """What the reading options change in the frames (for the caches' fingerprints); empty at the
    defaults, so that caches made before these options existed stay valid."""
    parts = []
    if camera_file is not None:
        parts.append(repr(camera))
    if depth_scale != DEPTH_SCALE:
        parts.append(f"depth_scale={depth_scale!r}")
    if restamp is not None:
        parts.append(f"restamp={restamp!r}")
    return ";".join(parts)


@dataclass
class RecordedPoses:
    """A folder's or archive's groundtruth.txt and odometry.txt at the frames."""

    ground_truth: np.ndarray | None  # (N,3) planar base poses, nan where there is none
    ground_truth_camera: TumTrajectory | None  # the camera poses as recorded (for the planarity check)
    odometry: np.ndarray | None  # (N,3) planar base poses
    warnings: list[str]


def recorded_poses(where: Path, stamps: np.ndarray, restamp: float | None,
                   read: Callable[[str], tuple[Path, str | None] | None]) -> RecordedPoses:
    """Ground truth and wheel odometry at the frame stamps; `read(name)` gives a file's path (and its
    text, from an archive) or None where the sequence has no such file."""
    gt, odo = read("groundtruth.txt"), read("odometry.txt")
    if restamp is not None and (gt or odo):
        # Re-stamped frames have no clock in common with the recorded poses, so these cannot be matched.
        names = " and ".join(f[0].name for f in (gt, odo) if f)
        return RecordedPoses(None, None, None, [f"{where}: {names} not used: with --restamp the frames' times are "
                                                f"their index / {restamp:g} Hz, which the poses' stamps do not share"])
    camera = None if gt is None else read_tum_trajectory(*gt)
    ground_truth = None if camera is None else planar_at(camera.stamps, camera.xyz, camera.quat, stamps,
                                                         f"{gt[0]}: the ground truth", True)
    odometry = None if odo is None else _planar_at(odo[0], stamps, "odometry", camera_frame=False, text=odo[1])
    if odometry is not None and np.isnan(odometry).any():
        bad = int(np.argmax(np.isnan(odometry[:, 0])))
        raise InputError(
            f"{odo[0]}: no odometry at frame {bad} (t = {stamps[bad]:.6f}); expected odometry covering every frame"
        )
    return RecordedPoses(ground_truth, camera, odometry, [])
