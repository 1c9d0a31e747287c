"""Diagnostics and parameter ranges (issue 21, part 6): the node's health on ``/diagnostics``
once a second (OK / WARN / ERROR by the rules of ``ocean_current_ros/diagnostics.py``, with
its key-values), and every numeric parameter described with its range and a description."""

from __future__ import annotations

import os

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters
from test_node_inprocess import InProcess
from test_node_inprocess import small_dbs as small_dbs  # noqa: F401 - the fixture, shared

from ocean_current_ros.current_node import _SPECS, PARAMETERS
from ocean_current_ros.diagnostics import diagnostic_status, health

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


def base(**changes) -> dict:
    st = {"database": "/data/c.db", "time": "2020-01-01T00:00:00Z", "method": "spline",
          "poses_received": 10, "currents_published": 10, "poses_outside": 0, "errors": 0,
          "poses_dropped": 0, "poses_queued": 0, "poses_tile_not_ready": 0,
          "poses_unstamped": 0, "database_fault": "", "last_error": "",
          "tiles": {"read_failures": 0, "tiles_retrying": 0},
          "vehicles": {"auv1": {"poses_received": 4, "currents_published": 4}}}
    st.update(changes)
    return st


@pytest.mark.parametrize("now,level,says", [
    (base(), OK, "serving"),
    (base(poses_outside=2), WARN, "2 poses outside the data"),
    (base(poses_dropped=5), WARN, "5 poses dropped from a full queue"),
    (base(poses_tile_not_ready=1), WARN, "1 poses whose tile was not read in time"),
    (base(poses_unstamped=3), WARN, "3 poses stamped 0 under use_sim_time"),
    (base(tiles={"read_failures": 1, "tiles_retrying": 0}), WARN, "1 tile reads failed"),
    (base(tiles={"read_failures": 0, "tiles_retrying": 2}), WARN, "2 tiles waiting for a retry"),
    (base(errors=1, last_error="c.db: snapshot unreadable"), ERROR,
     "1 poses' data could not be read: c.db: snapshot unreadable"),
    (base(database_fault="c.db: the database is gone; serving what was loaded",
          poses_outside=1), ERROR, "c.db: the database is gone; serving what was loaded"),
], ids=["ok", "outside", "dropped", "tile", "unstamped", "read-failure", "retrying", "errors",
        "fault"])
def test_the_level_is_what_grew_in_the_last_second(now, level, says):
    assert health(now, base()) == (level, says)


def test_counts_that_stopped_growing_are_ok_again_and_the_values_are_listed():
    before = base(poses_outside=2, errors=1)
    assert health(base(poses_outside=2, errors=1), before) == (OK, "serving")
    assert health(base(poses_outside=2), None)[0] == WARN  # the first report: every count
    d = diagnostic_status(base(database=["/a.db", "/b.zarr"]), None, "/ocean_current")
    values = {kv.key: kv.value for kv in d.values}
    assert d.name == "/ocean_current" and d.hardware_id == "/a.db, /b.zarr"
    assert values["database"] == "/a.db, /b.zarr" and values["method"] == "spline"
    assert values["time"] == "2020-01-01T00:00:00Z" and values["poses_received"] == "10"
    assert values["auv1: poses_received"] == "4" and values["tile_read_failures"] == "0"


@pytest.mark.slow
def test_the_node_publishes_its_health_and_describes_its_ranges(small_dbs, tmp_path):
    import shutil
    db = tmp_path / "copy.db"
    shutil.copy(small_dbs["one"], db)
    rig = InProcess(db, vehicles=["auv1"])
    try:
        c = rig.client
        diags, _ = c.collect(DiagnosticArray, "/diagnostics")
        assert c.wait_for(lambda: bool(diags))
        d = diags[-1].status[0]
        values = {kv.key: kv.value for kv in d.values}
        assert (d.level, d.message, d.name, d.hardware_id) == (OK, "serving", "/ocean_current",
                                                               str(db))
        assert values["database"] == str(db) and values["auv1: poses_received"] == "0"
        # A pose outside the data: WARN in the next report, OK again in the one after.
        pub = c.node.create_publisher(PoseStamped, "/auv1/pose", 10)
        assert c.wait_for(lambda: pub.get_subscription_count() > 0)
        far = PoseStamped()
        far.pose.position.x, far.pose.position.z = 5e6, -20.0  # 5000 km east: outside
        pub.publish(far)
        assert c.wait_for(lambda: rig.node.poses_outside == 1)
        assert c.wait_for(lambda: diags[-1].status[0].level == WARN)
        assert diags[-1].status[0].message == "1 poses outside the data"
        assert {kv.key: kv.value for kv in diags[-1].status[0].values}[
            "auv1: poses_outside"] == "1"
        assert c.wait_for(lambda: diags[-1].status[0].level == OK)
        # The database goes away: ERROR, and the reason.
        os.remove(db)
        assert c.wait_for(lambda: diags[-1].status[0].level == ERROR)
        assert "the database is gone" in diags[-1].status[0].message
        # Every numeric parameter: its type, its range and a description, as rclpy serves them.
        describe = c.node.create_client(DescribeParameters,
                                        "/ocean_current/describe_parameters")
        names = [name for name, *_ in PARAMETERS]
        got = {d.name: d for d in c.call(describe, DescribeParameters.Request(
            names=names)).descriptors}
        numeric = [n for n in names if _SPECS[n][1] is not None]
        assert set(numeric) == {"origin_latitude", "origin_longitude", "cache_mb",
                                "tile_wait_s", "prefetch_lead_m", "noise_seed",
                                "read_concurrency"}
        # The noise_* values: a number or three, their ranges the model's (in words).
        for name in ("noise_amp", "noise_mu", "noise_min", "noise_max", "noise_sigma"):
            d = got[name]
            assert d.dynamic_typing and "a number or a list of three" in \
                d.additional_constraints, name
        for name in names:
            assert got[name].description, name
        for name in numeric:
            kind, low, high = _SPECS[name]
            d = got[name]
            assert d.type == kind, name
            if kind == ParameterType.PARAMETER_DOUBLE:
                r = d.floating_point_range[0]
                assert (r.from_value, r.to_value) == (low, high) and not d.integer_range
            else:
                r = d.integer_range[0]
                assert (r.from_value, r.to_value) == (low, high) and not d.floating_point_range
        assert got["vehicles"].type == ParameterType.PARAMETER_STRING_ARRAY
    finally:
        rig.close()
