"""Camera files: JSON like camera.json, ORB-SLAM2's settings YAML, TUM's one line; the freiburg
intrinsics a sequence's name implies; and the depth scale they, or a flag, give."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from slam.core.camera import FREIBURG1, FREIBURG2, FREIBURG3, Camera
from slam.core.checks import Range, is_number, quoted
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
    .fy, .cx, .cy, .k1, .k2, .p1, .p2, .k3, DepthMapFactor; its '%YAML:1.0' first line may be missing),
    or one line 'fx fy cx cy [d0 d1 d2 d3 d4]'; every value checked (checked_camera)."""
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
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read the camera file ({e})") from None
    except (IndexError, ValueError):
        raise InputError(f"{path}:1: expected 'fx fy cx cy [d0 d1 d2 d3 d4]'") from None
    if len(values) not in (4, 9):
        raise InputError(f"{path}:1: expected 4 or 9 numbers 'fx fy cx cy [d0 d1 d2 d3 d4]', found {len(values)}")
    names = ("fx", "fy", "cx", "cy")
    return CameraFile(checked_camera({"width": 640, "height": 480, **dict(zip(names, values[:4], strict=True)),
                                      "distortion": values[4:]}, f"{path}:1"))


# The distortion models OpenCV takes: k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tx ty]]]].
DISTORTION_COUNTS = (0, 4, 5, 8, 12, 14)
_SIZE = Range(1, 10_000, whole=True, what="a whole number of pixels from 1 to 10000")
_FOCAL = Range(0.0, 1e5, lo_open=True, what="a focal length in pixels above 0 (at most 100000)")


def _whole(value: object) -> object:
    """An integral float as JSON may write it (640.0) taken as the integer it is."""
    return int(value) if is_number(value) and float(value).is_integer() else value  # type: ignore[arg-type]


def checked_camera(d: object, where: str | Path) -> Camera:
    """A camera from its values (Camera.as_dict()'s keys), each checked for its type and range: the image
    size whole pixels, the focal lengths positive and finite, the principal point inside the image, and
    a distortion OpenCV takes (DISTORTION_COUNTS numbers); a bad one is one InputError naming it."""
    expected = "expected width, height, fx, fy, cx, cy (and distortion, depth_scale)"
    if not isinstance(d, dict):
        raise InputError(f"{where}: {expected}, found {quoted(d)}")
    missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy") if k not in d]
    if missing:
        raise InputError(f"{where}: no {', '.join(missing)}; {expected}")

    def value(key: str, rule: Range) -> float:
        v = _whole(d[key]) if rule.whole else d[key]
        if not rule.holds(v):
            raise InputError(f"{where}: {key} must be {rule.expected}, found {quoted(d[key])}")
        return v  # type: ignore[return-value]

    width, height = int(value("width", _SIZE)), int(value("height", _SIZE))
    fx, fy = float(value("fx", _FOCAL)), float(value("fy", _FOCAL))
    cx = float(value("cx", Range(0.0, width, what=f"the principal point's column, inside the image (0-{width} pixels)")))
    cy = float(value("cy", Range(0.0, height, what=f"the principal point's row, inside the image (0-{height} pixels)")))
    distortion = d.get("distortion", [])
    counts = ", ".join(map(str, DISTORTION_COUNTS[1:-1])) + f" or {DISTORTION_COUNTS[-1]}"
    if (not isinstance(distortion, list | tuple) or len(distortion) not in DISTORTION_COUNTS
            or not all(is_number(x) for x in distortion)):
        raise InputError(f"{where}: distortion must be a list of {counts} numbers (OpenCV's k1 k2 p1 p2 [k3 ...]) "
                         f"or empty, found {quoted(distortion)}")
    return Camera(width, height, fx, fy, cx, cy, tuple(float(x) for x in distortion))


def camera_file_from_dict(d: dict, where: str | Path) -> CameraFile:
    """A camera.json's content: Camera.as_dict()'s keys and an optional "depth_scale"."""
    camera = checked_camera(d, where)
    scale = d.get("depth_scale")
    return CameraFile(camera, None if scale is None else checked_depth_scale(scale, f"{where}: depth_scale"))


def checked_depth_scale(value: object, what: str) -> float:
    """A depth scale (units per metre) must be a finite number above zero."""
    try:
        scale = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        scale = float("nan")
    if isinstance(value, bool) or not np.isfinite(scale) or scale <= 0:
        raise InputError(f"{what} must be a number of depth units per metre above 0 (e.g. 1000, 5000), found {quoted(value)}")
    return scale


YAML_HEADER = "%YAML:1.0"


def _orbslam_storage(path: Path, expected: str) -> cv2.FileStorage:
    """OpenCV's reader of the file, from memory with the '%YAML:1.0' line put first where the file lacks
    it (OpenCV refuses such a file, which ORB-SLAM2's users often write); one InputError where OpenCV
    cannot parse it (its errors arrive as cv2.error or as a SystemError)."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read the camera file ({e}); {expected}") from None
    added = not text.lstrip().startswith("%YAML")
    if added:
        text = f"{YAML_HEADER}\n{text}"
    try:
        storage = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except (cv2.error, SystemError) as e:
        # OpenCV's own message ends "in function '(LINE): REASON'" (a SystemError carries it as its cause).
        found = re.search(r"'\((\d+)\): ([^']*)'", str(e.__cause__ or e))
        where = f"{path}:{int(found[1]) - added}" if found else str(path)
        raise InputError(f"{where}: not an OpenCV YAML file ({found[2] if found else 'unreadable'}); {expected}") from None
    if not storage.isOpened():
        raise InputError(f"{path}: cannot be read as OpenCV YAML; {expected}")
    return storage


def _read_orbslam_settings(path: Path) -> CameraFile:
    """ORB-SLAM2's settings file: OpenCV FileStorage YAML, read by OpenCV itself."""
    expected = "expected ORB-SLAM2's camera settings (OpenCV YAML: Camera.fx, Camera.fy, ...)"
    storage = _orbslam_storage(path, expected)

    def number(key: str, default: float | None = None) -> float:
        node = storage.getNode(key)
        if node.empty() or node.isNone():
            if default is None:
                raise InputError(f"{path}: no {key}; {expected}")
            return default
        if not (node.isReal() or node.isInt()):
            raise InputError(f"{path}: {key} must be a number; {expected}")
        return node.real() if node.isReal() else int(node.real())

    try:
        values = {k: number(f"Camera.{k}") for k in ("fx", "fy", "cx", "cy")}
        distortion = [number(f"Camera.{k}", 0.0) for k in ("k1", "k2", "p1", "p2", "k3")]
        # ORB-SLAM2's own example files give no image size; its cameras (TUM, RealSense) are 640 x 480.
        values.update(width=number("Camera.width", 640), height=number("Camera.height", 480))
        factor = storage.getNode("DepthMapFactor")
        scale = None if factor.empty() or factor.isNone() else checked_depth_scale(number("DepthMapFactor"),
                                                                                  f"{path}: DepthMapFactor")
    finally:
        storage.release()
    camera = checked_camera({**values, "distortion": distortion if any(distortion) else []}, path)
    return CameraFile(camera, scale)


def depth_scale_for(flag: float | None, camera_file: CameraFile | None) -> float:
    """Depth units per metre: the flag's, else the camera file's, else TUM's DEPTH_SCALE."""
    if flag is not None:
        return checked_depth_scale(flag, "--depth-scale")
    if camera_file is not None and camera_file.depth_scale is not None:
        return camera_file.depth_scale
    return DEPTH_SCALE
