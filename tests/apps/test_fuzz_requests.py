"""Fuzzed requests (issue 14): the library's ``velocity`` with arrays of any shape and dtype,
the command line's arguments, and the node's topics, services and parameters. Property: a
valid answer or a clean refusal (an OceanCurrentError, a one-line error, success false), and
the node still answers a good request afterwards. ``make test`` runs a slice
(``OCEAN_CURRENT_FUZZ_REQUESTS``, 200 by default); ``make fuzz`` runs thousands."""

from __future__ import annotations

import contextlib
import io
import json
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ocean_current_core import CurrentDatabase, current_field
from ocean_current_core.apps.cli import main as cli_main
from ocean_current_core.errors import OceanCurrentError, OutOfDomainError
from ocean_current_core.interpolation import METHODS

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DB = os.path.join(ROOT, "data", "default_cora_synthetic.db")
N = int(os.environ.get("OCEAN_CURRENT_FUZZ_REQUESTS", "200"))
N_NODE = int(os.environ.get("OCEAN_CURRENT_FUZZ_NODE", str(N)))
SEED = int(os.environ.get("OCEAN_CURRENT_FUZZ_SEED", "20261213"))
OUT = os.environ["OCEAN_CURRENT_RELIABILITY_OUT"]  # conftest: a temporary one unless named
FIGURES: dict[str, dict] = {}

NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                    st.floats(-90, 90), st.floats(99, 150), st.floats(0, 6000),
                    st.sampled_from([0.0, -0.0, 1e300, -1e300, 5e-324, 30.0, 130.0, 10.0]))
INT64 = st.integers(-2 ** 63, 2 ** 63 - 1)  # what a ROS parameter can hold
SETTINGS = dict(deadline=None, database=None, suppress_health_check=list(HealthCheck))


def record(name: str, outcome: str) -> None:
    f = FIGURES.setdefault(name, {})
    f[outcome] = f.get(outcome, 0) + 1


@pytest.fixture(scope="module", autouse=True)
def write_figures():
    yield
    os.makedirs(OUT, exist_ok=True)
    path = os.path.join(OUT, "fuzz_requests.json")
    old = json.load(open(path)) if os.path.exists(path) else {}
    old.update(FIGURES)
    with open(path, "w") as fh:
        json.dump(old, fh, indent=1)
    print(f"\nfuzz requests: {FIGURES}")


@pytest.fixture(scope="module")
def field():
    db = CurrentDatabase(DB)
    yield current_field(db)
    db.close()


# ------------------------------------------------------------------------------ velocity
dtypes = st.sampled_from([np.float64, np.float32, np.float16, np.int64, np.int8, np.uint16,
                          np.bool_, np.complex128, np.str_, np.object_])


def arrays_of(dtype):
    if dtype in (np.float64, np.float32, np.float16):
        return hnp.arrays(dtype, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0,
                                                  max_side=4),
                          elements=st.floats(width=16 if dtype == np.float16 else 32
                                             if dtype == np.float32 else 64))
    if dtype == np.object_:
        return st.lists(st.one_of(st.none(), st.floats(), st.text(max_size=3)), max_size=4)
    return hnp.arrays(dtype, hnp.array_shapes(min_dims=0, max_dims=2, min_side=0, max_side=4))


queries = st.one_of(
    st.tuples(NUMBERS, NUMBERS, NUMBERS),
    st.tuples(dtypes.flatmap(arrays_of), dtypes.flatmap(arrays_of), dtypes.flatmap(arrays_of)),
    st.tuples(hnp.arrays(np.float64, st.integers(0, 30), elements=NUMBERS),
              hnp.arrays(np.float64, st.integers(0, 30), elements=NUMBERS), NUMBERS),
    st.tuples(st.one_of(st.booleans(), st.text(max_size=4), st.complex_numbers(),
                        st.none()), NUMBERS, NUMBERS),
)


