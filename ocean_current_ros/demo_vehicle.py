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
from typing import Any

import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.task import Future

from ocean_current_core.floatsim import FloatDynamics, FloatParameters, load_parameters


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

    def __init__(self, params: FloatParameters) -> None:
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


class DemoVehicle(Node):
    """Publishes a pose every 1/rate s from a timer (as ros2/examples does): first waiting (at
    most 10 s) for ``wait_subscribers`` subscribers, then for ``duration`` seconds."""

    def __init__(self, a: argparse.Namespace, **kwargs: Any) -> None:
        super().__init__("current_demo_vehicle", **kwargs)
        self.a = a
        self.pub = self.create_publisher(PoseStamped, a.topic, 10)
        self.floater = None
        if a.float:
            self.floater = _Float(load_parameters(a.float_config))
            self.create_subscription(TwistStamped, a.current_topic, self.floater.on_current, 10)
        self.sent = 0
        self.done = Future()
        self._created = time.monotonic()
        self._start: float | None = None
        self.create_timer(1.0 / a.rate, self._tick)

    def _tick(self) -> None:
        now = time.monotonic()
        if self._start is None:
            waiting = self.pub.get_subscription_count() < self.a.wait_subscribers
            if waiting and now - self._created < 10.0:
                return
            self._start = now
        t = now - self._start
        if t >= self.a.duration:
            if not self.done.done():
                self.done.set_result(self.sent)
            return
        if self.floater is None:
            east, north, depth = lawnmower(t * self.a.speedup)
        else:
            east, north, depth = self.floater.advance_to(t * self.a.speedup)
        msg = PoseStamped()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.header.frame_id = self.a.frame_id
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = east, north, -depth
        msg.pose.orientation.w = 1.0
        self.pub.publish(msg)
        self.sent += 1


def main(args: list[str] | None = None) -> int:
    argv = rclpy.utilities.remove_ros_args(args if args is not None else sys.argv)[1:]
    p = argparse.ArgumentParser(prog="current_demo_vehicle")
    p.add_argument("--rate", type=float, default=10.0, help="poses per second (default: 10)")
    p.add_argument("--duration", type=float, default=20.0, help="seconds (default: 20)")
    p.add_argument("--topic", default="pose", help="pose topic (default: pose)")
    p.add_argument("--frame-id", default="world", help="header.frame_id (default: world)")
    p.add_argument("--speedup", type=float, default=3000.0,
                   help="simulated seconds per wall-clock second (default: 3000)")
    p.add_argument("--wait-subscribers", type=int, default=0,
                   help="wait (at most 10 s) until this many subscribers have matched "
                   "(default: 0)")
    p.add_argument("--float", action="store_true", help="the profiling float instead of a "
                   "lawnmower (ENU offsets, drifting with the node's currents)")
    p.add_argument("--float-config", help="YAML overriding the float's parameters "
                   "(default: Table 6)")
    p.add_argument("--current-topic", default="current_velocity",
                   help="current topic the float drifts with (default: current_velocity)")
    a = p.parse_args(argv)
    if not a.rate > 0 or not a.duration > 0:
        print("current_demo_vehicle: error: --rate and --duration must be positive",
              file=sys.stderr)
        return 2
    rclpy.init(args=args)
    node = None
    try:
        node = DemoVehicle(a)
        rclpy.spin_until_future_complete(node, node.done)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            extra = ""
            if node.floater is not None:
                st = node.floater.dyn.state
                extra = (f"; float at cycle {st.cycle}, {st.phase.value}, depth {st.z:.1f} m, "
                         f"{st.east:.0f} m east, {st.north:.0f} m north")
            print(f"current_demo_vehicle: sent {node.sent} poses{extra}", file=sys.stderr)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
