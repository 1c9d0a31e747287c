"""Several vehicles in one node (issue 21, parts 1 and 2): each vehicle's poses on ``N/pose``
answered on ``N/current_velocity`` (and the ENU Vector3 on ``N/<vector3_topic>``) from one
field; vehicles added and removed at run time while another streams, none of its poses lost;
bad names refused with the reason at start-up (exit 2, one line) and at run time (state kept).
In this process (a private context) and in processes of their own; every wait bounded."""

from __future__ import annotations

import re
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest
import yaml
from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters, GetParameters
from rclpy.parameter import Parameter as RclpyParameter
from ros_helpers import STARTUP, TIMEOUT, Client, Process, new_domain, ros_env, script
from test_node_inprocess import InProcess
from test_node_inprocess import small_dbs as small_dbs  # noqa: F401 - the fixture, shared
from test_ros_node import params_file

from ocean_current_core.errors import ConfigError
from ocean_current_msgs.srv import QueryCurrent
from ocean_current_ros.fleet import check_names, vehicle_topics

pytestmark = pytest.mark.slow  # every test here starts rclpy (in-process or a node process)


def pose(east: float, north: float, z: float, sec: int, nanosec: int = 0) -> PoseStamped:
    msg = PoseStamped()
    msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = east, north, z
    msg.pose.orientation.w = 1.0
    return msg


def warm(rig: InProcess, pub, got: list, z: float = -20.0) -> None:
    """Publish until a first current comes back (the subscription may not be matched yet)."""
    assert rig.client.wait_for(lambda: pub.get_subscription_count() > 0)
    end = time.monotonic() + TIMEOUT
    while not got and time.monotonic() < end:
        pub.publish(pose(0.0, 0.0, z, sec=1))
        rig.client.wait_for(lambda: bool(got), timeout=0.1)
    assert got, f"no current came back on {pub.topic_name}"


def test_each_vehicle_is_answered_on_its_own_topics_from_one_field(small_dbs):
    rig = InProcess(small_dbs["one"], method="trilinear", vehicles=["auv1", "fleet/auv2"],
                    vector3_topic="current_vector")
    try:
        n = rig.client.node
        pubs = {v: n.create_publisher(PoseStamped, f"/{v}/pose", 100) for v in
                ("auv1", "fleet/auv2")}
        twists = {v: rig.client.collect(TwistStamped, f"/{v}/current_velocity")[0]
                  for v in pubs}
        vectors = {v: rig.client.collect(Vector3, f"/{v}/current_vector")[0] for v in pubs}
        for v, pub in pubs.items():
            warm(rig, pub, twists[v])
        # The single pair is not served when vehicles are named.
        assert n.count_subscribers("/pose") == 0
        assert rig.client.wait_for(lambda: all(len(vectors[v]) == len(twists[v]) for v in pubs))
        for v in pubs:
            assert (twists[v][-1].twist.linear.x, twists[v][-1].twist.linear.y) == \
                pytest.approx((0.5, -0.25))
            assert (vectors[v][-1].x, vectors[v][-1].y, vectors[v][-1].z) == \
                pytest.approx((0.5, -0.25, 0.0))
        # NED: the TwistStamped swaps its axes, the Vector3 stays ENU (east, north, up).
        assert rig.set(frame_convention="ned")[0].successful
        before = {v: len(twists[v]) for v in pubs}
        pubs["auv1"].publish(pose(0.0, 0.0, 20.0, sec=2))  # NED: 20 m down
        assert rig.client.wait_for(lambda: len(twists["auv1"]) == before["auv1"] + 1 and
                                   len(vectors["auv1"]) == before["auv1"] + 1)
        t, vec = twists["auv1"][-1], vectors["auv1"][-1]
        assert (t.twist.linear.x, t.twist.linear.y) == pytest.approx((-0.25, 0.5))
        assert (vec.x, vec.y) == pytest.approx((0.5, -0.25))
        st = rig.node.status()
        assert set(st["vehicles"]) == {"auv1", "fleet/auv2"}
        for v in pubs:
            c = st["vehicles"][v]
            assert c["poses_received"] == c["currents_published"] == len(twists[v])
        assert st["poses_received"] == sum(len(twists[v]) for v in pubs)
    finally:
        rig.close()


