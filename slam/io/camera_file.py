"""Camera files: JSON like camera.json, ORB-SLAM2's settings YAML, TUM's one line; the freiburg
intrinsics a sequence's name implies; and the depth scale they, or a flag, give."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from slam.core.camera import FREIBURG1, FREIBURG2, FREIBURG3, Camera
from slam.core.errors import InputError
from slam.core.sequence import DEPTH_SCALE
from slam.io.formats import read_json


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


def depth_scale_for(flag: float | None, camera_file: CameraFile | None) -> float:
    """Depth units per metre: the flag's, else the camera file's, else TUM's DEPTH_SCALE."""
    if flag is not None:
        return checked_depth_scale(flag, "--depth-scale")
    if camera_file is not None and camera_file.depth_scale is not None:
        return camera_file.depth_scale
    return DEPTH_SCALE
