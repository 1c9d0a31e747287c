"""The ROS 2 node, in its own process, against a client in this one: topics, services,
parameters, NED, remapping, and the recorder's bag read back with rosbags."""

from __future__ import annotations

import json
import math
import os
import threading

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import PoseStamped, TwistStamped
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
from ros_helpers import STARTUP, Client, Process, new_domain, parameter, script
from std_msgs.msg import String

from ocean_current_core import CurrentDatabase
from ocean_current_core.field import current_field
from ocean_current_msgs.srv import QueryCurrent, QueryCurrentBatch

pytestmark = pytest.mark.slow  # every test here starts processes

ORIGIN = (29.0, 117.5)


def params_file(tmp_path, db_path, **overrides) -> str:
    params = {"database": db_path, "time": "2020-01", "method": "spline",
              "origin_latitude": ORIGIN[0], "origin_longitude": ORIGIN[1],
              "frame_convention": "enu", "frame_id": "world"}
    params.update(overrides)
    path = tmp_path / "params.yaml"
    path.write_text(yaml.safe_dump({"ocean_current": {"ros__parameters": params}}))
    return str(path)


class Rig:
    """A node process and a client, in a domain of their own."""

    def __init__(self, tmp_path, db_path, remap=(), sigint_ignored=False, **overrides) -> None:
        self.domain = new_domain()
        # A warm-up pose 10 m down, in the rig's convention (NED: z is down).
        self.warm_z = 10.0 if overrides.get("frame_convention") == "ned" else -10.0
        args = [script("current_node"), "--ros-args", "--params-file",
                params_file(tmp_path, db_path, **overrides)]
        for r in remap:
            args += ["-r", r]
        self.node = Process(args, self.domain, sigint_ignored=sigint_ignored)
        self.client = Client(self.domain)
        n = self.client.node
        self.query = n.create_client(QueryCurrent, "/query_current")
        self.batch = n.create_client(QueryCurrentBatch, "/query_current_batch")
        self.set_params = n.create_client(SetParameters, "/ocean_current/set_parameters")
        self.get_params = n.create_client(GetParameters, "/ocean_current/get_parameters")
        self.set_atomic = n.create_client(SetParametersAtomically,
                                          "/ocean_current/set_parameters_atomically")
        self.pose_pub = n.create_publisher(PoseStamped, "/pose", 100)
        self.status, _ = self.client.collect(String, "/ocean_current/status")
        assert self.query.wait_for_service(timeout_sec=STARTUP), "the node did not come up"

    def set(self, atomically=False, **values):
        req = (SetParametersAtomically if atomically else SetParameters).Request()
        req.parameters = [parameter(name, value) for name, value in values.items()]
        if atomically:
            return [self.client.call(self.set_atomic, req).result]
        return self.client.call(self.set_params, req).results

    def get(self, *names):
        res = self.client.call(self.get_params, GetParameters.Request(names=list(names)))
        return [v.string_value if v.type == ParameterType.PARAMETER_STRING else v.double_value
                for v in res.values]

    def publish_pose(self, east, north, z, sec, nanosec=0):
        msg = PoseStamped()
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        msg.header.frame_id = "vehicle"
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = east, north, z
        msg.pose.orientation.w = 1.0
        self.pose_pub.publish(msg)

    def wait_publisher_matched(self):
        assert self.client.wait_for(lambda: self.pose_pub.get_subscription_count() > 0), \
            "the node never subscribed to /pose"

    def ready(self, got) -> int:
        """Warm up until a current comes back on ``got`` (the graph shows a subscription
        before the publisher has matched it), then, once the node's own count says every
        warm-up answer has arrived, empty ``got``. Returns the poses sent."""
        self.wait_publisher_matched()
        arrived = threading.Event()
        sent = 0
        for _ in range(200):
            self.publish_pose(0.0, 0.0, self.warm_z, sec=0)
            sent += 1
            if self.client.wait_for(lambda: bool(got), timeout=0.1):
                arrived.set()
                break
        assert arrived.is_set(), "no current came back during the warm-up"

        seen: dict[int, int] = {}  # status count -> currents here when it was looked at

        def quiet() -> bool:
            # Poses sent before discovery matched are lost, so "received == sent" need not
            # ever hold, and so are currents the node published before this subscription
            # matched (under load, CI saw it): wait until two statuses in a row show the same
            # counts (nothing more is arriving) and every current the node published has
            # arrived here, or none more arrived between the two (the rest were lost early).
            k = len(self.status)
            seen.setdefault(k, len(got))
            if k < 2:
                return False
            a, b = (json.loads(m.data) for m in self.status[-2:])
            if a["poses_received"] != b["poses_received"] or \
                    a["currents_published"] != b["currents_published"]:
                return False
            return b["currents_published"] == len(got) or seen.get(k - 1) == len(got)
        n = len(self.status)
        assert self.client.wait_for(lambda: len(self.status) >= n + 2 and quiet()), \
            "the warm-up's answers did not all arrive"
        got.clear()
        return sent

    def close(self):
        self.client.close()
        code = self.node.close()
        assert code == 0, self.node.output


