"""The node in this process (issue 10): a private Context, the node's two executors spinning in
threads, a client node in the same context; every wait bounded by an event or a count."""

from __future__ import annotations

import threading

import numpy as np
import pytest
import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped
from nc_factory import write_grid
from rcl_interfaces.srv import SetParameters
from rclpy.context import Context
from rclpy.parameter import Parameter as RclpyParameter
from ros_helpers import TIMEOUT, Client, new_domain, parameter

from ocean_current_core import CurrentDatabase
from ocean_current_core.errors import ConfigError
from ocean_current_msgs.srv import QueryCurrent, QueryCurrentBatch
from ocean_current_ros.current_node import OceanCurrentNode, Runner


class InProcess:
    def __init__(self, db_path: str, **params) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=new_domain())
        values = {"database": str(db_path), "origin_latitude": 29.0,
                  "origin_longitude": 117.5, **params}
        overrides = [RclpyParameter(k, value=v) for k, v in values.items()]
        self.node = OceanCurrentNode(context=self.context, parameter_overrides=overrides)
        self.runner = Runner(self.node)
        self.client = Client(0, context=self.context)
        n = self.client.node
        self.query = n.create_client(QueryCurrent, "/query_current")
        self.batch = n.create_client(QueryCurrentBatch, "/query_current_batch")
        self.setp = n.create_client(SetParameters, "/ocean_current/set_parameters")
        self.pub = n.create_publisher(PoseStamped, "/pose", 1000)

    def set(self, **values):
        req = SetParameters.Request(parameters=[parameter(k, v) for k, v in values.items()])
        return self.client.call(self.setp, req).results

    def pose(self, east, north, z, sec):
        msg = PoseStamped()
        msg.header.stamp.sec = sec
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = east, north, z
        msg.pose.orientation.w = 1.0
        self.pub.publish(msg)

    def close(self):
        self.client.close()
        self.runner.close()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def small_dbs(tmp_path):
    """Two small databases: one with one snapshot (steady), one with two."""
    lon, lat, depth = [117.0, 118.0, 119.0], [28.0, 29.0, 30.0], [0.0, 100.0]
    one = write_grid(tmp_path / "one.nc", lon=lon, lat=lat, depth=depth,
                     u=np.full((1, 2, 3, 3), 0.5), v=np.full((1, 2, 3, 3), -0.25))
    two = write_grid(tmp_path / "two.nc", lon=lon, lat=lat, depth=depth, times=(0.0, 10.0),
                     u=np.stack([np.full((2, 3, 3), 0.1), np.full((2, 3, 3), 0.3)]),
                     v=np.zeros((2, 2, 3, 3)))
    paths = {}
    for name, nc in (("one", one), ("two", two)):
        paths[name] = tmp_path / f"{name}.db"
        with CurrentDatabase(paths[name], create=True) as db:
            db.ingest([str(nc)])
    return paths


@pytest.mark.slow
def test_services_answer_and_bad_parameters_are_refused_with_the_old_kept(small_dbs):
    rig = InProcess(small_dbs["two"], method="trilinear")
    try:
        r = rig.client.call(rig.query, QueryCurrent.Request(latitude=29.3, longitude=118.1,
                                                            depth=50.0))
        assert r.success and r.velocity.x == pytest.approx(0.1)
        res = rig.set(method="cubic")
        assert not res[0].successful and "method 'cubic' is not one of" in res[0].reason
        res = rig.set(follow_stamp=True)
        assert not res[0].successful and "follow_stamp needs time_interpolation" in \
            res[0].reason
        res = rig.set(cache_mb=8)
        assert not res[0].successful
        assert rig.node.get_parameter("method").value == "trilinear"
        b = rig.client.call(rig.batch, QueryCurrentBatch.Request(
            latitude=[29.3, 10.0], longitude=[118.1, 118.1], depth=[50.0, 50.0]))
        assert b.success and list(b.valid) == [True, False]
        b = rig.client.call(rig.batch, QueryCurrentBatch.Request(
            latitude=[29.3], longitude=[118.1, 1.0], depth=[50.0]))
        assert not b.success and "equal lengths" in b.message
    finally:
        rig.close()


