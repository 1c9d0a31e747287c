"""Start-up parameters as ROS users write them (issue 20, item 5): an integer given for a double
parameter (as YAML files and ``-p x:=67`` give it) is taken as the number, at start-up from
the command line and from a params file and at run time; every wrong-typed or out-of-range value
given at start-up is refused in one line, exit 2, by the same check as at run time
(``parameter_value``). One bad value per parameter, each a start of the console script
``current_node`` from the command line and from a params file. (``database`` is left out:
its handling is being changed to a list of databases elsewhere.)"""

from __future__ import annotations

import re
import subprocess

import pytest
import yaml
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import GetParameters
from ros_helpers import STARTUP, Client, Process, new_domain, ros_env, script
from test_node_inprocess import InProcess
from test_ros_node import params_file

from ocean_current_core.errors import ConfigError
from ocean_current_ros.current_node import parameter_value

# (parameter, one bad value, what the one line must say)
BAD = [
    ("origin_latitude", 95.0, r"parameter origin_latitude: 95\.0 is not in -89\.999\.\.89\.999"),
    ("origin_longitude", 400.0, r"parameter origin_longitude: 400\.0 is not in -180\.0\.\.360\.0"),
    ("cache_mb", 1, r"parameter cache_mb: 1 is not in 16\.\.1048576"),
    ("tile_wait_s", 11.0, r"parameter tile_wait_s: 11\.0 is not in 0\.0\.\.10\.0"),
    ("prefetch_lead_m", -1.0, r"parameter prefetch_lead_m: -1\.0 is not in 0\.0\.\.1000000\.0"),
    ("method", 3, r"parameter method: 3 is an integer; it must be a string"),
    ("time", 5, r"parameter time: 5 is an integer; it must be a string"),
    ("time_interpolation", "cubic", r"time_interpolation 'cubic' is not one of none, linear"),
    ("follow_stamp", 2, r"parameter follow_stamp: 2 is an integer; it must be true or false"),
    ("geodesy", "flat", r"geodesy 'flat' is not one of spherical, wgs84"),
    ("frame_convention", "xyz", r"frame_convention 'xyz' is not one of enu, ned"),
    ("frame_id", 7, r"parameter frame_id: 7 is an integer; it must be a string"),
    ("pose_topic", 5, r"parameter pose_topic: 5 is an integer; it must be a string"),
    ("current_topic", 5.0, r"parameter current_topic: 5\.0 is a double; it must be a string"),
]


SOURCES = ("command-line", "params-file")


def run_node(args: list[str], timeout: float = STARTUP) -> subprocess.CompletedProcess:
    return subprocess.run([script("current_node"), "--ros-args", *args],
                          env=ros_env(new_domain()), capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope="module")
def refusals(tmp_path_factory, default_db_path) -> dict:
    """Every start of the table, two at a time (a start costs seconds, mostly imports; each
    is a process of its own with one bad value): (source, name) -> the finished process."""
    from concurrent.futures import ThreadPoolExecutor
    starts = {}
    for source in SOURCES:
        for name, value, _ in BAD:
            d = tmp_path_factory.mktemp(f"{source}-{name}")
            if source == "params-file":
                args = ["--params-file", params_file(d, default_db_path, **{name: value})]
            else:
                args = ["--params-file", params_file(d, default_db_path),
                        "-p", f"{name}:={value}"]
            starts[source, name] = args
    with ThreadPoolExecutor(max_workers=2) as pool:
        done = {key: pool.submit(run_node, args) for key, args in starts.items()}
        return {key: f.result() for key, f in done.items()}


