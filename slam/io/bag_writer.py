"""Writing ROS1 bags laid out like the TUM RGB-D ones, from a sequence (`slamscope to-bag`, the tests'
bags), with rosbags' own writer and serializer. Reading bags is slam.bagreader, which open_sequence
(slam.sources) picks; this module sits above it, since it reads its input through open_sequence."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from slam.fileio import read_tum_trajectory
from slam.sources import open_sequence


def ros1_typestore():
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    ts = get_typestore(Stores.ROS1_NOETIC)
    # The 2011 TUM bags carry tf/tfMessage, which the noetic store lacks.
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf/msg/tfMessage"))
    return ts


def write_bag(folder: Path, out: Path, *, depth_encoding: str = "32FC1", images: bool = True, depth: bool = True,
              simulated_extras: bool = True, odometry: bool = True, ground_truth: bool = True,
              rgb_topic: str = "/camera/rgb/image_color") -> Path:
    """Write a sequence folder (simulated or TUM) as a ROS1 bag laid out like the TUM ones: rgb8
    images, depth (32FC1 metres, NaN = none, or 16UC1 millimetres) 4 ms after each image,
    camera_info, /pose from odometry.txt, /tf world -> kinect from groundtruth.txt, and for
    simulated sequences the instance ids and the world. The flags leave parts out (for tests)."""
    from rosbags.rosbag1 import Writer

    ts = ros1_typestore()
    T = ts.types
    seq = open_sequence(folder)

    def header(t: float, frame: str) -> object:
        sec = int(t)
        stamp = T["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)))
        return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame)

    def image(t: float, arr: np.ndarray, encoding: str) -> object:
        arr = np.ascontiguousarray(arr)
        h, w = arr.shape[:2]
        data = arr.view(np.uint8).reshape(-1)
        return T["sensor_msgs/msg/Image"](header=header(t, "/openni_rgb_optical_frame"), height=h, width=w, encoding=encoding,
                                          is_bigendian=0, step=data.size // h, data=data)

    def ns(t: float) -> int:
        return int(round(t * 1e9))

    with Writer(out) as w:
        conns = {}

        def conn(topic: str, msgtype: str):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, msgtype, typestore=ts)
            return conns[topic]

        cam = seq.camera
        info = T["sensor_msgs/msg/CameraInfo"](
            header=header(seq.stamps[0], "/openni_rgb_optical_frame"), height=cam.height, width=cam.width,
            distortion_model="plumb_bob", D=np.array(cam.distortion or (0.0,) * 5, float),
            K=np.array([cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1], float), R=np.eye(3).reshape(-1),
            P=np.array([cam.fx, 0, cam.cx, 0, 0, cam.fy, cam.cy, 0, 0, 0, 1, 0], float), binning_x=0, binning_y=0,
            roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
        c = conn("/camera/rgb/camera_info", "sensor_msgs/msg/CameraInfo")
        w.write(c, ns(seq.stamps[0]), ts.serialize_ros1(info, c.msgtype))
        if simulated_extras and seq.world is not None:
            c = conn("/slamscope/world", "std_msgs/msg/String")
            w.write(c, ns(seq.stamps[0]), ts.serialize_ros1(T["std_msgs/msg/String"](data=json.dumps(seq.world)), c.msgtype))
        for i in range(len(seq)):
            f, t = seq.frame(i), seq.stamps[i]
            if images:
                c = conn(rgb_topic, "sensor_msgs/msg/Image")
                w.write(c, ns(t), ts.serialize_ros1(image(t, f.rgb(), "rgb8"), c.msgtype))
            if depth:
                d = f.depth()
                if depth_encoding == "32FC1":
                    d = np.where(d > 0, d, np.nan).astype("<f4")
                else:
                    d = np.rint(d * 1000.0).astype("<u2")
                c = conn("/camera/depth/image", "sensor_msgs/msg/Image")
                w.write(c, ns(t + 0.004), ts.serialize_ros1(image(t + 0.004, d, depth_encoding), c.msgtype))
            if simulated_extras and f.instances() is not None:
                c = conn("/slamscope/instances", "sensor_msgs/msg/Image")
                w.write(c, ns(t), ts.serialize_ros1(image(t, f.instances(), "16UC1"), c.msgtype))
        if odometry and (folder / "odometry.txt").exists():
            odo = read_tum_trajectory(folder / "odometry.txt")
            c = conn("/pose", "nav_msgs/msg/Odometry")
            for t, p, q in zip(odo.stamps, odo.xyz, odo.quat, strict=True):
                position = T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2])
                orientation = T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])
                pose = T["geometry_msgs/msg/PoseWithCovariance"](
                    pose=T["geometry_msgs/msg/Pose"](position=position, orientation=orientation), covariance=np.zeros(36))
                twist = T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
                                                       angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)),
                    covariance=np.zeros(36))
                msg = T["nav_msgs/msg/Odometry"](header=header(t, "/odom"), child_frame_id="/base_link", pose=pose, twist=twist)
                w.write(c, ns(t), ts.serialize_ros1(msg, c.msgtype))
        if ground_truth and (folder / "groundtruth.txt").exists():
            gt = read_tum_trajectory(folder / "groundtruth.txt")
            c = conn("/tf", "tf/msg/tfMessage")
            for t, p, q in zip(gt.stamps, gt.xyz, gt.quat, strict=True):
                tf = T["geometry_msgs/msg/TransformStamped"](
                    header=header(t, "/world"), child_frame_id="/kinect",
                    transform=T["geometry_msgs/msg/Transform"](
                        translation=T["geometry_msgs/msg/Vector3"](x=p[0], y=p[1], z=p[2]),
                        rotation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3])))
                w.write(c, ns(t), ts.serialize_ros1(T["tf/msg/tfMessage"](transforms=[tf]), c.msgtype))
    return out