@pytest.mark.slow
def test_follow_stamp_on_a_one_snapshot_database_holds_it_steady(small_dbs):
    rig = InProcess(small_dbs["one"], time_interpolation="linear", follow_stamp=True)
    try:
        got, event = rig.client.collect(TwistStamped, "/current_velocity")
        assert rig.client.wait_for(lambda: rig.pub.get_subscription_count() > 0)
        assert rig.node._serving.varying.steady
        for _ in range(200):  # warm up: until the first current comes back
            rig.pose(1000.0, 500.0, -20.0, sec=1)
            if event.wait(0.1):
                break
        assert got, "no current came back"
        # Stamps a year and two years later: a one-snapshot database is held at every stamp.
        # (Answers told by their stamps: a warm-up pose may still be in flight.)
        for k in (1, 2):
            rig.pose(1000.0, 500.0, -20.0, sec=1 + 31_536_000 * k)
        assert rig.client.wait_for(lambda: sum(m.header.stamp.sec != 1 for m in list(got)) == 2)
        assert [m.header.stamp.sec for m in got if m.header.stamp.sec != 1] == \
            [31_536_001, 63_072_001]
        assert {round(m.twist.linear.x, 12) for m in got} == {0.5}
        assert rig.node.poses_outside == 0
    finally:
        rig.close()


@pytest.mark.slow
def test_a_replaced_database_is_closed_and_the_new_one_served(small_dbs):
    rig = InProcess(small_dbs["two"])
    try:
        old = rig.node._serving
        res = rig.set(database=str(small_dbs["one"]))
        assert res[0].successful, res[0].reason
        assert old.db_closed  # the replaced database is closed
        r = rig.client.call(rig.query, QueryCurrent.Request(latitude=29.3, longitude=118.1,
                                                            depth=50.0))
        assert r.success and r.velocity.x == pytest.approx(0.5)
        # The same database with another method: shared, not closed.
        keep = rig.node._serving
        assert rig.set(method="pchip")[0].successful
        assert not keep.db_closed and rig.node._serving.db is keep.db
    finally:
        rig.close()


def test_a_serving_in_use_is_closed_only_when_released(small_dbs):
    from ocean_current_ros.serving import Serving, Settings
    s = Settings(database=str(small_dbs["two"]), time="", method="spline",
                 time_interpolation="none", follow_stamp=False, origin_latitude=29.0,
                 origin_longitude=117.5, geodesy="spherical", frame_convention="enu",
                 frame_id="world")
    a = Serving(s)
    a.acquire()
    b = Serving(Settings(**{**s.__dict__, "database": str(small_dbs["one"])}), a)
    a.retire(b)
    assert not a.db_closed  # still in use by a callback
    a.release()
    assert a.db_closed
    with pytest.raises(ConfigError, match="frame_id must not be empty"):
        Serving(Settings(**{**s.__dict__, "frame_id": ""}))
    b.retire(None)


def test_the_read_concurrency_opens_the_archive_and_a_change_reopens_it(tmp_path):
    import glob
    import os

    from ocean_current_core.archive import ZarrArchive
    from ocean_current_ros.serving import Serving, Settings
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    arc = str(tmp_path / "c.zarr")
    ZarrArchive.ingest(arc, sorted(glob.glob(os.path.join(root, "data",
                                                          "cora_synthetic_*.nc")))[:1], tile=8)
    s = Settings(database=arc, time="", method="trilinear", time_interpolation="none",
                 follow_stamp=False, origin_latitude=20.0, origin_longitude=120.5,
                 geodesy="spherical", frame_convention="enu", frame_id="world",
                 read_concurrency=5)
    a = Serving(s)
    assert isinstance(a.db, ZarrArchive) and a.db.concurrency == 5
    b = Serving(Settings(**{**s.__dict__, "tile_wait_s": 1.0}), a)
    assert b.db is a.db  # the same reads: the same open store
    c = Serving(Settings(**{**s.__dict__, "read_concurrency": 12}), b)
    assert c.db is not b.db and c.db.concurrency == 12
    with pytest.raises(ConfigError, match="read_concurrency 0 is not a whole number of "
                       "requests in flight from 1 to 1024"):
        Serving(Settings(**{**s.__dict__, "read_concurrency": 0}), c)
    for x in (a, b, c):
        x.retire(None)


@pytest.mark.slow
def test_the_status_reports_the_memory_budget(small_dbs):
    rig = InProcess(small_dbs["two"], cache_mb=64)
    try:
        st = rig.node.status()
        assert st["cache"]["max_bytes"] == 64 * 2 ** 20 and st["cache"]["bytes"] > 0
        assert st["errors"] == 0
        done = threading.Event()
        assert rig.set(cache_mb=128)[0].successful
        done.set()
        assert rig.node.status()["cache"]["max_bytes"] == 128 * 2 ** 20
        assert done.wait(TIMEOUT)
    finally:
        rig.close()