def test_vehicles_added_and_removed_while_another_streams_lose_none_of_its_poses(small_dbs):
    rig = InProcess(small_dbs["one"], method="trilinear", vehicles=["steady", "leaving"])
    try:
        n = rig.client.node
        steady = n.create_publisher(PoseStamped, "/steady/pose", 1000)
        leaving = n.create_publisher(PoseStamped, "/leaving/pose", 100)
        got, _ = rig.client.collect(TwistStamped, "/steady/current_velocity", depth=10000)
        warm(rig, steady, got)
        warmed = len(got)
        sent = [0]
        stop = threading.Event()

        def stream() -> None:  # 200 Hz on the steady vehicle, paced by the clock
            start = time.monotonic()
            while not stop.is_set() and sent[0] < 3000:
                steady.publish(pose(10.0 * (sent[0] % 100), 0.0, -20.0, sec=10 + sent[0]))
                sent[0] += 1
                ahead = start + sent[0] / 200.0 - time.monotonic()
                if ahead > 0:
                    time.sleep(ahead)
        th = threading.Thread(target=stream)
        th.start()
        try:
            assert rig.client.wait_for(lambda: sent[0] > 100)
            res = rig.set(vehicles=["steady", "leaving", "joining"])  # one added
            assert res[0].successful, res[0].reason
            joining = n.create_publisher(PoseStamped, "/joining/pose", 100)
            joined, _ = rig.client.collect(TwistStamped, "/joining/current_velocity")
            warm(rig, joining, joined)
            assert rig.set(vehicles=["steady", "joining"])[0].successful  # one removed
            assert rig.client.wait_for(lambda: leaving.get_subscription_count() == 0)
            assert "leaving" not in rig.node.vehicles
            mark = sent[0]
            assert rig.client.wait_for(lambda: sent[0] > mark + 100)  # streaming after both
        finally:
            stop.set()
            th.join(timeout=TIMEOUT)
        assert rig.client.wait_for(lambda: len(got) == warmed + sent[0], timeout=60), \
            (len(got), warmed + sent[0], rig.node.status())
        stamps = [m.header.stamp.sec for m in got[warmed:]]
        assert stamps == list(range(10, 10 + sent[0]))  # every pose, once, in order
        st = rig.node.status()
        assert st["vehicles"]["steady"]["currents_published"] == warmed + sent[0]
        assert set(st["vehicles"]) == {"steady", "joining"} and st["poses_dropped"] == 0
    finally:
        rig.close()