def test_velocity_answers_or_refuses_for_any_input(field):
    @settings(max_examples=N, **SETTINGS)
    @seed(SEED)
    @given(q=queries, method=st.sampled_from(METHODS))
    def one(q, method):
        lat, lon, depth = q
        try:
            u, v = field.velocity(lat, lon, depth, method)
        except OutOfDomainError:
            record("velocity", "outside (scalar)")
            return
        except OceanCurrentError as exc:
            assert "\n" not in str(exc)
            record("velocity", "refused")
            return
        if isinstance(u, float):
            assert math.isfinite(u) and math.isfinite(v)
            record("velocity", "answered (scalar)")
            return
        shape = np.broadcast_shapes(*(np.shape(x) for x in q))
        assert u.shape == v.shape == shape and u.dtype == np.float64
        assert np.array_equal(np.isnan(u), np.isnan(v))
        assert not np.isinf(u).any()
        flat = [np.broadcast_to(np.asarray(x, dtype=np.float64), shape).ravel() for x in q]
        for k in np.nonzero(np.isfinite(u.ravel()))[0][:3]:  # the scalar path agrees
            a, b = field.velocity(*(float(f[k]) for f in flat), method)
            assert abs(a - u.ravel()[k]) < 1e-12 and abs(b - v.ravel()[k]) < 1e-12
        record("velocity", "answered (array)")
    one()


# --------------------------------------------------------------------------------- the CLI
OPTIONS = {
    "query": ["--lat", "--lon", "--depth", "--east", "--north", "--origin-lat", "--origin-lon",
              "--method", "--time", "--time-interpolation", "--geodesy", "--json", "--points"],
    "info": ["--json"], "months": ["--json"],
    "batch": ["--points", "--out", "--method", "--time", "--time-interpolation",
              "--origin-lat", "--origin-lon", "--task-points", "--quiet"],
}
VALUES = st.one_of(st.sampled_from(["30", "130", "10", "nan", "inf", "-1e400", "1e400", "",
                                    "spline", "pchip", "cubic", "2020-01", "2020-02-30",
                                    "linear", "none", "wgs84", "0", "-5", "x", "--", "é",
                                    "2020-01-15T00:00:00Z", "99999999999999999999"]),
                   st.floats().map(repr), st.text(max_size=6))


@st.composite
def argvs(draw, tmp):
    cmd = draw(st.sampled_from(sorted(OPTIONS)))
    argv = [cmd]
    if draw(st.integers(0, 9)):
        argv += ["--db", draw(st.sampled_from([DB, DB, DB, "", tmp, tmp + "/none.db"]))]
    for opt in draw(st.lists(st.sampled_from(OPTIONS[cmd]), max_size=6)):
        argv.append(opt)
        if opt in ("--json", "--quiet"):
            continue
        if opt == "--points":
            argv.append(draw(st.sampled_from([tmp + "/p.csv", tmp + "/none.csv", tmp])))
        elif opt == "--out":
            argv.append(draw(st.sampled_from([tmp + "/r.csv", tmp + "/r.txt", tmp])))
        else:
            argv.append(draw(VALUES))
    return argv


def test_the_command_line_answers_or_refuses_in_one_line(tmp_path):
    tmp = str(tmp_path)
    (tmp_path / "p.csv").write_text("lat,lon,depth\n30,130,10\n95,130,10\n")

    @settings(max_examples=N, **SETTINGS)
    @seed(SEED)
    @given(argv=argvs(tmp))
    def one(argv):
        out, err = io.StringIO(), io.StringIO()
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                rc = cli_main(argv)
            except SystemExit as exc:  # argparse: usage and one error line, status 2
                rc = exc.code
                assert rc in (0, 2), (argv, rc)
                record("cli", "usage error" if rc else "help")
                return
        assert rc in (0, 2, 3), (argv, rc, err.getvalue())
        lines = [x for x in err.getvalue().splitlines() if "error" in x]
        if rc == 2:
            assert len(lines) == 1 and lines[0].startswith("ocean-current: error: "), \
                (argv, err.getvalue())
        record("cli", {0: "answered", 2: "refused", 3: "invalid point(s)"}[rc])
    one()