@pytest.mark.slow
def test_the_node_serves_an_archive_tile_by_tile(small_dbs, tmp_path):
    from ocean_current_core.archive import ZarrArchive
    from ocean_current_core.tiles import TiledField
    import glob
    import os
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    arc = str(tmp_path / "c.zarr")
    ZarrArchive.ingest(arc, sorted(glob.glob(os.path.join(root, "data", "cora_synthetic_*.nc"))),
                       tile=16)
    rig = InProcess(arc, method="pchip")
    try:
        assert isinstance(rig.node._serving.field.inner, TiledField)
        r = rig.client.call(rig.query, QueryCurrent.Request(latitude=30.2, longitude=131.3,
                                                            depth=55.0))
        from ocean_current_core import current_field
        with CurrentDatabase(os.path.join(root, "data", "default_cora_synthetic.db")) as db:
            u, v = current_field(db, None).velocity(30.2, 131.3, 55.0, "pchip")
        assert r.success and (r.velocity.x, r.velocity.y) == pytest.approx((u, v), abs=1e-12)
        b = rig.client.call(rig.batch, QueryCurrentBatch.Request(
            latitude=[30.2, 10.0, 45.0], longitude=[131.3, 120.0, 140.0], depth=[55.0] * 3))
        assert b.success and b.valid[0] and b.east[0] == pytest.approx(u, abs=1e-12)
    finally:
        rig.close()


@pytest.mark.slow
def test_the_node_rides_out_an_archive_server_going_away(tmp_path):
    """The archive's HTTP server stops mid-run and comes back: the node never crashes, never
    answers a point it cannot read, keeps serving the tiles it has, and recovers."""
    import functools
    import http.server
    import time

    from test_arco import write_arco
    write_arco(tmp_path / "g.zarr", "geoChunked")
    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass
    handler = functools.partial(Quiet, directory=str(tmp_path))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    port = server.server_address[1]
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    rig = InProcess(f"http://127.0.0.1:{port}/g.zarr", method="trilinear",
                    origin_latitude=41.0, origin_longitude=-4.0)

    def ask(lat, lon):
        return rig.client.call(rig.query, QueryCurrent.Request(latitude=lat, longitude=lon,
                                                               depth=5.0))
    try:
        near = ask(40.3, -4.7)          # tile (0, 0)
        assert near.success, near.message
        server.shutdown()
        server.server_close()
        thread.join(timeout=10)
        again = ask(40.3, -4.7)         # the same tile: served from memory
        assert again.success and again.velocity.x == near.velocity.x
        far = ask(44.0, -2.0)           # another tile: cannot be read, and says so
        assert not far.success and "cannot" in far.message
        retry = ask(44.0, -2.0)         # within the backoff: refused at once, says when
        assert not retry.success and "retrying in" in retry.message
        st = rig.node.status()
        assert st["tiles"]["read_failures"] >= 1 and st["tiles"]["tiles_retrying"] >= 1
        # The server comes back on the same port: the node recovers by itself.
        server = http.server.ThreadingHTTPServer(("127.0.0.1", port), handler)
        thread = threading.Thread(target=server.serve_forever, daemon=True)
        thread.start()
        end = time.monotonic() + 20.0
        while time.monotonic() < end:
            got = ask(44.0, -2.0)
            if got.success:
                break
            assert "retrying in" in got.message or "cannot" in got.message
            time.sleep(0.2)
        assert got.success, got.message
        assert rig.node.status()["tiles"]["tiles_retrying"] == 0
    finally:
        rig.close()
        server.shutdown()
        server.server_close()


@pytest.mark.slow
def test_a_vehicle_crossing_tiles_on_an_archive_is_served_ahead(tmp_path):
    """A vehicle runs east across tiles of an archive: the prefetch worker reads the tiles
    ahead of it, every pose is answered, and none had to be skipped."""
    import glob
    import os

    from ocean_current_core.archive import ZarrArchive
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    arc = str(tmp_path / "c.zarr")
    ZarrArchive.ingest(arc, sorted(glob.glob(os.path.join(root, "data", "cora_synthetic_*.nc"))),
                       tile=8)  # 4-degree tiles on the 0.5-degree grid
    rig = InProcess(arc, method="spline", origin_latitude=20.0, origin_longitude=120.5,
                    tile_wait_s=10.0, prefetch_lead_m=300_000.0)
    try:
        got, event = rig.client.collect(TwistStamped, "/current_velocity", depth=1000)
        assert rig.client.wait_for(lambda: rig.pub.get_subscription_count() > 0)
        for _ in range(200):  # warm up
            rig.pose(0.0, 0.0, -20.0, sec=1)
            if event.wait(0.1):
                break
        assert got
        # 1500 km east in 300 poses (5 km a pose): about three tiles crossed. Their answers
        # are told by their stamps (2 s on; a warm-up pose, 1 s, may still be in flight).
        route = lambda: [m for m in list(got) if m.header.stamp.sec >= 2]  # noqa: E731
        for k in range(300):
            rig.pose(5000.0 * k, 0.0, -20.0, sec=2 + k)
            rig.client.wait_for(lambda k=k: len(route()) >= k + 1, timeout=5.0)
        assert rig.client.wait_for(lambda: len(route()) == 300, timeout=30)
        assert [m.header.stamp.sec for m in route()] == list(range(2, 302))
        st = rig.node.status()
        assert st["poses_tile_not_ready"] == 0 and st["errors"] == 0
        assert st["prefetch"]["prefetched"] >= 3  # tiles read ahead, before their poses
        assert st["tiles"]["tiles_read"] >= 4
    finally:
        rig.close()