@pytest.fixture
def rig(tmp_path, default_db_path):
    r = Rig(tmp_path, default_db_path)
    yield r
    r.close()


@pytest.fixture(scope="module")
def core_field(default_db_path):
    db = CurrentDatabase(default_db_path)
    yield db
    db.close()


def test_pose_in_twist_out_equals_the_core(rig, core_field):
    got, _ = rig.client.collect(TwistStamped, "/current_velocity")
    rig.ready(got)
    poses = [(0.0, 0.0, -5.0), (2000.0, -1000.0, -50.0), (15000.0, 4000.0, -300.0)]
    for k, (e, n, z) in enumerate(poses):
        rig.publish_pose(e, n, z, sec=100 + k, nanosec=5)
    assert rig.client.wait_for(lambda: len(got) == len(poses)), f"got {len(got)}"
    field = current_field(core_field, "2020-01")
    for k, (msg, (e, n, z)) in enumerate(zip(got, poses)):
        assert msg.header.stamp.sec == 100 + k and msg.header.stamp.nanosec == 5
        assert msg.header.frame_id == "world"
        u, v = field.velocity_at_offset(*ORIGIN, e, n, -z, "spline")
        assert abs(msg.twist.linear.x - u) < 1e-9 and abs(msg.twist.linear.y - v) < 1e-9
        assert msg.twist.linear.z == 0.0
        assert (msg.twist.angular.x, msg.twist.angular.y, msg.twist.angular.z) == (0, 0, 0)


def test_services(rig, core_field):
    field = current_field(core_field, "2020-01")
    r = rig.client.call(rig.query, QueryCurrent.Request(latitude=29.3, longitude=118.1,
                                                        depth=75.0))
    u, v = field.velocity(29.3, 118.1, 75.0, "spline")
    assert r.success and abs(r.velocity.x - u) < 1e-9 and abs(r.velocity.y - v) < 1e-9
    assert r.velocity.z == 0.0
    r = rig.client.call(rig.query, QueryCurrent.Request(latitude=29.3, longitude=118.1,
                                                        depth=75.0, method="nearest",
                                                        time="2020-02"))
    u, v = current_field(core_field, "2020-02").velocity(29.3, 118.1, 75.0, "nearest")
    assert r.success and abs(r.velocity.x - u) < 1e-9
    for req, pattern in (
            (QueryCurrent.Request(latitude=29.3, longitude=118.1, depth=5.0, method="magic"),
             "unknown interpolation method 'magic'"),
            (QueryCurrent.Request(latitude=29.3, longitude=118.1, depth=5.0, time="1999-01"),
             "no snapshot at '1999-01'"),
            (QueryCurrent.Request(latitude=float("nan"), longitude=118.1, depth=5.0),
             "latitude is nan"),
            (QueryCurrent.Request(latitude=60.0, longitude=118.1, depth=5.0),
             "latitude 60.0 is outside the data"),
            (QueryCurrent.Request(latitude=29.3, longitude=118.1, depth=9000.0),
             "below the deepest level")):
        r = rig.client.call(rig.query, req)
        assert not r.success and pattern in r.message, r.message
    lat = np.array([29.3, 30.0, 60.0, 25.0, float("nan")])
    lon = np.array([118.1, 125.0, 118.0, 135.0, 120.0])
    depth = np.array([75.0, 10.0, 10.0, 1000.0, 5.0])
    r = rig.client.call(rig.batch, QueryCurrentBatch.Request(
        latitude=lat.tolist(), longitude=lon.tolist(), depth=depth.tolist(), method="pchip"))
    eu, ev = field.velocity(lat, lon, depth, "pchip")
    assert r.success and list(r.valid) == np.isfinite(eu).tolist()
    assert np.allclose(np.array(r.east), eu, atol=1e-9, equal_nan=True)
    assert np.allclose(np.array(r.north), ev, atol=1e-9, equal_nan=True)
    assert "2 of 5 points not valid" in r.message
    r = rig.client.call(rig.batch, QueryCurrentBatch.Request(
        latitude=[1.0, 2.0], longitude=[1.0], depth=[1.0, 2.0]))
    assert not r.success and "equal lengths (got 2, 1, 2)" in r.message
    r = rig.client.call(rig.batch, QueryCurrentBatch.Request(
        latitude=[29.0], longitude=[118.0], depth=[1.0], method="bad"))
    assert not r.success and "unknown interpolation method" in r.message


