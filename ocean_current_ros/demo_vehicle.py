"""``current_demo_vehicle``: a scripted vehicle publishing ``PoseStamped`` offsets at 10 Hz.

A lawnmower survey at a constant depth (or, with ``--float``, the profiling float of the core
model drifting with the current). Bounded: it stops after ``--duration`` seconds.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import ExternalShutdownException


def lawnmower(t: float, speed: float = 1.5, leg: float = 40e3, spacing: float = 5e3,
              depth: float = 50.0) -> tuple[float, float, float]:
    """(east, north, depth) in metres at time t (s): legs east-west, stepping north."""
    period = leg + spacing
    n_leg = int(speed * t // period)
    along = (speed * t) % period
    if along < leg:
        east = along if n_leg % 2 == 0 else leg - along
        north = n_leg * spacing
    else:
        east = leg if n_leg % 2 == 0 else 0.0
        north = n_leg * spacing + (along - leg)
    return east, north, depth + 10.0 * math.sin(2 * math.pi * t / 3600.0)


def main(args=None) -> int:
    argv = rclpy.utilities.remove_ros_args(args if args is not None else sys.argv)[1:]
    p = argparse.ArgumentParser(prog="current_demo_vehicle")
    p.add_argument("--rate", type=float, default=10.0, help="poses per second")
    p.add_argument("--duration", type=float, default=20.0, help="seconds")
    p.add_argument("--topic", default="pose")
    p.add_argument("--frame-id", default="world")
    p.add_argument("--speedup", type=float, default=3000.0,
                   help="simulated seconds per wall-clock second")
    p.add_argument("--wait-subscribers", type=int, default=0,
                   help="wait (at most 10 s) until this many subscribers have matched")
    a = p.parse_args(argv)
    rclpy.init(args=args)
    node = rclpy.create_node("current_demo_vehicle")
    pub = node.create_publisher(PoseStamped, a.topic, 10)
    sent = 0
    try:
        deadline = time.monotonic() + 10.0
        while pub.get_subscription_count() < a.wait_subscribers and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        start = time.monotonic()
        while rclpy.ok():
            now = time.monotonic() - start
            if now >= a.duration:
                break
            east, north, depth = lawnmower(now * a.speedup)
            msg = PoseStamped()
            msg.header.stamp = node.get_clock().now().to_msg()
            msg.header.frame_id = a.frame_id
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = east, north, -depth
            msg.pose.orientation.w = 1.0
            pub.publish(msg)
            sent += 1
            rclpy.spin_once(node, timeout_sec=0.0)
            time.sleep(max(0.0, start + sent / a.rate - time.monotonic()))
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        print(f"current_demo_vehicle: sent {sent} poses", file=sys.stderr)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
