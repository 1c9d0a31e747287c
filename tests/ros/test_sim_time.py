"""Simulated time (issue 21, part 4): with ``use_sim_time`` and a real ``/clock`` publisher, the
node's clock is /clock's: the 1 Hz status and diagnostics are timed and stamped by it, the time
served under ``follow_stamp`` is ``time`` + the pose's stamp (simulated seconds), a clock going
back is seen (``clock_resets``) and the timers go on; before the first /clock message the clock
reads 0, poses are answered by their own stamps, and a pose stamped 0 is refused and counted."""

from __future__ import annotations

import json
import threading

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from rosgraph_msgs.msg import Clock
from ros_helpers import TIMEOUT
from std_msgs.msg import String
from test_node_inprocess import InProcess
from test_node_inprocess import small_dbs as small_dbs  # noqa: F401 - the fixture, shared

pytestmark = pytest.mark.slow  # rclpy in this process

DAY = 86400


class SimClock:
    """A real /clock publisher: ``rate`` messages a wall second, each ``step_s`` of simulated
    time further than the last; ``go_to`` moves it (back, too)."""

    def __init__(self, node, start_s: float, step_s: float = 0.1, rate: float = 50.0) -> None:
        self.pub = node.create_publisher(Clock, "/clock", 10)
        self.now_ns = int(start_s * 1e9)
        self.step_ns = int(step_s * 1e9)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._period = 1.0 / rate
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            with self._lock:
                msg = Clock()
                msg.clock.sec, msg.clock.nanosec = divmod(self.now_ns, 10 ** 9)
                self.now_ns += self.step_ns
            self.pub.publish(msg)

    def go_to(self, s: float) -> None:
        with self._lock:
            self.now_ns = int(s * 1e9)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=TIMEOUT)


def test_the_node_follows_a_simulated_clock(small_dbs):
    # two.db: u 0.1 m/s on 2000-01-01 and 0.3 on 2000-01-11 (linear in between)
    rig = InProcess(small_dbs["two"], method="trilinear", time_interpolation="linear",
                    follow_stamp=True, use_sim_time=True)
    clock = None
    try:
        c = rig.client
        got, _ = c.collect(TwistStamped, "/current_velocity")
        status, _ = c.collect(String, "/ocean_current/status")
        diags, _ = c.collect(DiagnosticArray, "/diagnostics")
        assert c.wait_for(lambda: rig.pub.get_subscription_count() > 0)
        st = rig.node.status()
        assert st["use_sim_time"] and st["stamp"] == 0.0  # no /clock yet: the clock reads 0
        # A pose stamped 0 under use_sim_time is refused, said and counted; nothing published.
        assert c.wait_for(lambda: (rig.pose(1000.0, 500.0, -20.0, sec=0) or
                                   rig.node.poses_unstamped > 0), step=0.1)
        assert rig.node.status()["poses_unstamped"] >= 1 and not got
        # Before /clock a stamped pose is answered by its stamp: `time` + 5 days, half-way.
        rig.pose(1000.0, 500.0, -20.0, sec=5 * DAY)
        assert c.wait_for(lambda: len(got) == 1)
        assert got[0].twist.linear.x == pytest.approx(0.2, abs=1e-7)
        assert not status  # the status timer waits for the clock (and nothing stamped 0)
        # The clock starts at 100 s, 5 times faster than the wall clock.
        clock = SimClock(c.node, 100.0)
        assert c.wait_for(lambda: len(status) >= 3, timeout=TIMEOUT)
        stamps = [json.loads(m.data)["stamp"] for m in status[:3]]
        assert all(s >= 100.0 for s in stamps)
        gaps = [b - a for a, b in zip(stamps, stamps[1:])]
        assert all(0.8 <= g <= 1.3 for g in gaps), stamps  # 1 Hz of simulated time
        assert c.wait_for(lambda: bool(diags))
        assert diags[0].header.stamp.sec >= 100
        # The clock goes back (a simulation reset): seen, and the timers go on from there.
        clock.go_to(10.0)
        assert c.wait_for(lambda: rig.node.clock_resets == 1)
        assert c.wait_for(lambda: json.loads(status[-1].data)["stamp"] < 50.0)
        assert json.loads(status[-1].data)["clock_resets"] == 1
        # The time served is `time` + the stamp, whenever the node started: 1 day -> 0.12.
        rig.pose(1000.0, 500.0, -20.0, sec=DAY)
        assert c.wait_for(lambda: len(got) == 2)
        assert got[1].twist.linear.x == pytest.approx(0.12, abs=1e-7)
        assert rig.node.currents_published == 2 and rig.node.poses_outside == 0
    finally:
        if clock is not None:
            clock.close()
        rig.close()


def test_without_sim_time_the_served_time_starts_at_the_first_stamp(small_dbs):
    """The contrast: on the wall clock, follow_stamp takes `time` + (stamp - first stamp), and a
    stamp of 0 is a stamp like any other."""
    rig = InProcess(small_dbs["two"], method="trilinear", time_interpolation="linear",
                    follow_stamp=True)
    try:
        c = rig.client
        got, _ = c.collect(TwistStamped, "/current_velocity")
        assert c.wait_for(lambda: rig.pub.get_subscription_count() > 0)
        assert c.wait_for(lambda: (rig.pose(1000.0, 500.0, -20.0, sec=0) or bool(got)),
                          step=0.1)
        rig.pose(1000.0, 500.0, -20.0, sec=5 * DAY)
        assert c.wait_for(lambda: got[-1].header.stamp.sec == 5 * DAY)
        assert {round(m.twist.linear.x, 7) for m in got[:-1]} == {0.1}  # the stamps of 0
        assert got[-1].twist.linear.x == pytest.approx(0.2, abs=1e-7)
        assert rig.node.status()["poses_unstamped"] == 0 and not rig.node.status()[
            "use_sim_time"]
        # (and the default vehicles, an empty list, is declared a STRING_ARRAY)
        p = rig.node.get_parameter("vehicles")
        assert p.type_.name == "STRING_ARRAY" and p.value == []
    finally:
        rig.close()
