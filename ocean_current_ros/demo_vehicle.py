"""``current_demo_vehicle``: a scripted vehicle publishing ``PoseStamped`` offsets at 10 Hz.

A lawnmower survey at a constant depth, or (``--float``) the profiling float of the core model
running against the node: its dive cycle comes from ``FloatDynamics``, and it drifts with the
currents the node publishes for its own poses (forward Euler with the last current received, in
2 s sub-steps). Bounded: it stops after ``--duration`` seconds.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.executors import ExternalShutdownException

from ocean_current_core.floatsim import FloatDynamics, load_parameters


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


class _Float:
    """The float's state, advanced in simulated time with the node's last current."""

    def __init__(self, params) -> None:
        self.dyn = FloatDynamics(params, dt=2.0)
        self.u = self.v = 0.0

    def on_current(self, msg: TwistStamped) -> None:
        self.u, self.v = msg.twist.linear.x, msg.twist.linear.y

    def advance_to(self, t: float) -> tuple[float, float, float]:
        s = self.dyn.state
        while s.t < t - 1e-9:
            step, z, w, done = self.dyn.vertical_step()
            if self.dyn.advance(step, z, w, done, self.u * step, self.v * step):
                s.cycle += 1
        return s.east, s.north, s.z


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
    p.add_argument("--float", action="store_true", help="the profiling float instead of a "
                   "lawnmower (ENU offsets, drifting with the node's currents)")
    p.add_argument("--float-config", help="YAML overriding the float's parameters")
    p.add_argument("--current-topic", default="current_velocity")
    a = p.parse_args(argv)
    rclpy.init(args=args)
    node = rclpy.create_node("current_demo_vehicle")
    pub = node.create_publisher(PoseStamped, a.topic, 10)
    floater = None
    if a.float:
        floater = _Float(load_parameters(a.float_config))
        node.create_subscription(TwistStamped, a.current_topic, floater.on_current, 10)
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
            if floater is None:
                east, north, depth = lawnmower(now * a.speedup)
            else:
                east, north, depth = floater.advance_to(now * a.speedup)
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
        extra = ""
        if floater is not None:
            st = floater.dyn.state
            extra = (f"; float at cycle {st.cycle}, {st.phase.value}, depth {st.z:.1f} m, "
                     f"{st.east:.0f} m east, {st.north:.0f} m north")
        print(f"current_demo_vehicle: sent {sent} poses{extra}", file=sys.stderr)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
