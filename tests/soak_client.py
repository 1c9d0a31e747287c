"""The soak's client, a process of its own (issue 24): ``PoseStamped`` at ``--rate`` Hz to the
node, the node's currents and ``~/status`` collected, a parameter change every ``--change-s``
seconds (one cycle of method, time and origin, repeated) and a point-service call every
``--point-every`` poses. It counts per second, on both sides of the wire: poses sent (here),
poses received and currents published (the node's ``~/status``), currents received (here),
and writes them with the totals as JSON to ``--out``.

``--pattern`` says how the client is built:

* ``threads`` (what the README tells a client at 1 kHz to do): the poses are published from a
  thread of their own, paced by the clock; the currents are taken by a
  :class:`ocean_current_ros.stream.TakeLoop` on a node of their own, in a third thread; the
  status and the service answers come in on a SingleThreadedExecutor spinning in another.
* ``timer``: one SingleThreadedExecutor servicing a 1 kHz timer (publishing every pose that is
  due), the currents' subscription, the status and the service answers: the pattern the
  failing soaks used.

Bounded: a fixed count of poses, every wait with a deadline.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time

import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from ocean_current_msgs.srv import QueryCurrent
from ocean_current_ros.stream import TakeLoop

CYCLE = [dict(method="spline", time="2020-01", origin_latitude=29.0, origin_longitude=117.5),
         dict(method="pchip", time="2020-02", origin_latitude=30.0, origin_longitude=118.0),
         dict(method="trilinear", time="2020-03", origin_latitude=28.5,
              origin_longitude=117.0)]
WARM_SEC = 1  # the warm-up poses' stamp (seconds); the soak's poses carry the wall clock


def stream_qos(depth: int = 10000) -> QoSProfile:
    """As the node's: reliable, the last ``depth`` kept."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE)


def parameter(name: str, value) -> Parameter:
    if isinstance(value, float):
        pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
    else:
        pv = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    return Parameter(name=name, value=pv)


class Counts:
    """Per-second counts from the start of the soak (index = whole seconds since it)."""

    def __init__(self, seconds: int) -> None:
        self.n = seconds
        self.start = 0.0
        self.sent = [0] * seconds
        self.received = [0] * seconds          # currents received here
        self.lag_ms_max = [0.0] * seconds      # pose stamp to current received, the worst
        self.node = [None] * seconds           # the node's (poses_received, published) at s

    def slot(self, now: float) -> int:
        return min(max(int(now - self.start), 0), self.n - 1)