def test_parameters_change_at_run_time_and_bad_ones_are_rejected(rig, core_field, tmp_path):
    got, _ = rig.client.collect(TwistStamped, "/current_velocity")
    rig.ready(got)
    [res] = rig.set(method="magic")
    assert not res.successful and "method 'magic' is not one of" in res.reason
    assert rig.get("method") == ["spline"]
    [res] = rig.set(time="1990-01")
    assert not res.successful and "no snapshot at '1990-01'" in res.reason
    [res] = rig.set(database=str(tmp_path / "missing.db"))
    assert not res.successful and "no such database" in res.reason
    assert rig.get("time", "method") == ["2020-01", "spline"]
    res = rig.set(method="trilinear", time="2020-03", origin_latitude=29.5)
    assert all(r.successful for r in res)
    rig.publish_pose(1000.0, 1000.0, -20.0, sec=7)
    assert rig.client.wait_for(lambda: len(got) == 1)
    u, v = current_field(core_field, "2020-03").velocity_at_offset(
        29.5, ORIGIN[1], 1000.0, 1000.0, 20.0, "trilinear")
    assert abs(got[0].twist.linear.x - u) < 1e-9 and abs(got[0].twist.linear.y - v) < 1e-9
    # Time interpolation: an instant between two months.
    res = rig.set(time_interpolation="linear", time="2020-02-01T00:00:00Z")
    assert all(r.successful for r in res)
    r = rig.client.call(rig.query, QueryCurrent.Request(latitude=29.3, longitude=118.1,
                                                        depth=75.0))
    f = current_field(core_field, "2020-02-01T00:00:00Z", time_interpolation="linear")
    assert abs(r.velocity.x - f.velocity(29.3, 118.1, 75.0, "trilinear")[0]) < 1e-9
    # A database of its own, at run time.
    from nc_factory import write_grid
    # Two snapshots (a database of one would be a steady field, held at any time).
    nc = write_grid(tmp_path / "small.nc", lon=[117.0, 118.0, 119.0], lat=[28.0, 29.0, 30.0],
                    depth=[0.0, 100.0], times=(0.0, 1.0), u=np.full((2, 2, 3, 3), 0.5),
                    v=np.full((2, 2, 3, 3), -0.25))
    small = tmp_path / "small.db"
    with CurrentDatabase(small, create=True) as db:
        db.ingest([str(nc)])
    # One by one, the database comes first and fails against the linear time: rejected, and
    # the old values stay. Together (atomically) the three changes go in as one.
    res = rig.set(database=str(small), time="", time_interpolation="none")
    assert not res[0].successful and "outside the snapshots" in res[0].reason
    res = rig.set(atomically=True, database=str(small), time="", time_interpolation="linear")
    assert res[0].successful, res[0].reason
    r = rig.client.call(rig.query, QueryCurrent.Request(latitude=29.3, longitude=118.1,
                                                        depth=50.0))
    assert r.success and r.velocity.x == pytest.approx(0.5) and r.velocity.y == \
        pytest.approx(-0.25)


def test_a_pose_outside_the_data_publishes_nothing_and_is_counted(rig):
    got, _ = rig.client.collect(TwistStamped, "/current_velocity")
    status, _ = rig.client.collect(String, "/ocean_current/status")
    warm = rig.ready(got)
    rig.publish_pose(0.0, 5.0e6, -10.0, sec=1)       # 5000 km north: outside the grid
    rig.publish_pose(0.0, 0.0, -9000.0, sec=2)       # below every column
    rig.publish_pose(0.0, 0.0, -10.0, sec=3)         # fine
    assert rig.client.wait_for(lambda: len(got) >= 1)
    expected = {"poses_received": warm + 3, "currents_published": warm + 1, "poses_outside": 2}

    def seen():
        return any(all(json.loads(s.data)[k] == v for k, v in expected.items()) for s in status)
    assert rig.client.wait_for(seen, timeout=5), [s.data for s in status[-3:]]
    assert [m.header.stamp.sec for m in got] == [3]
    assert "outside the data" in json.loads(status[-1].data)["last_outside_reason"] or \
        "below the deepest level" in json.loads(status[-1].data)["last_outside_reason"]


