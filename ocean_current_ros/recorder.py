"""``current_recorder``: record the current (and the poses) along a trajectory in a rosbag2.

``ros2 bag`` is not on PyPI, so the project brings this recorder: it subscribes to the current
and pose topics (serialized, as they come off the wire) and writes a rosbag2 with MCAP storage
and ``metadata.yaml``, readable by ``ros2 bag info`` and by ``rosbags``, in files of at most
``--max-bag-duration`` seconds each (``ocean_current_core.bag_split``): a recorder killed
mid-way leaves a readable bag of everything up to its last split. On a ROS install the
same node output can be recorded with ``ros2 bag record -s mcap /current_velocity /pose``.

Usage: current_recorder --output BAG [--current-topic T] [--pose-topic T] [--duration S]
       [--max-messages N] [--max-bag-duration S]
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import sys
from collections.abc import Callable
from typing import Any

import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.task import Future
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import String

from ocean_current_core.bag_split import SplitBagWriter
from ocean_current_core.errors import ConfigError, OceanCurrentError


class CurrentRecorder(Node):
    """Writes every message of the two topics with its receive time."""

    def __init__(self, output: str, current_topic: str, pose_topic: str,
                 duration: float = 0.0, max_messages: int = 0,
                 max_bag_duration: float = 10.0, **kwargs: Any) -> None:
        super().__init__("current_recorder", **kwargs)
        if os.path.exists(output):
            raise ConfigError(f"{output} exists already; the recorder never overwrites")
        self.counts = {current_topic: 0, pose_topic: 0}
        self.last_stamp: dict[str, float | None] = {current_topic: None, pose_topic: None}
        self.max_messages = max_messages
        # ~/status (JSON, 2 Hz): what has been recorded, for whoever waits on it.
        self._status = self.create_publisher(String, "~/status", 10)
        self.create_timer(0.5, self._publish_status)
        # Done after ``duration`` seconds (a timer) or ``max_messages`` messages.
        self.done = Future()
        if duration > 0:
            self._stop_timer = self.create_timer(duration, self._stop)
        store = get_typestore(Stores.ROS2_JAZZY)
        self._writer = SplitBagWriter(output, max_bag_duration, store)
        self._connections = {
            current_topic: self._writer.connection(
                self.resolve_topic_name(current_topic), "geometry_msgs/msg/TwistStamped"),
            pose_topic: self._writer.connection(
                self.resolve_topic_name(pose_topic), "geometry_msgs/msg/PoseStamped"),
        }
        for topic, msg_type in ((current_topic, TwistStamped), (pose_topic, PoseStamped)):
            self.create_subscription(msg_type, topic, self._writer_for(topic),
                                     QoSProfile(depth=1000), raw=True)

    def _stop(self) -> None:
        if not self.done.done():
            self.done.set_result(True)

    def _writer_for(self, topic: str) -> Callable[[bytes], None]:
        connection = self._connections[topic]

        def write(data: bytes) -> None:
            self._writer.write(connection, self.get_clock().now().nanoseconds, data)
            self.counts[topic] += 1
            # header.stamp: the first field after the 4-byte CDR encapsulation header.
            sec, nanosec = struct.unpack_from("<iI", data, 4)
            self.last_stamp[topic] = sec + 1e-9 * nanosec
            if self.max_messages and self.total >= self.max_messages:
                self._stop()
        return write

    def _publish_status(self) -> None:
        self._status.publish(String(data=json.dumps({"counts": self.counts,
                                                     "last_stamp": self.last_stamp})))

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def close(self) -> None:
        self._writer.close()


def main(args: list[str] | None = None) -> int:
    argv = rclpy.utilities.remove_ros_args(args if args is not None else sys.argv)[1:]
    p = argparse.ArgumentParser(prog="current_recorder", description=__doc__.split("\n\n")[1])
    p.add_argument("--output", "-o", required=True, help="bag directory to create")
    p.add_argument("--current-topic", default="current_velocity",
                   help="TwistStamped topic (default: current_velocity)")
    p.add_argument("--pose-topic", default="pose", help="PoseStamped topic (default: pose)")
    p.add_argument("--duration", type=float, default=0.0,
                   help="stop after S seconds (default 0: at Ctrl-C)")
    p.add_argument("--max-messages", type=int, default=0,
                   help="stop after N messages (default 0: no limit)")
    p.add_argument("--max-bag-duration", type=float, default=10.0,
                   help="close a file of the bag every S seconds, so that a killed recording "
                   "keeps all but the last S seconds (default 10; 0: one file)")
    a = p.parse_args(argv)
    rclpy.init(args=args)
    node = None
    try:
        if a.max_bag_duration < 0:
            raise ConfigError(f"--max-bag-duration must be >= 0 (got {a.max_bag_duration})")
        node = CurrentRecorder(a.output, a.current_topic, a.pose_topic, a.duration,
                               a.max_messages, a.max_bag_duration)
        rclpy.spin_until_future_complete(node, node.done)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except OceanCurrentError as exc:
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
