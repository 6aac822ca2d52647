"""Reading ROS bags (ROS1 .bag; ROS2 folders and .mcap through rosbags' AnyReader) laid out like the
TUM RGB-D ones (writing them: slam.rosbag). Only timestamps are indexed up front; each frame's images are read when asked for,
so a bag of several GB is never held in memory.

Topics (override any with `topics={"rgb": ...}`): rgb /camera/rgb/image_color, depth
/camera/depth/image (32FC1 metres, or 16UC1 millimetres), camera_info /camera/rgb/camera_info,
odometry /pose (nav_msgs/Odometry, the Pioneer's wheels: base in the odom frame), tf /tf (ground
truth: the transform from `world_frame` to `camera_frame`, taken as the colour camera's optical
frame as in TUM's groundtruth.txt). Simulated sequences written as bags may add instances
/slamscope/instances (16UC1 object ids) and world /slamscope/world (std_msgs/String, JSON).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from slam.core.camera import Camera
from slam.core.errors import InputError
from slam.core.sequence import Frame
from slam.io.camera_file import camera_for, checked_camera
from slam.io.formats import match_stamps
from slam.io.reading import MAX_STAMP_DIFF, planar_at

DEFAULT_TOPICS = {
    "rgb": "/camera/rgb/image_color",
    "depth": "/camera/depth/image",
    "camera_info": "/camera/rgb/camera_info",
    "odometry": "/pose",
    "tf": "/tf",
    "instances": "/slamscope/instances",
    "world": "/slamscope/world",
}
DEFAULT_FRAMES = {"world_frame": "/world", "camera_frame": "/kinect"}


def _strip(frame: str) -> str:
    return frame.lstrip("/")


def _stamp(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def image_to_array(msg, topic: str) -> np.ndarray:
    """sensor_msgs/Image to an array: rgb8/bgr8 to (H,W,3) RGB uint8; 32FC1 to metres; 16UC1 kept."""
    enc = msg.encoding.lower()
    data = np.asarray(msg.data, dtype=np.uint8)
    h, w = msg.height, msg.width
    big = bool(msg.is_bigendian)
    if enc in ("rgb8", "bgr8"):
        img = data.reshape(h, msg.step)[:, : w * 3].reshape(h, w, 3)
        return np.ascontiguousarray(img if enc == "rgb8" else img[:, :, ::-1])
    if enc == "32fc1":
        return data.view(">f4" if big else "<f4").reshape(h, msg.step // 4)[:, :w].astype(np.float32)
    if enc in ("16uc1", "mono16"):
        return data.view(">u2" if big else "<u2").reshape(h, msg.step // 2)[:, :w].astype(np.uint16)
    raise InputError(f"{topic}: unsupported image encoding {msg.encoding!r}; expected rgb8, bgr8, 32FC1 or 16UC1")


class BagSequence:
    def __init__(self, path: str | Path, camera_file: Path | None = None, topics: dict[str, str] | None = None) -> None:
        from rosbags.highlevel import AnyReader

        self.path = Path(path)
        if self.path.suffix == ".mcap" and self.path.is_file():
            if not (self.path.parent / "metadata.yaml").exists():
                raise InputError(f"{self.path}: an MCAP file is read as part of a ROS 2 bag folder with its metadata.yaml")
            self.path = self.path.parent
        self.name = self.path.stem
        self.topics = {**DEFAULT_TOPICS, **DEFAULT_FRAMES, **(topics or {})}
        unknown = set(topics or {}) - set(DEFAULT_TOPICS) - set(DEFAULT_FRAMES)
        if unknown:
            raise InputError(f"unknown topic role(s) {', '.join(sorted(unknown))}; expected "
                             f"{', '.join(list(DEFAULT_TOPICS) + list(DEFAULT_FRAMES))}")
        try:
            self.reader = AnyReader([self.path])
            self.reader.open()
        except Exception as e:  # rosbags raises its own error types for damaged bags
            raise InputError(f"{self.path}: not a readable ROS bag ({type(e).__name__}: {e})") from None
        by_topic = {c.topic: c for c in self.reader.connections}
        self._conn = {role: by_topic.get(self.topics[role]) for role in DEFAULT_TOPICS}
        if self._conn["rgb"] is None:
            found = ", ".join(sorted(by_topic)) or "none"
            raise InputError(f"{self.path}: no image topic {self.topics['rgb']}; topics found: {found} "
                             "(use --topic rgb=TOPIC)")
        if self._conn["depth"] is None:
            raise InputError(f"{self.path}: images on {self.topics['rgb']} but no depth topic {self.topics['depth']} "
                             "(use --topic depth=TOPIC)")
        rgb_t, depth_t = self._times("rgb"), self._times("depth")
        i_rgb, i_depth = match_stamps(rgb_t * 1e-9, depth_t * 1e-9, MAX_STAMP_DIFF)
        if len(i_rgb) == 0:
            raise InputError(f"{self.path}: no {self.topics['rgb']} and {self.topics['depth']} messages within "
                             f"{MAX_STAMP_DIFF} s of each other")
        self._rgb_t, self._depth_t = rgb_t[i_rgb], depth_t[i_depth]
        self.stamps = self._rgb_t * 1e-9
        self._inst_t = None
        if self._conn["instances"] is not None:
            inst_t = self._times("instances")
            i_a, i_b = match_stamps(self.stamps, inst_t * 1e-9, MAX_STAMP_DIFF)
            if len(i_a) == len(self.stamps):
                self._inst_t = inst_t[i_b]
        self.camera = self._camera(camera_file)
        self.world = None
        if self._conn["world"] is not None:
            for conn, _, raw in self.reader.messages([self._conn["world"]]):
                self.world = json.loads(self.reader.deserialize(raw, conn.msgtype).data)
                break
        self.odometry, self.odometry_source = self._odometry(), "none"
        if self.odometry is not None:
            self.odometry_source = "wheel"
        self.ground_truth = self._ground_truth()
        self.ground_truth_camera = None  # a bag's /tf is read as base poses only
        self.depth_scale = None  # its depth messages carry their own encoding (32FC1 metres or 16UC1 millimetres)
        self.warnings: list[str] = []

    concurrent_reads = False  # rosbags' reader moves through the bag in order

    def _times(self, role: str) -> np.ndarray:
        """Record times (ns) of a topic's messages, from the bag's index where it has one."""
        conn = self._conn[role]
        owner = conn.owner
        indexes = getattr(owner, "indexes", None)
        if isinstance(indexes, dict) and conn.id in indexes:
            return np.array([ix.time for ix in indexes[conn.id]], dtype=np.int64)
        return np.array([t for _, t, _ in self.reader.messages([conn])], dtype=np.int64)

    def _camera(self, camera_file: Path | None) -> Camera:
        conn = self._conn["camera_info"]
        if camera_file is not None or conn is None:
            return camera_for(self.name, camera_file)
        for c, _, raw in self.reader.messages([conn]):
            msg = self.reader.deserialize(raw, c.msgtype)
            k = np.asarray(msg.K if hasattr(msg, "K") else msg.k, dtype=float)
            d = np.asarray(msg.D if hasattr(msg, "D") else msg.d, dtype=float)
            values = {"width": int(msg.width), "height": int(msg.height), "fx": float(k[0]), "fy": float(k[4]),
                      "cx": float(k[2]), "cy": float(k[5]), "distortion": [float(x) for x in d]}
            return checked_camera(values, f"{self.path}: topic {conn.topic} (camera_info)")
        return camera_for(self.name, None)

    def _odometry(self) -> np.ndarray | None:
        conn = self._conn["odometry"]
        if conn is None:
            return None
        rows = []
        for c, _, raw in self.reader.messages([conn]):
            m = self.reader.deserialize(raw, c.msgtype)
            p, q = m.pose.pose.position, m.pose.pose.orientation
            rows.append((_stamp(m.header), p.x, p.y, p.z, q.x, q.y, q.z, q.w))
        if not rows:
            return None
        a = np.array(sorted(rows))
        planar = planar_at(a[:, 0], a[:, 1:4], a[:, 4:8], self.stamps, f"{self.path}: {self.topics['odometry']}", False)
        if np.isnan(planar).any():
            raise InputError(f"{self.path}: {self.topics['odometry']} does not cover every frame's time")
        return planar

    def _ground_truth(self) -> np.ndarray | None:
        conn = self._conn["tf"]
        if conn is None:
            return None
        parent, child = _strip(self.topics["world_frame"]), _strip(self.topics["camera_frame"])
        rows = []
        for c, _, raw in self.reader.messages([conn]):
            for tf in self.reader.deserialize(raw, c.msgtype).transforms:
                if _strip(tf.header.frame_id) == parent and _strip(tf.child_frame_id) == child:
                    t, q = tf.transform.translation, tf.transform.rotation
                    rows.append((_stamp(tf.header), t.x, t.y, t.z, q.x, q.y, q.z, q.w))
        if not rows:
            return None
        a = np.array(sorted(rows))
        return planar_at(a[:, 0], a[:, 1:4], a[:, 4:8], self.stamps, f"{self.path}: {self.topics['tf']} ground truth", True)

    def _read(self, role: str, t_ns: int) -> np.ndarray:
        conn = self._conn[role]
        for c, _, raw in self.reader.messages([conn], start=int(t_ns), stop=int(t_ns) + 1):
            image = image_to_array(self.reader.deserialize(raw, c.msgtype), self.topics[role])
            if image.shape[1::-1] != (self.camera.width, self.camera.height):
                raise InputError(f"{self.path}: the {self.topics[role]} image at t = {t_ns * 1e-9:.6f} is "
                                 f"{image.shape[1]}x{image.shape[0]}; expected {self.camera.width}x{self.camera.height} "
                                 "(the camera's)")
            return image
        raise InputError(f"{self.path}: no {self.topics[role]} message at t = {t_ns * 1e-9:.6f}")

    def _depth(self, t_ns: int) -> np.ndarray:
        img = self._read("depth", t_ns)
        if img.dtype == np.uint16:
            return img.astype(np.float32) / 1000.0  # 16UC1: millimetres
        return np.nan_to_num(img, nan=0.0, posinf=0.0, neginf=0.0)

    def __len__(self) -> int:
        return len(self.stamps)

    def frame(self, index: int) -> Frame:
        rgb_t, depth_t = self._rgb_t[index], self._depth_t[index]
        inst = None if self._inst_t is None else self._inst_t[index]
        return Frame(index, float(self.stamps[index]), str(self.path), lambda: self._read("rgb", rgb_t),
                     lambda: self._depth(depth_t), None if inst is None else (lambda: self._read("instances", inst)))

    def fingerprint(self) -> str:
        st = self.path.stat()
        blob = f"{self.path.resolve()}:{st.st_size}:{st.st_mtime_ns}:{sorted(self.topics.items())}"
        return hashlib.sha256(blob.encode()).hexdigest()[:16]