def test_ned_convention(tmp_path, default_db_path, core_field):
    rig = Rig(tmp_path, default_db_path, frame_convention="ned", frame_id="world_ned")
    try:
        got, _ = rig.client.collect(TwistStamped, "/current_velocity")
        rig.ready(got)
        rig.publish_pose(3000.0, -2000.0, 40.0, sec=11)  # NED: 3 km north, 2 km west, 40 m down
        assert rig.client.wait_for(lambda: len(got) == 1)
        u, v = current_field(core_field, "2020-01").velocity_at_offset(*ORIGIN, -2000.0, 3000.0,
                                                                       40.0)
        msg = got[0]
        assert msg.header.frame_id == "world_ned"
        assert abs(msg.twist.linear.x - v) < 1e-9 and abs(msg.twist.linear.y - u) < 1e-9
        assert msg.twist.linear.z == 0.0
    finally:
        rig.close()


def test_ctrl_c_stops_a_node_that_inherited_sigint_ignored(tmp_path, default_db_path):
    # A script's background job (`current_node ... &`, the soak campaign) starts with SIGINT
    # ignored; the node stops on it all the same, as rclpy nodes do (issue 24's campaign).
    rig = Rig(tmp_path, default_db_path, sigint_ignored=True)
    got, _ = rig.client.collect(TwistStamped, "/current_velocity")
    rig.ready(got)  # serving (its services show before the node has finished starting)
    rig.close()  # SIGINT, then 15 s for a clean exit 0, else killed (-9) and failed
    assert "current_node: stopping" in rig.node.output, rig.node.output[-2000:]


def test_remapping_to_the_uuv_simulator_topic(tmp_path, default_db_path):
    rig = Rig(tmp_path, default_db_path,
              remap=["current_velocity:=/hydrodynamics/current_velocity"])
    try:
        got, _ = rig.client.collect(TwistStamped, "/hydrodynamics/current_velocity")
        rig.ready(got)
        assert rig.client.node.count_publishers("/current_velocity") == 0
        rig.publish_pose(0.0, 0.0, -10.0, sec=5)
        assert rig.client.wait_for(lambda: len(got) == 1)
        assert math.hypot(got[0].twist.linear.x, got[0].twist.linear.y) > 0.1
    finally:
        rig.close()


def test_recorder_bag_matches_what_was_published(tmp_path, default_db_path):
    from ocean_current_core.apps.bag import read_bag, summarise
    rig = Rig(tmp_path, default_db_path)
    bag = tmp_path / "bag"
    recorder = Process([script("current_recorder"), "--output", str(bag), "--duration", "60"],
                       rig.domain)
    try:
        got, _ = rig.client.collect(TwistStamped, "/current_velocity")
        assert rig.client.wait_for(lambda: rig.pose_pub.get_subscription_count() >= 2), \
            f"node and recorder did not both subscribe: {rig.pose_pub.get_subscription_count()}"
        n = rig.client.node
        assert rig.client.wait_for(lambda: n.count_subscribers("/current_velocity") >= 2), \
            f"current subscribers: {n.count_subscribers('/current_velocity')}"
        rec, _ = rig.client.collect(String, "/current_recorder/status")

        def recorded() -> dict:
            """The recorder's last recorded stamp per topic."""
            return json.loads(rec[-1].data)["last_stamp"] if rec else {}
        # Warm up until the recorder has recorded a current (the graph shows its
        # subscription before the node's publisher has matched it).
        for k in range(150):  # stamps 1..150: below the measured ones (200..219)
            rig.publish_pose(0.0, 0.0, -30.0, sec=1 + k)
            if rig.client.wait_for(lambda: (recorded().get("current_velocity") or 0) >= 1,
                                   timeout=0.1):
                break
        assert recorded().get("current_velocity"), "the recorder never recorded a current"
        warm_stamp = recorded()["current_velocity"]
        assert rig.client.wait_for(lambda: any(m.header.stamp.sec >= warm_stamp for m in got))
        warm = len(got)
        for k in range(20):
            rig.publish_pose(500.0 * k, 100.0 * k, -30.0, sec=200 + k)
            rig.client.wait_for(lambda k=k: len(got) == warm + k + 1, timeout=2.0)  # paced
        assert rig.client.wait_for(lambda: len(got) == warm + 20), f"{len(got)} currents"
        # Until the recorder says it has the last current and the last pose.
        assert rig.client.wait_for(lambda: recorded().get("current_velocity") == 219.0
                                   and recorded().get("pose") == 219.0), rec[-1:]
    finally:
        assert recorder.close() == 0, recorder.output
        rig.close()
    data = read_bag(str(bag))
    assert os.path.exists(bag / "metadata.yaml")
    assert any(f.endswith(".mcap") for f in os.listdir(bag))
    recorded = [(c[0], c[2], c[3]) for c in data["currents"] if c[0] >= 200]
    published = [(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.twist.linear.x,
                  m.twist.linear.y) for m in got if m.header.stamp.sec >= 200]
    assert len(published) == 20 and recorded == published
    assert [p[0] for p in data["poses"] if p[0] >= 200] == [200.0 + k for k in range(20)]
    s = summarise(str(bag))
    assert s["currents"] >= 20 and s["poses"] >= 20 and s["max_speed_m_s"] > 0


