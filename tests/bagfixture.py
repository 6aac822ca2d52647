"""Tests write their ROS1 bags with slam.rosbag.write_bag (rosbags' own writer and serializer)."""

from slam.io.bag_writer import write_bag

__all__ = ["write_bag"]