def test_bad_vehicle_names_are_refused_at_run_time_and_the_fleet_kept(small_dbs):
    rig = InProcess(small_dbs["one"], vehicles=["a"], vector3_topic="flow")
    try:
        for value, says in ((["a", "1b"], r"vehicle '1b': '1b/pose' is not a valid ROS topic "
                                          r"name \(.*must not start with a number\)"),
                            (["a", "a"], r"vehicles: 'a' is given twice; each vehicle once"),
                            (["a b"], r"vehicle 'a b': 'a b/pose' is not a valid ROS topic name "
                                       r"\(topic name must not contain characters other .*\)"),
                            (["a//b"], r"vehicle 'a//b': 'a//b/pose' is not a valid ROS topic "
                                       r"name \(topic name must not contain repeated '/'\)"),
                            (["~/x"], r"vehicles: '~/x' is not a vehicle name \(no '~' or "
                                      r"'\{\}': a name is a namespace such as auv1 or "
                                      r"fleet/auv1\)"),
                            (["a", ""], r"vehicles \['a', ''\]: an empty name; give each vehicle's "
                                       r"name, e.g. auv1"),
                            (["a", "/a"], r"/a/pose would be both the pose topic of vehicle "
                                          r"'a' and the pose topic of vehicle '/a'; each "
                                          r"vehicle once, on topics of its own")):
            res = rig.set(vehicles=value)
            assert not res[0].successful and re.fullmatch(says, res[0].reason), \
                (value, res[0].reason)
        assert rig.node.get_parameter("vehicles").value == ["a"]
        assert list(rig.node.vehicles) == ["a"]
        r = rig.client.call(rig.query, QueryCurrent.Request(latitude=29.0, longitude=117.5,
                                                            depth=20.0))
        assert r.success  # the node serves on
        assert rig.set(vehicles=[])[0].successful  # empty: back to the single pair
        assert list(rig.node.vehicles) == [""]
        assert rig.node.get_parameter("vehicles").type_.name == "STRING_ARRAY"
        # rclpy's Parameter("vehicles", value=[]) is a BYTE_ARRAY: taken as the empty list.
        assert rig.set(vehicles=["a"])[0].successful and list(rig.node.vehicles) == ["a"]
        res = rig.node.set_parameters([RclpyParameter("vehicles", value=[])])
        assert res[0].successful and list(rig.node.vehicles) == [""]
        assert rig.node.get_parameter("vehicles").type_.name == "STRING_ARRAY"
    finally:
        rig.close()


def test_an_empty_list_given_at_start_up_is_the_single_pair(small_dbs):
    rig = InProcess(small_dbs["one"], vehicles=[])  # rclpy makes it a BYTE_ARRAY override
    try:
        assert list(rig.node.vehicles) == [""]
        assert rig.node.get_parameter("vehicles").value == []
    finally:
        rig.close()


def test_topic_names_are_checked_as_rclpy_expands_them():
    topics = vehicle_topics(["a", "fleet/b", "/abs"], "pose", "current_velocity", "cv",
                            "ocean_current_stream", "/ns")
    assert [t.full for t in topics] == [
        {"pose": "/ns/a/pose", "current": "/ns/a/current_velocity", "vector3": "/ns/a/cv"},
        {"pose": "/ns/fleet/b/pose", "current": "/ns/fleet/b/current_velocity",
         "vector3": "/ns/fleet/b/cv"},
        {"pose": "/abs/pose", "current": "/abs/current_velocity", "vector3": "/abs/cv"}]
    assert vehicle_topics([], "pose", "current_velocity", "", "n", "/")[0].full == {
        "pose": "/pose", "current": "/current_velocity"}
    with pytest.raises(ConfigError, match=r"/current_velocity would be both the current topic "
                                          r"and the vector3 topic; a topic carries one type"):
        vehicle_topics([], "pose", "current_velocity", "current_velocity", "n", "/")
    with pytest.raises(ConfigError, match=r"/ns/a/pose would be both the pose topic of vehicle "
                                          r"'a' and the vector3 topic of vehicle 'a'"):
        vehicle_topics(["a"], "pose", "current_velocity", "pose", "n", "/ns")
    with pytest.raises(ConfigError, match=r"vehicles 'a' is not a list of names"):
        check_names("a")


def run_node(args: list[str]):
    import subprocess
    return subprocess.run([script("current_node"), "--ros-args", *args],
                          env=ros_env(new_domain()), capture_output=True, text=True,
                          timeout=STARTUP)


def one_line(r) -> list[str]:
    return [x for x in (r.stderr + r.stdout).splitlines() if x.strip() and
            not re.search(r"\[RTPS_\w+ (Error|Warning)\]", x)]