@pytest.mark.slow
def test_follow_stamp_on_an_archive_reads_the_next_time_step_ahead(tmp_path):
    import glob
    import os

    from ocean_current_core.archive import ZarrArchive
    from ocean_current_core.field import TimeVaryingCurrent
    from ocean_current_core.times import epoch_seconds
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    files = sorted(glob.glob(os.path.join(root, "data", "cora_synthetic_*.nc")))
    arc = str(tmp_path / "c.zarr")
    ZarrArchive.ingest(arc, files, tile=16)
    rig = InProcess(arc, method="trilinear", time="2020-01-15T00:00:00Z",
                    time_interpolation="linear", follow_stamp=True, tile_wait_s=10.0)
    try:
        got, event = rig.client.collect(TwistStamped, "/current_velocity", depth=1000)
        assert rig.client.wait_for(lambda: rig.pub.get_subscription_count() > 0)
        for _ in range(200):
            rig.pose(1000.0, 0.0, -20.0, sec=100)
            if event.wait(0.1):
                break
        assert got
        day = 86400
        # Same place, time moving through January into February (stamps relative to the first).
        # The answers are told by their stamps (a warm-up pose still in flight may be answered
        # after these are sent).
        wanted = [100 + 5 * day * k for k in range(1, 11)]
        for sec in wanted:
            rig.pose(1000.0, 0.0, -20.0, sec=sec)

        def answers():
            return {m.header.stamp.sec: m for m in list(got) if m.header.stamp.sec != 100}
        assert rig.client.wait_for(lambda: len(answers()) == 10, timeout=30)
        assert sorted(answers()) == wanted
        st = rig.node.status()
        assert st["poses_tile_not_ready"] == 0 and st["errors"] == 0
        # February's tile was read by the worker before a pose needed it, and March's after.
        assert st["prefetch"]["prefetched"] >= 2
        with CurrentDatabase(os.path.join(root, "data", "default_cora_synthetic.db")) as db:
            whole = TimeVaryingCurrent(db, "linear")
            from ocean_current_core.geodesy import offset_to_geographic
            lat, lon = offset_to_geographic(29.0, 117.5, 1000.0, 0.0)
            e0 = epoch_seconds("2020-01-15T00:00:00Z")
            for k, sec in enumerate(wanted, start=1):
                msg = answers()[sec]
                u, v = whole.velocity(lat, lon, 20.0, e0 + 5 * day * k, "trilinear")
                assert (msg.twist.linear.x, msg.twist.linear.y) == pytest.approx((u, v),
                                                                                 abs=1e-12)
    finally:
        rig.close()


@pytest.mark.slow
def test_the_node_serves_a_roms_curvilinear_s_level_database(tmp_path, real):
    from ocean_current_core import current_field
    db = str(tmp_path / "nordic.db")
    with CurrentDatabase(db, create=True) as d:
        d.ingest([real(f"Nordic_subset_day{k}.nc") for k in (1, 2)])
        want = current_field(d, "2016-02-02T12:00:00Z").velocity(67.3, 14.0, 20.0, "spline")
    rig = InProcess(db, method="spline", origin_latitude=67.3, origin_longitude=14.0)
    try:
        r = rig.client.call(rig.query, QueryCurrent.Request(latitude=67.3, longitude=14.0,
                                                            depth=20.0))
        assert r.success and (r.velocity.x, r.velocity.y) == pytest.approx(want, abs=1e-12)
        b = rig.client.call(rig.batch, QueryCurrentBatch.Request(
            latitude=[67.3, 60.0], longitude=[14.0, 14.0], depth=[20.0, 20.0]))
        assert b.success and list(b.valid) == [True, False]
        assert b.east[0] == pytest.approx(want[0], abs=1e-12)
    finally:
        rig.close()
