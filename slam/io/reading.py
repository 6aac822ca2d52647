"""What the sequence readers share (the TUM folder in slam.sources, the archive in slam.tumarchive,
the bag in slam.bagreader): the frame, image decoding, camera files, TUM's stamped file lists and
their association, and recorded poses at the frames' stamps. It imports no reader, so each of them
imports it and slam.sources picks among them."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from slam.core.camera import Camera
from slam.core.errors import InputError
from slam.core.geometry import base_poses_from_camera, interpolate_planar, yaw_poses
from slam.core.sequence import DEPTH_SCALE
from slam.core.trajectory import TumTrajectory
from slam.io.formats import check_increasing, data_lines, match_stamps, read_tum_trajectory
from slam.io.png import SIGNATURE as PNG_SIGNATURE
from slam.io.png import check_png_bytes
from slam.limits import LIMITS, MAX_RESTAMP_HZ

MAX_STAMP_DIFF = 0.02  # seconds, for rgb/depth/ground-truth association
MIN_FRAME_GAP = 1.0 / MAX_RESTAMP_HZ  # seconds between frames, at least (a millisecond)
# ORB-SLAM2's pairing of colour and depth images, made by TUM's associate.py (the second name is
# what some guides write).
ASSOCIATION_FILES = ("associations.txt", "association.txt")


def _decode(data: bytes | Path, flags: int, name: str, what: str, size: tuple[int, int] | None = None) -> np.ndarray | None:
    """An image decoded; a PNG is checked whole first, because OpenCV's libpng prints lines of its own
    on stderr for a broken one (and OpenCV a warning for a missing file) before returning None. With
    `size` (the camera's width and height), an image of another size is one InputError."""
    if isinstance(data, Path):
        try:
            data = data.read_bytes()
        except FileNotFoundError:
            raise InputError(f"{name}: file not found; expected the {what}") from None
        except OSError as e:
            raise InputError(f"{name}: cannot read the {what} ({e.strerror})") from None
    if data.startswith(PNG_SIGNATURE):
        check_png_bytes(data, name, size, what=what)
    image = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if image is not None and size is not None and image.shape[1::-1] != tuple(size):
        raise InputError(f"{name}: the {what} is {image.shape[1]}x{image.shape[0]}; expected {size[0]}x{size[1]} "
                         "(the camera's)")
    return image


def decode_rgb(data: bytes | Path, name: str, size: tuple[int, int] | None = None) -> np.ndarray:
    img = _decode(data, cv2.IMREAD_COLOR, name, "colour image", size)
    if img is None:
        raise InputError(f"{name}: cannot read the colour image (missing or not an image)")
    return np.ascontiguousarray(img[:, :, ::-1])


def decode_depth_png(data: bytes | Path, name: str, scale: float = DEPTH_SCALE,
                     size: tuple[int, int] | None = None) -> np.ndarray:
    """A 16-bit depth PNG in metres, `scale` units per metre (0 stays 0: no reading), of `size` where given."""
    img = _decode(data, cv2.IMREAD_UNCHANGED, name, "depth image", size)
    if img is None:
        raise InputError(f"{name}: cannot read the depth image (missing or not an image)")
    if img.dtype != np.uint16 or img.ndim != 2:
        channels = 1 if img.ndim == 2 else img.shape[2]
        raise InputError(f"{name}: expected a 16-bit single-channel depth PNG ({scale:g} per metre), "
                         f"found {img.dtype} with {channels} channel(s)")
    return img.astype(np.float32) / scale


def decode_instances(data: bytes | Path, name: str, size: tuple[int, int] | None = None) -> np.ndarray:
    img = _decode(data, cv2.IMREAD_UNCHANGED, name, "instance image", size)
    if img is None or img.dtype != np.uint16 or img.ndim != 2:
        raise InputError(f"{name}: expected a 16-bit single-channel instance PNG")
    return img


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
    for number, row in data_lines(path, text):
        if len(row) < len(names):
            raise InputError(f"{path}:{number}: expected '{fields}', found {' '.join(row)!r}")
        for k, name in enumerate(names):
            if name.endswith("timestamp"):
                try:
                    value = float(row[k])
                except ValueError:
                    value = math.nan
                if not math.isfinite(value):  # float() reads "nan" and "inf" too
                    raise InputError(f"{path}:{number}: expected a timestamp, found {row[k]!r}")
                if k == 0:
                    stamps.append(value)
        rows.append(row)
        numbers.append(number)
    if not rows:
        raise InputError(f"{path}: no entries; expected lines '{fields}'")
    return stamps, rows, numbers


def _in_order(path: Path, stamps: list[float], numbers: list[int]) -> None:
    """A list of frames: their stamps increasing, each frame at least MIN_FRAME_GAP after the one before
    (the run's files keep stamps to the microsecond and match them within a millisecond)."""
    restamp = ", or re-stamp the frames by their order with --restamp HZ (e.g. --restamp 30)"
    try:
        check_increasing(path, stamps, numbers)
    except InputError as e:
        # Capture scripts that write the time since the previous frame (or a clock that jumps) give
        # lists that cannot be timed, but whose order is right: the frame index can stand in.
        raise InputError(f"{e}{restamp}") from None
    for i in range(1, len(stamps)):
        if stamps[i] - stamps[i - 1] < MIN_FRAME_GAP:
            raise InputError(f"{path}:{numbers[i]}: timestamp {stamps[i]:.6f} is within {MIN_FRAME_GAP * 1e3:g} ms of "
                             f"line {numbers[i - 1]}'s ({stamps[i - 1]:.6f}); expected each frame at its own time "
                             f"(is a line listed twice?){restamp}")


def _distinct_files(path: Path, rows: list[list[str]], numbers: list[int], column: int) -> None:
    """No image listed twice (a line doubled makes one image two frames)."""
    seen: dict[str, int] = {}
    for row, number in zip(rows, numbers, strict=True):
        name = row[column]
        if name in seen:
            raise InputError(f"{path}:{number}: {name} is listed again (first on line {seen[name]}); expected each "
                             "image once")
        seen[name] = number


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
        _distinct_files(associations, rows, numbers, 1)
        if restamp is None:
            _in_order(associations, stamps, numbers)
        out = np.array(stamps), [r[1] for r in rows], [r[3] for r in rows]
    else:
        (rgb_stamps, rgb_rows, rgb_numbers), (depth_stamps, depth_rows, depth_numbers) = (
            _stamped_lines(rgb, rgb_text, "timestamp filename"), _stamped_lines(depth, depth_text, "timestamp filename"))
        _distinct_files(rgb, rgb_rows, rgb_numbers, 1)
        _distinct_files(depth, depth_rows, depth_numbers, 1)
        if restamp is not None:
            if len(rgb_rows) != len(depth_rows):
                raise InputError(f"{where}: with --restamp, rgb.txt and depth.txt pair line by line, but they list "
                                 f"{len(rgb_rows)} and {len(depth_rows)} images; give an associations.txt")
            i_rgb = i_depth = np.arange(len(rgb_rows))
        else:
            _in_order(rgb, rgb_stamps, rgb_numbers)
            _in_order(depth, depth_stamps, depth_numbers)
            i_rgb, i_depth = match_stamps(np.array(rgb_stamps), np.array(depth_stamps), MAX_STAMP_DIFF)
            if len(i_rgb) == 0:
                raise InputError(f"{where}: no rgb.txt and depth.txt timestamps match within {MAX_STAMP_DIFF} s")
        out = (np.array(rgb_stamps)[i_rgb], [rgb_rows[i][1] for i in i_rgb], [depth_rows[i][1] for i in i_depth])
    if restamp is not None:
        out = (np.arange(len(out[1])) / checked_rate(restamp), out[1], out[2])
    return out


def checked_rate(hz: object) -> float:
    rule = LIMITS["restamp"]
    if hz is None or not rule.holds(hz):
        raise InputError(f"--restamp must be {rule.expected.removeprefix('null or ')}, found {hz!r}")
    return float(hz)  # type: ignore[arg-type]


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
