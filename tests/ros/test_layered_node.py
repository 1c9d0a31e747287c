"""The node on several stores (issue 20, item 6): `database` as a list in priority order (a
YAML list: a STRING_ARRAY; a single string still works), the first store with valid data at a
point answers, `~/status` says which answered how often; real files, a real node process."""

from __future__ import annotations

import json

import pytest
import yaml
from geometry_msgs.msg import PoseStamped, TwistStamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from ros_helpers import STARTUP, Client, Process, new_domain, script
from std_msgs.msg import String

from ocean_current_core import CurrentDatabase
from ocean_current_core.field import current_field
from ocean_current_msgs.srv import QueryCurrent

pytestmark = pytest.mark.slow  # every test here starts processes

NORDIC = (67.3, 14.0)   # inside the Nordic-4km subset
GLORYS = (60.0, -5.0)   # inside GLORYS_NA, outside Nordic


@pytest.fixture(scope="module")
def stores(tmp_path_factory, real_module):
    d = tmp_path_factory.mktemp("layers")
    n, g = str(d / "nordic.db"), str(d / "glorys.db")
    with CurrentDatabase(n, create=True) as db:
        db.ingest([real_module("Nordic_subset_day1.nc")])
    with CurrentDatabase(g, create=True) as db:
        db.ingest([real_module("GLORYS_NA_20120101.nc")])
    return n, g


@pytest.fixture(scope="module")
def real_module():
    from conftest import real_file
    return real_file


def _alone(path: str, lat: float, lon: float, depth: float) -> tuple[float, float]:
    with CurrentDatabase(path) as db:
        return current_field(db).velocity(lat, lon, depth, "spline")


def _string_array(name: str, values: list[str]) -> Parameter:
    return Parameter(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=values))


def test_the_node_answers_from_the_first_store_with_data(tmp_path, stores):
    nordic, glorys = stores
    params = tmp_path / "p.yaml"
    params.write_text(yaml.safe_dump({"ocean_current": {"ros__parameters": {
        "database": [nordic, glorys], "origin_latitude": NORDIC[0],
        "origin_longitude": NORDIC[1]}}}))
    domain = new_domain()
    node = Process([script("current_node"), "--ros-args", "--params-file", str(params)],
                   domain)
    client = Client(domain)
    try:
        n = client.node
        query = n.create_client(QueryCurrent, "/query_current")
        setp = n.create_client(SetParameters, "/ocean_current/set_parameters")
        status, _ = client.collect(String, "/ocean_current/status")
        got, _ = client.collect(TwistStamped, "/current_velocity")
        pub = n.create_publisher(PoseStamped, "/pose", 10)
        assert query.wait_for_service(timeout_sec=STARTUP), "the node did not come up"
        # A point in each store's grid: the answer is that store's alone, exactly.
        for (lat, lon), path in ((NORDIC, nordic), (GLORYS, glorys)):
            r = client.call(query, QueryCurrent.Request(latitude=lat, longitude=lon,
                                                        depth=10.0))
            u, v = _alone(path, lat, lon, 10.0)
            assert r.success and abs(r.velocity.x - u) < 1e-12 and abs(r.velocity.y - v) < 1e-12
        r = client.call(query, QueryCurrent.Request(latitude=0.0, longitude=0.0, depth=10.0))
        assert not r.success and "no source has a value there" in r.message
        assert "nordic.db" in r.message and "glorys.db" in r.message, r.message
        # A pose at the deployment point (in Nordic): its current is Nordic's.
        assert client.wait_for(lambda: pub.get_subscription_count() > 0)
        msg = PoseStamped()
        msg.pose.position.z = -10.0
        msg.pose.orientation.w = 1.0
        for _ in range(100):
            pub.publish(msg)
            if client.wait_for(lambda: bool(got), timeout=0.1):
                break
        assert got, "no current came back"
        u, v = _alone(nordic, *NORDIC, 10.0)
        assert abs(got[0].twist.linear.x - u) < 1e-9 and abs(got[0].twist.linear.y - v) < 1e-9

        def counts() -> dict:
            if not status:
                return {}
            return {s["database"]: s["answered"] for s in json.loads(status[-1].data)["sources"]}
        # One service answer from GLORYS; from Nordic one service answer and the poses.
        assert client.wait_for(lambda: counts().get(glorys) == 1 and
                               (counts().get(nordic) or 0) >= 2)
        s = json.loads(status[-1].data)["sources"]
        assert [x["database"] for x in s] == [nordic, glorys]
        assert [x["time"] for x in s] == ["2016-02-02T12:00:00Z", "2012-01-01T12:00:00Z"]
        # At run time: a list (in the other order) and a single string are taken; a number or
        # follow_stamp with a list are refused, and the node serves on.
        res = client.call(setp, SetParameters.Request(parameters=[
            _string_array("database", [glorys, nordic])])).results[0]
        assert res.successful, res.reason
        assert client.wait_for(lambda: [x["database"] for x in json.loads(
            status[-1].data)["sources"]] == [glorys, nordic])
        r = client.call(query, QueryCurrent.Request(latitude=NORDIC[0], longitude=NORDIC[1],
                                                    depth=10.0))
        u, v = _alone(nordic, *NORDIC, 10.0)
        assert r.success and abs(r.velocity.x - u) < 1e-12  # GLORYS has no value there
        for bad, pattern in (
                (Parameter(name="database", value=ParameterValue(
                    type=ParameterType.PARAMETER_INTEGER, integer_value=3)),
                 "parameter database: 3 is an integer; it must be a string or a list of strings"),
                (_string_array("database", [nordic, ""]), "an empty name in the list"),
                (_string_array("database", [nordic, nordic]), "is given twice"),
                (_string_array("database", [nordic, str(tmp_path / "none.db")]),
                 "none.db: no such database")):
            res = client.call(setp, SetParameters.Request(parameters=[bad])).results[0]
            assert not res.successful and pattern in res.reason, res.reason
        res = client.call(setp, SetParameters.Request(parameters=[Parameter(
            name="database", value=ParameterValue(type=ParameterType.PARAMETER_STRING,
                                                  string_value=glorys))])).results[0]
        assert res.successful, res.reason
        assert client.wait_for(lambda: json.loads(status[-1].data)["sources"] == [
            {"database": glorys, "time": "2012-01-01T12:00:00Z", "answered": None}])
        r = client.call(query, QueryCurrent.Request(latitude=NORDIC[0], longitude=NORDIC[1],
                                                    depth=10.0))
        assert not r.success and "outside the data" in r.message
    finally:
        client.close()
        code = node.close()
    assert code == 0, node.output