# ------------------------------------------------------------------------------- the node
@pytest.mark.slow
def test_the_node_answers_or_refuses_any_request_and_stays_up(tmp_path, default_db_path):
    from geometry_msgs.msg import PoseStamped
    from rcl_interfaces.srv import SetParameters
    from ros_helpers import parameter
    from test_ros_node import Rig

    from ocean_current_msgs.srv import QueryCurrent, QueryCurrentBatch
    (tmp_path / "junk.db").write_bytes(b"not a database" * 100)
    rig = Rig(tmp_path, default_db_path)
    good = QueryCurrent.Request(latitude=29.0, longitude=117.5, depth=10.0)
    expected = rig.client.call(rig.query, good)
    assert expected.success
    calls = {"pose": 0, "point": 0, "batch": 0, "parameters": 0}
    params = st.sampled_from([
        ("method", st.one_of(st.sampled_from(METHODS), st.text(max_size=5), INT64)),
        ("time", st.one_of(st.sampled_from(["2020-01", "2020-02-15", "", "1999", "x"]),
                           st.floats())),
        ("origin_latitude", st.one_of(st.floats(), st.text(max_size=3), st.booleans())),
        ("origin_longitude", st.one_of(st.floats(-1e6, 1e6), INT64)),
        ("time_interpolation", st.sampled_from(["none", "linear", "cubic", ""])),
        ("cache_mb", st.one_of(st.integers(-5, 1 << 22), st.floats())),
        ("geodesy", st.sampled_from(["spherical", "wgs84", "flat"])),
        ("frame_id", st.sampled_from(["", "world", "x" * 300])),
        ("database", st.sampled_from(["", str(tmp_path), str(tmp_path / "none.db"),
                                      str(tmp_path / "junk.db"), "http://127.0.0.1:9/x.zarr"])),
    ]).flatmap(lambda nv: st.tuples(st.just(nv[0]), nv[1]))
    cases = st.one_of(
        st.tuples(st.just("pose"), st.lists(NUMBERS, min_size=7, max_size=7)),
        st.tuples(st.just("point"), st.tuples(NUMBERS, NUMBERS, NUMBERS,
                                              st.sampled_from(["", "2020-02", "2031", "x"]),
                                              st.sampled_from(["", "nearest", "cubic"]))),
        st.tuples(st.just("batch"), st.tuples(st.integers(0, 5), st.integers(0, 5),
                                              st.integers(0, 5), st.booleans(),
                                              st.sampled_from(["", "pchip", "x"]))),
        st.tuples(st.just("parameters"), st.lists(params, min_size=1, max_size=3)),
    )
    recent: list = []  # the cases before a failure: the node's state is theirs
    try:
        # No shrinking: a failure can be the state earlier cases left, which shrinking loses.
        @settings(max_examples=N_NODE, phases=[Phase.explicit, Phase.generate], **SETTINGS)
        @seed(SEED)
        @given(case=cases)
        def one(case):
            kind, body = case
            calls[kind] += 1
            recent.append(repr(case))
            del recent[:-2000]
            if kind == "pose":
                msg = PoseStamped()
                p, q = msg.pose.position, msg.pose.orientation
                p.x, p.y, p.z, q.x, q.y, q.z, q.w = body
                rig.pose_pub.publish(msg)
            elif kind == "point":
                lat, lon, depth, time, method = body
                r = rig.client.call(rig.query, QueryCurrent.Request(
                    latitude=lat, longitude=lon, depth=depth, time=time, method=method))
                assert r.success or r.message, r
                if r.success:
                    assert math.isfinite(r.velocity.x) and math.isfinite(r.velocity.y)
            elif kind == "batch":
                a, b, c, huge, method = body
                n = 1_000_000 if huge else None
                req = QueryCurrentBatch.Request(
                    latitude=[29.0] * (n or a), longitude=[117.5] * (n or b),
                    depth=[10.0] * (n or c), method=method)
                r = rig.client.call(rig.batch, req, timeout=120)
                assert r.success or r.message, r
                if r.success:
                    assert len(r.east) == len(r.north) == len(r.valid) == len(req.latitude)
            else:
                req = SetParameters.Request(parameters=[parameter(n, v) for n, v in body])
                results = rig.client.call(rig.set_params, req).results
                assert all(x.successful or x.reason for x in results)
                rig.set(database=default_db_path, method="spline", time="2020-01",
                        origin_latitude=29.0,
                        origin_longitude=117.5, time_interpolation="none", cache_mb=512,
                        geodesy="spherical", frame_id="world")
            again = rig.client.call(rig.query, good)  # still answers, and the same
            assert again.success and again.velocity.x == expected.velocity.x
        one()
    finally:
        FIGURES["node"] = calls
        try:
            rig.close()
        finally:
            os.makedirs(OUT, exist_ok=True)
            with open(os.path.join(OUT, "fuzz_node.log"), "w") as fh:
                fh.write("\n".join(["the last cases:", *recent, "the node's log:",
                                     rig.node.output]))