def test_bad_vehicles_at_start_up_exit_2_in_one_line(tmp_path, default_db_path):
    base = ["--params-file", params_file(tmp_path, default_db_path)]
    starts = {
        "invalid": (base + ["-p", "vehicles:=[a, 2b]"],
                    r"vehicle '2b': '2b/pose' is not a valid ROS topic name \(.*number\)"),
        "duplicate": (base + ["-p", "vehicles:=[a, a]"],
                      r"vehicles: 'a' is given twice; each vehicle once"),
        "vector3 on the current": (base + ["-p", "vector3_topic:=current_velocity"],
                                   r"/current_velocity would be both the current topic and "
                                   r"the vector3 topic; a topic carries one type: choose "
                                   r"another vector3_topic"),
        "a string": (base + ["-p", "vehicles:=a"],
                     r"parameter vehicles: 'a' is a string; it must be a list of names"),
    }
    with ThreadPoolExecutor(max_workers=2) as pool:
        done = {k: pool.submit(run_node, args) for k, (args, _) in starts.items()}
        results = {k: f.result() for k, f in done.items()}
    for key, (_, says) in starts.items():
        r = results[key]
        lines = one_line(r)
        assert r.returncode == 2 and len(lines) == 1, (key, r.returncode, lines[-5:])
        assert re.fullmatch(r"current_node: error: " + says, lines[0]), (key, lines)


def test_vehicles_from_a_params_file_and_the_command_line_in_a_namespace(tmp_path,
                                                                        default_db_path):
    path = params_file(tmp_path, default_db_path, vehicles=["a", "b"], vector3_topic="flow")
    params = yaml.safe_load(open(path))
    assert params["ocean_current"]["ros__parameters"]["vehicles"] == ["a", "b"]
    with open(path, "w") as f:  # the node's full name in the namespace
        yaml.safe_dump({"/fleet/ocean_current": params["ocean_current"]}, f)
    domain = new_domain()
    from_file = Process([script("current_node"), "--ros-args", "--params-file", path,
                         "-r", "__ns:=/fleet"], domain)
    other = new_domain()
    (tmp_path / "second").mkdir()
    from_line = Process([script("current_node"), "--ros-args", "--params-file",
                         params_file(tmp_path / "second", default_db_path), "-p",
                         "vehicles:=[c, d]"], other)
    client = Client(domain)
    client2 = Client(other)
    try:
        n = client.node
        get = n.create_client(GetParameters, "/fleet/ocean_current/get_parameters")
        describe = n.create_client(DescribeParameters,
                                   "/fleet/ocean_current/describe_parameters")
        assert get.wait_for_service(timeout_sec=STARTUP), "the node did not come up"
        v = client.call(get, GetParameters.Request(names=["vehicles"])).values[0]
        assert v.type == ParameterType.PARAMETER_STRING_ARRAY and list(
            v.string_array_value) == ["a", "b"]
        d = client.call(describe, DescribeParameters.Request(names=["vehicles"])).descriptors[0]
        assert d.type == ParameterType.PARAMETER_STRING_ARRAY
        pub = n.create_publisher(PoseStamped, "/fleet/b/pose", 100)
        got, _ = client.collect(TwistStamped, "/fleet/b/current_velocity")
        flow, _ = client.collect(Vector3, "/fleet/b/flow")
        assert client.wait_for(lambda: pub.get_subscription_count() > 0, timeout=STARTUP)
        end = time.monotonic() + STARTUP
        while not (got and flow) and time.monotonic() < end:
            pub.publish(pose(0.0, 0.0, -10.0, sec=3))
            client.wait_for(lambda: bool(got and flow), timeout=0.2)
        assert got and flow and got[0].twist.linear.x == pytest.approx(flow[0].x)
        get2 = client2.node.create_client(GetParameters, "/ocean_current/get_parameters")
        assert get2.wait_for_service(timeout_sec=STARTUP), "the second node did not come up"
        v = client2.call(get2, GetParameters.Request(names=["vehicles"])).values[0]
        assert v.type == ParameterType.PARAMETER_STRING_ARRAY and list(
            v.string_array_value) == ["c", "d"]
        assert client2.wait_for(lambda: client2.node.count_publishers("/d/current_velocity") == 1,
                                timeout=STARTUP)
    finally:
        client.close()
        client2.close()
        assert from_file.close() == 0, from_file.output
        assert from_line.close() == 0, from_line.output


