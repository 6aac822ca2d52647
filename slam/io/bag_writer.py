"""Writing ROS1 bags laid out like the TUM RGB-D ones, from a sequence (`slamscope to-bag`, the tests'
bags), with rosbags' own writer and serializer. Reading bags is slam.io.bag, which open_sequence
(slam.io.sources) picks; this module sits above it, since it reads its input through open_sequence."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from slam.core.camera import Camera
from slam.core.trajectory import TumTrajectory
from slam.io.formats import read_tum_trajectory
from slam.io.outputs import OutputKind, atomic_output_file, register_output
from slam.io.sources import open_sequence


def ros1_typestore():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    # The 2011 TUM bags carry tf/tfMessage, which the noetic store lacks.
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf/msg/tfMessage"))
    return ts


BAG = register_output(OutputKind("bag", "a ROS bag", is_file=True))  # bags are never replaced


class _Bag:
    """A ROS1 bag being written: its connections by topic, and the TUM bags' message shapes."""

    def __init__(self, writer, typestore) -> None:
        self.w, self.ts, self.T = writer, typestore, typestore.types
        self.conns: dict[str, object] = {}

    def write(self, topic: str, msgtype: str, t: float, msg: object) -> None:
        if topic not in self.conns:
            self.conns[topic] = self.w.add_connection(topic, msgtype, typestore=self.ts)
        c = self.conns[topic]
        self.w.write(c, int(round(t * 1e9)), self.ts.serialize_ros1(msg, c.msgtype))

    def header(self, t: float, frame: str) -> object:
        sec = int(t)
        stamp = self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)))
        return self.T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)

    def image(self, t: float, arr: np.ndarray, encoding: str) -> object:
        arr = np.ascontiguousarray(arr)
        h, w = arr.shape[:2]
        data = arr.view(np.uint8).reshape(-1)
        return self.T["sensor_msgs/msg/Image"](header=self.header(t, "/openni_rgb_optical_frame"), height=h, width=w,
                                               encoding=encoding, is_bigendian=0, step=data.size // h, data=data)

    def camera_info(self, t: float, cam: Camera) -> None:
        T = self.T
        info = T["sensor_msgs/msg/CameraInfo"](
            header=self.header(t, "/openni_rgb_optical_frame"), height=cam.height, width=cam.width,
            distortion_model="plumb_bob", D=np.array(cam.distortion or (0.0,) * 5, float),
            K=np.array([cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1], float), R=np.eye(3).reshape(-1),
            P=np.array([cam.fx, 0, cam.cx, 0, 0, cam.fy, cam.cy, 0, 0, 0, 1, 0], float), binning_x=0, binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
        self.write("/camera/rgb/camera_info", "sensor_msgs/msg/CameraInfo", t, info)

    def odometry(self, odo: TumTrajectory) -> None:
        T = self.T
        zero = T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        for t, p, q in zip(odo.stamps, odo.xyz, odo.quat, strict=True):
            position = T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2])
            orientation = T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])
            pose = T["geometry_msgs/msg/PoseWithCovariance"](
                pose=T["geometry_msgs/msg/Pose"](position=position, orientation=orientation), covariance=np.zeros(36))
            twist = T["geometry_msgs/msg/TwistWithCovariance"](twist=T["geometry_msgs/msg/Twist"](linear=zero, angular=zero),
                                                              covariance=np.zeros(36))
            msg = T["nav_msgs/msg/Odometry"](header=self.header(t, "/odom"), child_frame_id="/base_link", pose=pose,
                                             twist=twist)
            self.write("/pose", "nav_msgs/msg/Odometry", t, msg)

    def ground_truth(self, gt: TumTrajectory) -> None:
        T = self.T
        for t, p, q in zip(gt.stamps, gt.xyz, gt.quat, strict=True):
            tf = T["geometry_msgs/msg/TransformStamped"](
                header=self.header(t, "/world"), child_frame_id="/kinect",
                transform=T["geometry_msgs/msg/Transform"](
                    translation=T["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
                    rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))
            self.write("/tf", "tf/msg/tfMessage", t, T["tf/msg/tfMessage"](transforms=[tf]))


def write_bag(folder: Path, out: Path, *, depth_encoding: str = "32FC1", images: bool = True, depth: bool = True,
              simulated_extras: bool = True, odometry: bool = True, ground_truth: bool = True,
              rgb_topic: str = "/camera/rgb/image_color") -> Path:
    """Write a sequence folder (simulated or TUM) as a ROS1 bag laid out like the TUM ones: rgb8
    images, depth (32FC1 metres, NaN = none, or 16UC1 millimetres) 4 ms after each image,
    camera_info, /pose from odometry.txt, /tf world -> kinect from groundtruth.txt, and for
    simulated sequences the instance ids and the world. The flags leave parts out (for tests)."""
    from rosbags.rosbag1 import Writer

    seq = open_sequence(folder)
    with Writer(out) as w:
        bag = _Bag(w, ros1_typestore())
        bag.camera_info(seq.stamps[0], seq.camera)
        if simulated_extras and seq.world is not None:
            world = bag.T["std_msgs/msg/String"](data=json.dumps(seq.world))
            bag.write("/slamscope/world", "std_msgs/msg/String", seq.stamps[0], world)
        for i in range(len(seq)):
            f, t = seq.frame(i), seq.stamps[i]
            if images:
                bag.write(rgb_topic, "sensor_msgs/msg/Image", t, bag.image(t, f.rgb(), "rgb8"))
            if depth:
                d = f.depth()
                d = np.where(d > 0, d, np.nan).astype("<f4") if depth_encoding == "32FC1" else np.rint(d * 1000.0).astype("<u2")
                bag.write("/camera/depth/image", "sensor_msgs/msg/Image", t + 0.004, bag.image(t + 0.004, d, depth_encoding))
            if simulated_extras and f.instances() is not None:
                bag.write("/slamscope/instances", "sensor_msgs/msg/Image", t, bag.image(t, f.instances(), "16UC1"))
        if odometry and (folder / "odometry.txt").exists():
            bag.odometry(read_tum_trajectory(folder / "odometry.txt"))
        if ground_truth and (folder / "groundtruth.txt").exists():
            bag.ground_truth(read_tum_trajectory(folder / "groundtruth.txt"))
    return out


def to_bag(sequence: Path, out: Path, depth_encoding: str = "32FC1") -> None:
    """`slamscope to-bag`: the sequence as a bag at `out`, never replacing anything, never half-written."""
    with atomic_output_file(out, BAG, [sequence]) as partial:
        partial.unlink()  # rosbags' writer refuses an existing file
        write_bag(sequence, partial, depth_encoding=depth_encoding)
