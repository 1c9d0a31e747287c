"""``current_recorder``: record the current (and the poses) along a trajectory in a rosbag2.

``ros2 bag`` is not on PyPI, so the project brings this recorder: it subscribes to the current
and pose topics (serialized, as they come off the wire) and writes a rosbag2 with MCAP storage
and ``metadata.yaml``, readable by ``ros2 bag info`` and by ``rosbags``. On a ROS install the
same node output can be recorded with ``ros2 bag record -s mcap /current_velocity /pose``.

Usage: current_recorder --output BAG [--current-topic T] [--pose-topic T] [--duration S]
       [--max-messages N]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore


class CurrentRecorder(Node):
    """Writes every message of the two topics with its receive time."""

    def __init__(self, output: str, current_topic: str, pose_topic: str, **kwargs) -> None:
        super().__init__("current_recorder", **kwargs)
        if os.path.exists(output):
            raise FileExistsError(f"{output} exists already; the recorder never overwrites")
        self.counts = {current_topic: 0, pose_topic: 0}
        store = get_typestore(Stores.ROS2_JAZZY)
        self._writer = Writer(output, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections = {
            current_topic: self._writer.add_connection(
                self.resolve_topic_name(current_topic), "geometry_msgs/msg/TwistStamped",
                typestore=store),
            pose_topic: self._writer.add_connection(
                self.resolve_topic_name(pose_topic), "geometry_msgs/msg/PoseStamped",
                typestore=store),
        }
        for topic, msg_type in ((current_topic, TwistStamped), (pose_topic, PoseStamped)):
            self.create_subscription(msg_type, topic, self._writer_for(topic), 100, raw=True)

    def _writer_for(self, topic: str):
        connection = self._connections[topic]

        def write(data: bytes) -> None:
            self._writer.write(connection, self.get_clock().now().nanoseconds, data)
            self.counts[topic] += 1
        return write

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def close(self) -> None:
        self._writer.close()


def main(args=None) -> int:
    argv = rclpy.utilities.remove_ros_args(args if args is not None else sys.argv)[1:]
    p = argparse.ArgumentParser(prog="current_recorder", description=__doc__.split("\n\n")[1])
    p.add_argument("--output", "-o", required=True, help="bag directory to create")
    p.add_argument("--current-topic", default="current_velocity")
    p.add_argument("--pose-topic", default="pose")
    p.add_argument("--duration", type=float, default=0.0, help="stop after S seconds (0: never)")
    p.add_argument("--max-messages", type=int, default=0, help="stop after N messages")
    a = p.parse_args(argv)
    rclpy.init(args=args)
    node = None
    try:
        node = CurrentRecorder(a.output, a.current_topic, a.pose_topic)
        end = time.monotonic() + a.duration if a.duration > 0 else None
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
            if end is not None and time.monotonic() >= end:
                break
            if a.max_messages and node.total >= a.max_messages:
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except FileExistsError as exc:
        print(f"current_recorder: error: {exc}", file=sys.stderr)
        return 2
    finally:
        if node is not None:
            node.close()
            print(f"current_recorder: wrote {a.output}: {node.counts}", file=sys.stderr)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