def test_a_vehicle_waiting_for_its_tile_holds_up_no_other_vehicle(tmp_path):
    """A pose whose tile is not read yet waits parked with its vehicle, not in the node's
    take loop: the other vehicles' poses are answered meanwhile, and the waiting vehicle's
    currents come in the order of its poses once the tile is there. The archive is served
    over loopback HTTP and the reads of one tile are held at the server until the test lets
    them go (so that before the fix the fleet waited behind the held tile)."""
    import functools
    import glob
    import http.server
    import os
    import re as _re

    from ocean_current_core.archive import ZarrArchive
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    ZarrArchive.ingest(str(tmp_path / "c.zarr"),
                       sorted(glob.glob(os.path.join(root, "data", "cora_synthetic_*.nc")))[:1],
                       tile=8)  # 4-degree tiles on the 0.5-degree grid
    # The origin, 20 N 120.5 E, is column 42, row 59: tile (7, 5). Vehicle b is 1000 km east
    # (about 130 E, column 61): tile (7, 7).
    held_tile = _re.compile(r"/c\.zarr/[uv]/c/\d+/0/7/5$")
    gate, held = threading.Event(), threading.Event()

    class Holding(http.server.SimpleHTTPRequestHandler):
        def do_GET(self):  # noqa: N802 - http.server's name
            if held_tile.search(self.path.split("?")[0]):
                held.set()
                gate.wait(60)
            super().do_GET()

        def log_message(self, *args):
            pass
    server = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(Holding, directory=str(tmp_path)))
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    rig = None
    try:
        rig = InProcess(f"http://127.0.0.1:{server.server_address[1]}/c.zarr",
                        method="trilinear", origin_latitude=20.0, origin_longitude=120.5,
                        vehicles=["a", "b"], tile_wait_s=10.0, prefetch_lead_m=1.0)
        n = rig.client.node
        pubs = {v: n.create_publisher(PoseStamped, f"/{v}/pose", 100) for v in "ab"}
        got = {v: rig.client.collect(TwistStamped, f"/{v}/current_velocity", 1000)[0]
               for v in "ab"}
        assert rig.client.wait_for(lambda: all(p.get_subscription_count() for p in
                                               pubs.values()))
        end = time.monotonic() + TIMEOUT  # b's tile read (warm), before a's poses
        while not got["b"] and time.monotonic() < end:
            pubs["b"].publish(pose(1_000_000.0, 0.0, -20.0, sec=1))
            rig.client.wait_for(lambda: bool(got["b"]), timeout=0.2)
        assert got["b"]
        for k in range(5):
            pubs["a"].publish(pose(0.0, 0.0, -20.0, sec=10 + k))
        assert held.wait(TIMEOUT), "a's tile was never asked for"
        for k in range(20):
            pubs["b"].publish(pose(1_000_000.0, 0.0, -20.0, sec=10 + k))
        b_route = lambda: [m for m in list(got["b"]) if m.header.stamp.sec >= 10]  # noqa: E731
        assert rig.client.wait_for(lambda: len(b_route()) == 20), \
            f"b answered {len(b_route())} of 20 while a waited for its tile"
        assert not got["a"] and rig.node.status()["poses_waiting_for_tile"] == 5
        gate.set()
        assert rig.client.wait_for(lambda: len(got["a"]) == 5)
        assert [m.header.stamp.sec for m in got["a"]] == list(range(10, 15))
        st = rig.node.status()
        assert st["poses_tile_not_ready"] == 0 and st["poses_waiting_for_tile"] == 0
        assert st["vehicles"]["a"]["currents_published"] == 5
    finally:
        gate.set()
        if rig is not None:
            rig.close()
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)