class SoakClient:
    def __init__(self, a: argparse.Namespace) -> None:
        self.a = a
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=a.domain)
        self.node = rclpy.create_node("soak_client", context=self.ctx)
        n = self.node
        self.loop = None
        self.currents_node = None
        self.pub = n.create_publisher(PoseStamped, "/pose", stream_qos(1000))
        self.currents = 0
        self.warm_currents = 0
        self.status: dict | None = None
        self.lock = threading.Lock()
        total_s = int(a.seconds) + int(a.drain_s) + 5
        self.c = Counts(total_s)
        self.started = False
        if a.pattern == "threads":
            self.currents_node = rclpy.create_node("soak_client_currents", context=self.ctx)
            sub = self.currents_node.create_subscription(  # DDS's history kept short
                TwistStamped, "/current_velocity", self._on_current, stream_qos(1000))
            self.loop = TakeLoop(self.currents_node, sub, self._on_current)
        else:
            n.create_subscription(TwistStamped, "/current_velocity", self._on_current,
                                  stream_qos())
        n.create_subscription(String, "/ocean_current/status", self._on_status, 10)
        # A change of several parameters at once: one build of the new state, not one each.
        self.setp = n.create_client(SetParametersAtomically,
                                    "/ocean_current/set_parameters_atomically")
        self.query = n.create_client(QueryCurrent, "/query_current")
        self.calls = {"changes": 0, "changes_ok": 0, "points": 0, "points_ok": 0}
        self.failures: list[str] = []
        self.sent = 0
        self.total = int(a.rate * a.seconds)
        self.next_change = a.change_s
        self.k = 0
        self.msg = PoseStamped()
        self.msg.header.frame_id = "vehicle"
        self.msg.pose.orientation.w = 1.0
        self.msg.pose.position.z = -20.0
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(n)
        self.spin = threading.Thread(target=self._spin, daemon=True)
        self.spin.start()
        self.timer = None

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception as exc:  # noqa: BLE001 - reported, not swallowed
            self.failures.append(f"executor: {type(exc).__name__}: {exc}")

    # -- callbacks ----------------------------------------------------------------------------
    def _on_current(self, msg: TwistStamped) -> None:
        now = time.monotonic()
        if msg.header.stamp.sec == WARM_SEC:
            self.warm_currents += 1
            return
        self.currents += 1
        if self.started:
            i = self.c.slot(now)
            self.c.received[i] += 1
            lag = time.time() - (msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
            self.c.lag_ms_max[i] = max(self.c.lag_ms_max[i], 1e3 * lag)

    def _on_status(self, msg: String) -> None:
        st = json.loads(msg.data)
        self.status = st
        if self.started:
            self.c.node[self.c.slot(time.monotonic())] = (st["poses_received"],
                                                          st["currents_published"])

    # -- what is sent ---------------------------------------------------------------------------
    def publish_due(self) -> None:
        """Every pose due by now (at most 50 at once), then the calls due."""
        due = min(self.total, int((time.monotonic() - self.c.start) * self.a.rate) + 1)
        burst = 0
        while self.sent < due and burst < 50:
            self._publish_one()
            burst += 1

    def _publish_one(self) -> None:
        m = self.msg
        k = self.sent
        stamp = time.time_ns()
        m.header.stamp.sec, m.header.stamp.nanosec = stamp // 10 ** 9, stamp % 10 ** 9
        m.pose.position.x = 10.0 * (k % 500)
        m.pose.position.y = -5.0 * (k % 300)
        self.pub.publish(m)
        self.sent += 1
        self.c.sent[self.c.slot(time.monotonic())] += 1
        if self.sent % self.a.point_every == 0:
            self._call_point()
        if time.monotonic() - self.c.start >= self.next_change and self.a.change_s > 0:
            self.next_change += self.a.change_s
            self._call_change()

    def _call_point(self) -> None:
        self.calls["points"] += 1
        f = self.query.call_async(QueryCurrent.Request(latitude=29.0, longitude=117.5,
                                                       depth=10.0))

        def done(f) -> None:
            r = f.result()
            if r is not None and r.success:
                self.calls["points_ok"] += 1
            else:
                self.failures.append(f"point: {getattr(r, 'message', r)}")
        f.add_done_callback(done)

    def _call_change(self) -> None:
        self.k += 1
        values = CYCLE[self.k % len(CYCLE)]
        self.calls["changes"] += 1
        f = self.setp.call_async(SetParametersAtomically.Request(
            parameters=[parameter(a, b) for a, b in values.items()]))

        def done(f) -> None:
            r = f.result()
            if r is not None and r.result.successful:
                self.calls["changes_ok"] += 1
            else:
                self.failures.append(f"change {values}: {r.result.reason if r else r}")
        f.add_done_callback(done)

    # -- the run --------------------------------------------------------------------------------
    def wait_for(self, predicate, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            time.sleep(0.02)
        return bool(predicate())

    def warm_up(self) -> None:
        """Poses until a current comes back, then until the node's counts say all arrived."""
        if not self.setp.wait_for_service(timeout_sec=120):
            raise SystemExit("soak_client: the node did not come up in 120 s")
        if not self.wait_for(lambda: self.pub.get_subscription_count() > 0, 60):
            raise SystemExit("soak_client: the node's pose subscription never matched")
        m = PoseStamped()
        m.header.stamp.sec = WARM_SEC
        m.pose.position.z = -20.0
        m.pose.orientation.w = 1.0
        end = time.monotonic() + 60
        while not self.warm_currents and time.monotonic() < end:
            self.pub.publish(m)
            time.sleep(0.05)
        if not self.warm_currents:
            raise SystemExit("soak_client: no current came back during the warm-up")
        ok = self.wait_for(lambda: self.status is not None and self.status[
            "currents_published"] == self.warm_currents == self.status["poses_received"], 60)
        if not ok:
            raise SystemExit(f"soak_client: warm-up counts never agreed: {self.status}")
        self.warm = self.warm_currents

    def run(self) -> dict:
        self.warm_up()
        self.c.start = time.monotonic()
        self.started = True
        if self.a.pattern == "timer":
            done = threading.Event()

            def tick() -> None:
                self.publish_due()
                if self.sent >= self.total:
                    done.set()
            self.timer = self.node.create_timer(1.0 / self.a.rate, tick)
            done.wait(self.a.seconds * 3 + 60)
            self.node.destroy_timer(self.timer)
        else:
            while self.sent < self.total:
                self._publish_one()
                ahead = self.c.start + self.sent / self.a.rate - time.monotonic()
                if ahead > 0:
                    time.sleep(ahead)
                if time.monotonic() - self.c.start > self.a.seconds * 3 + 60:
                    break
        sent_s = time.monotonic() - self.c.start
        # Drain: until the node has counted every pose and every current it published is here,
        # or nothing moves for drain_s.
        want = self.warm + self.sent

        def settled() -> bool:
            st = self.status
            return st is not None and st["poses_received"] >= want and \
                self.currents >= st["currents_published"] - self.warm
        last, moved = None, time.monotonic()
        end = moved + 4 * self.a.drain_s
        while not settled() and time.monotonic() - moved < self.a.drain_s and \
                time.monotonic() < end:
            now = (self.currents, self.status and self.status["poses_received"])
            if now != last:
                last, moved = now, time.monotonic()
            time.sleep(0.1)
        self.wait_for(lambda: self.calls["points_ok"] + self.calls["changes_ok"] + len(
            self.failures) >= self.calls["points"] + self.calls["changes"], self.a.drain_s)
        time.sleep(1.2)  # one more status, with the last counts
        st = self.status or {}
        return {"pattern": self.a.pattern, "rate_hz": self.a.rate, "seconds": self.a.seconds,
                "sent_in_s": round(sent_s, 2), "warm": self.warm, "sent": self.sent,
                "node_received": st.get("poses_received", 0) - self.warm,
                "node_published": st.get("currents_published", 0) - self.warm,
                "node_outside": st.get("poses_outside", 0), "node_errors": st.get("errors", 0),
                "node_dropped": st.get("poses_dropped", 0),
                "client_dropped": self.loop.dropped if self.loop else 0,
                "received": self.currents, **self.calls, "failures": self.failures[:10],
                "per_second": {"sent": self.c.sent, "received": self.c.received,
                               "lag_ms_max": [round(x, 1) for x in self.c.lag_ms_max],
                               "node": self.c.node}}

    def close(self) -> None:
        if self.loop is not None:
            self.loop.close()
            self.currents_node.destroy_node()
        self.executor.shutdown(timeout_sec=5)
        self.spin.join(timeout=10)
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--domain", type=int, required=True)
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--seconds", type=float, default=190.0)
    p.add_argument("--change-s", type=float, default=10.0)
    p.add_argument("--point-every", type=int, default=500)
    p.add_argument("--drain-s", type=float, default=30.0)
    p.add_argument("--pattern", choices=("threads", "timer"), default="threads")
    p.add_argument("--out", required=True)
    a = p.parse_args(argv)
    if a.pattern == "threads":  # as the README tells a 1 kHz client (see current_node.main)
        os.environ.setdefault("RMW_FASTRTPS_PUBLICATION_MODE", "ASYNCHRONOUS")
    client = SoakClient(a)
    try:
        result = client.run()
    finally:
        client.close()
    with open(a.out, "w") as fh:
        json.dump(result, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