def test_the_float_runs_against_the_node(tmp_path, default_db_path):
    rig = Rig(tmp_path, default_db_path, origin_longitude=119.5)  # offshore: deeper than 100 m
    vehicle = None
    try:
        currents, _ = rig.client.collect(TwistStamped, "/current_velocity")
        rig.ready(currents)
        poses, _ = rig.client.collect(PoseStamped, "/pose")
        vehicle = Process([script("current_demo_vehicle"), "--float", "--duration", "6",
                           "--rate", "20", "--speedup", "1200", "--wait-subscribers", "2"],
                          rig.domain)
        assert rig.client.wait_for(lambda: vehicle.proc.poll() is not None, timeout=40)
        assert rig.client.wait_for(lambda: len(currents) >= len(poses) - 2, timeout=5), \
            (len(currents), len(poses), vehicle.close(), vehicle.output)
    finally:
        if vehicle is not None:
            assert vehicle.close() == 0, vehicle.output
        rig.close()
    depth = [-p.pose.position.z for p in poses]
    assert len(poses) > 50 and max(depth) <= 100.0 and min(depth) >= 0.0
    assert max(depth) > 30.0               # it dived
    north = poses[-1].pose.position.y
    assert north > 100.0                   # carried north by the jet the node reports
    assert all(c.twist.linear.y > 0 for c in currents)
    assert "float at cycle" in vehicle.output


def test_follow_stamp_moves_through_the_months(rig, core_field):
    from ocean_current_core.field import TimeVaryingCurrent
    from ocean_current_core.geodesy import offset_to_geographic
    from ocean_current_core.times import epoch_seconds
    got, _ = rig.client.collect(TwistStamped, "/current_velocity")
    rig.ready(got)
    [res] = rig.set(follow_stamp=True)
    assert not res.successful and "needs time_interpolation 'linear'" in res.reason
    [res] = rig.set(atomically=True, time="2020-01-15T00:00:00Z", time_interpolation="linear",
                    follow_stamp=True)
    assert res.successful, res.reason
    half_month = 15 * 86400
    for k, stamp in enumerate((1000, 1000 + half_month, 1000 + 2 * half_month + 3 * 86400)):
        rig.publish_pose(3000.0, 1000.0, -40.0, sec=stamp)
        assert rig.client.wait_for(lambda n=k + 1: len(got) == n)
    varying = TimeVaryingCurrent(core_field, "linear")
    lat, lon = offset_to_geographic(*ORIGIN, 3000.0, 1000.0)
    start = epoch_seconds("2020-01-15T00:00:00Z")
    for msg, dt in zip(got, (0, half_month, 2 * half_month + 3 * 86400)):
        u, v = varying.velocity(lat, lon, 40.0, start + dt, "spline")
        assert abs(msg.twist.linear.x - u) < 1e-9 and abs(msg.twist.linear.y - v) < 1e-9
    jan = current_field(core_field, "2020-01").velocity(lat, lon, 40.0)
    assert abs(got[0].twist.linear.y - jan[1]) < 1e-9 and abs(got[1].twist.linear.y - jan[1]) > 0