@pytest.mark.slow
@pytest.mark.timeout(900)  # the first one's set-up starts all 28 nodes (the table's bound)
@pytest.mark.parametrize("source", SOURCES)
@pytest.mark.parametrize("name,value,says", BAD, ids=[b[0] for b in BAD])
def test_a_bad_start_up_value_is_refused_in_one_line(refusals, source, name, value, says):
    r = refusals[source, name]
    # Fast DDS's own log lines (a shared-memory port left locked by a killed process) are the
    # transport's, not the node's: not counted.
    lines = [x for x in (r.stderr + r.stdout).splitlines() if x.strip() and
             not re.search(r"\[RTPS_\w+ (Error|Warning)\]", x)]
    assert r.returncode == 2, (r.returncode, lines[-5:])
    assert len(lines) == 1 and re.fullmatch(r"current_node: error: " + says, lines[0]), lines


@pytest.mark.slow
def test_integers_for_doubles_are_taken_from_the_command_line_and_a_params_file(
        tmp_path, default_db_path):
    # The params file gives origin_latitude: 29 (an integer), the command line
    # origin_longitude:=118 and tile_wait_s:=1 (integers): all taken as doubles.
    path = params_file(tmp_path, default_db_path, origin_latitude=29)
    assert "origin_latitude: 29\n" in open(path).read()
    domain = new_domain()
    node = Process([script("current_node"), "--ros-args", "--params-file", path,
                    "-p", "origin_longitude:=118", "-p", "tile_wait_s:=1"], domain)
    client = Client(domain)
    try:
        get = client.node.create_client(GetParameters, "/ocean_current/get_parameters")
        assert get.wait_for_service(timeout_sec=STARTUP), "the node did not come up"
        res = client.call(get, GetParameters.Request(
            names=["origin_latitude", "origin_longitude", "tile_wait_s"]))
        assert [(v.type, v.double_value) for v in res.values] == [
            (ParameterType.PARAMETER_DOUBLE, 29.0), (ParameterType.PARAMETER_DOUBLE, 118.0),
            (ParameterType.PARAMETER_DOUBLE, 1.0)]
    finally:
        client.close()
        assert node.close() == 0, node.output


@pytest.mark.slow
def test_at_run_time_integers_for_doubles_are_taken_and_bad_values_refused_alike(
        default_db_path):
    from rclpy.parameter import Parameter
    rig = InProcess(default_db_path, origin_latitude=29, cache_mb=256)  # overrides: ints
    try:
        assert rig.node.get_parameter("origin_latitude").type_ == Parameter.Type.DOUBLE
        res = rig.set(origin_latitude=30)
        assert res[0].successful, res[0].reason
        p = rig.node.get_parameter("origin_latitude")
        assert p.type_ == Parameter.Type.DOUBLE and p.value == 30.0
        for name, value, says in BAD:
            if name in ("pose_topic", "current_topic"):  # read-only at run time
                continue
            res = rig.set(**{name: value})
            assert not res[0].successful and re.fullmatch(says, res[0].reason), \
                (name, res[0].reason)
        assert rig.node.get_parameter("origin_latitude").value == 30.0  # the old value kept
        assert rig.node.get_parameter("cache_mb").value == 256
    finally:
        rig.close()


def test_the_one_check_coerces_integers_for_doubles_and_names_what_is_wrong():
    assert parameter_value("origin_latitude", 67) == 67.0
    assert isinstance(parameter_value("origin_latitude", 67), float)
    assert parameter_value("cache_mb", 64) == 64
    assert parameter_value("use_sim_time", True) is True  # not ours: as given
    with pytest.raises(ConfigError, match=r"parameter cache_mb: 64\.0 is a double; it must be "
                                          r"an integer"):
        parameter_value("cache_mb", 64.0)
    with pytest.raises(ConfigError, match=r"parameter origin_latitude: True is true or false; "
                                          r"it must be a number \(double\)"):
        parameter_value("origin_latitude", True)
    with pytest.raises(ConfigError, match=r"parameter method: None is a NoneType; it must be "
                                          r"a string"):
        parameter_value("method", None)
    with pytest.raises(ConfigError, match=r"origin_latitude: -90\.0 is not in -89\.999"):
        parameter_value("origin_latitude", -90)
    assert yaml.safe_load("x: 67")["x"] == 67  # what a params file gives: an integer
