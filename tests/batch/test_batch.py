"""Batch at scale (issue 12): ``ocean-current batch`` and ``float --ensemble``, in this process
and on a real dask.distributed cluster (2 worker processes on 127.0.0.1, ephemeral ports, no
dashboard), against the library's own answers."""

from __future__ import annotations

import glob
import os
import re
import signal
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from nc_factory import global_file

from ocean_current_core import CurrentDatabase, current_field
from ocean_current_core.archive import ZarrArchive
from ocean_current_core.batch import Engine, read_points, run_batch, starts
from ocean_current_core.errors import OutOfDomainError
from ocean_current_core.field import iso_from_epoch
from ocean_current_core.floatsim import FloatParameters, simulate
from ocean_current_core.interpolation import METHODS
from ocean_current_core.sources import open_source
from ocean_current_core.tiles import time_varying
from ocean_current_core.times import epoch_seconds

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DB = os.path.join(ROOT, "data", "default_cora_synthetic.db")
CLI = [sys.executable, "-m", "ocean_current_core.apps.cli"]


def cli(*args):
    # an unreachable --scheduler is given up after 3 s (dask's own setting; 30 s by default)
    env = dict(os.environ, DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT="3s")
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          timeout=300, env=env)


@pytest.fixture(scope="module")
def archive(tmp_path_factory, default_db_path):
    """The default data in an archive with small tiles (16 x 16), so that points spread over
    many tiles and many fall near tile edges."""
    d = tmp_path_factory.mktemp("batch-arc")
    files = sorted(glob.glob(os.path.join(ROOT, "data", "cora_synthetic_*.nc")))
    ZarrArchive.ingest(str(d / "a.zarr"), files, tile=16)
    return str(d / "a.zarr")


@pytest.fixture(scope="module")
def cluster():
    """A real 2-worker LocalCluster on loopback (what `--scheduler` connects to), stopped at the
    end of the module."""
    import logging

    from distributed import LocalCluster

    from ocean_current_core.batch.engine import LOOPBACK_CLUSTER
    c = LocalCluster(**LOOPBACK_CLUSTER, n_workers=2, silence_logs=logging.ERROR)
    yield c
    c.close()


def scattered(n, seed=3, outside=0.08):
    """Points over the default grid (9.5 S..51.5 N, 99.5..149.5 E, 0..5500 m), some beyond it."""
    rng = np.random.default_rng(seed)
    lat = rng.uniform(-9.5, 51.5, n)
    lon = rng.uniform(99.5, 149.5, n)
    depth = rng.uniform(0, 3000, n)
    k = rng.random(n) < outside
    lat[k] += rng.choice([-15.0, 15.0], k.sum())
    k = rng.random(n) < outside / 2
    lon[k] += 60.0
    depth[rng.random(n) < outside / 2] = 6000.0
    return lat, lon, depth


def write_points(path, **cols):
    table = pa.table(cols)
    if str(path).endswith(".csv"):
        pacsv.write_csv(table, str(path))
    else:
        pq.write_table(table, str(path))
    return str(path)


def read_result(path):
    t = pq.read_table(path) if str(path).endswith((".parquet", ".pq")) else \
        pacsv.read_csv(str(path))
    u = np.array([np.nan if x is None else x for x in t["u"].to_pylist()])
    v = np.array([np.nan if x is None else x for x in t["v"].to_pylist()])
    return t, u, v


def library(path, lat, lon, depth, method, time=None, mode="none"):
    with open_source(path) as src:
        return current_field(src, time, time_interpolation=mode).velocity(lat, lon, depth, method)


def without_value(message):
    """A reason with the point's own value taken out: what the batch writes."""
    message = re.sub(r"^(latitude|longitude|depth) (\S+ (m )?)?is ", r"\1 ", message)
    return re.sub(r"around \(\S+, \S+\) at \S+ m", "around the point at its depth", message)


# ------------------------------------------------------------------------------- answers
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("store", ["sqlite", "archive"])
def test_batch_answers_are_the_librarys(store, method, archive, tmp_path):
    path = DB if store == "sqlite" else archive
    lat, lon, depth = scattered(6000)
    pts = write_points(tmp_path / "p.parquet", lat=lat, lon=lon, depth=depth)
    with open_source(path) as src:
        res = run_batch(src, read_points(pts), method, task_points=700)
    u, v = library(path, lat, lon, depth, method)
    assert np.array_equal(np.isnan(res.u), np.isnan(u))
    np.testing.assert_allclose(res.u, u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.v, v, rtol=0, atol=1e-12)
    assert res.stats["tasks"] > (40 if store == "archive" else 8)
    invalid = np.nonzero(~res.valid)[0]
    assert invalid.size > 400 and np.array_equal(res.reason_code >= 0, ~res.valid)
    # each reason is the scalar query's, without the point's own value (the row has it)
    with open_source(path) as src:
        field = current_field(src)
        kinds = set()
        for k in invalid[::7]:
            try:
                field.velocity(float(lat[k]), float(lon[k]), float(depth[k]), method)
                raise AssertionError(f"point {k} has a value in the scalar query")
            except OutOfDomainError as exc:
                assert without_value(res.reason(int(k))) == without_value(str(exc))
                kinds.add(without_value(str(exc)).split(" (")[0])
    assert len(kinds) >= 4, kinds  # outside in lat and lon, below the deepest level, no data


@pytest.mark.parametrize("timed", [False, True])
def test_the_plan_located_block_by_block_is_the_plan_located_at_once(archive, timed,
                                                                     monkeypatch, tmp_path):
    """The plan locates its points a block at a time; blocks of 97 points give the tasks
    (tiles, points, weights, in order) and the outside reasons of one block for all: with a
    time column (a snapshot's points gathered from several instants, each with its weight)
    and without (two snapshots blended, every point in each)."""
    from ocean_current_core.batch import run as run_module
    lat, lon, depth = scattered(5000, seed=11)
    with open_source(DB) as src:
        times = src.times()
    cols = dict(lat=lat, lon=lon, depth=depth)
    if timed:
        e0, e1 = epoch_seconds(times[0]), epoch_seconds(times[-1])
        instants = [iso_from_epoch(e0 + f * (e1 - e0)) for f in (0.0, 0.3, 0.61, 1.0)]
        cols["time"] = [instants[k % 4] for k in range(lat.size)]
    pts = read_points(write_points(tmp_path / "p.csv", **cols))
    when = None if timed else iso_from_epoch(0.4 * epoch_seconds(times[0]) +
                                             0.6 * epoch_seconds(times[1]))

    def planned(block):
        monkeypatch.setattr(run_module, "PLAN_BLOCK", block)
        with open_source(archive) as src:
            return run_module.plan(src, pts, "trilinear", when, "linear", task_points=300)

    whole, blocks = planned(10**9), planned(97)
    assert len(whole[0]) == len(blocks[0]) > 20
    for a, b in zip(*(x[0] for x in (whole, blocks))):
        assert (a.time, a.tile, a.last, a.tile_points) == (b.time, b.tile, b.last, b.tile_points)
        for name in ("index", "lat", "lon", "depth", "weight"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(whole[1].code, blocks[1].code) and whole[1].texts == blocks[1].texts
    assert (whole[1].code >= 0).sum() > 200
    assert len({t.time for t in whole[0]}) >= 2


@pytest.mark.slow
def test_a_time_column_blends_each_point_at_its_own_instant(archive, tmp_path):
    lat, lon, depth = scattered(3000, seed=5)
    with open_source(DB) as src:
        times = src.times()
    e0, e1 = epoch_seconds(times[0]), epoch_seconds(times[-1])
    instants = [iso_from_epoch(e0 + f * (e1 - e0)) for f in (0.0, 0.13, 0.5, 0.77, 1.0)]
    which = np.arange(lat.size) % len(instants)
    t = np.array(instants, dtype=object)[which]
    pts = write_points(tmp_path / "p.csv", lat=lat, lon=lon, depth=depth, time=t.tolist())
    for path in (DB, archive):
        with open_source(path) as src:
            res = run_batch(src, read_points(pts), "pchip", time_interpolation="linear")
        for k, inst in enumerate(instants):
            sel = which == k
            u, v = library(path, lat[sel], lon[sel], depth[sel], "pchip", inst, "linear")
            np.testing.assert_allclose(res.u[sel], u, rtol=0, atol=1e-12)
            np.testing.assert_allclose(res.v[sel], v, rtol=0, atol=1e-12)
            assert np.array_equal(np.isnan(res.u[sel]), np.isnan(u))


def test_a_finished_tile_leaves_the_budget_before_the_chunks_the_next_tiles_share(archive,
                                                                                 tmp_path):
    from ocean_current_core.batch import plan
    from ocean_current_core.batch.tasks import close_all
    from ocean_current_core.interpolation import Method
    from ocean_current_core.memory import default_budget
    lat, lon, depth = scattered(4000, seed=11)
    pts = read_points(write_points(tmp_path / "p.csv", lat=lat, lon=lon, depth=depth))
    with open_source(archive) as src:
        tasks, _ = plan(src, pts, Method.SPLINE, task_points=40)
        for a, b in zip(tasks, tasks[1:] + [None]):  # the last task of each tile says so
            assert a.last == (b is None or (b.time, b.tile) != (a.time, a.tile))
        assert sum(t.last for t in tasks) < len(tasks)  # tiles of several tasks among them
        close_all()
        budget = default_budget()
        budget.discard(lambda k: True)
        res = run_batch(src, pts, Method.SPLINE, task_points=40, read_ahead=False)
    assert np.isfinite(res.u).any()
    keys = budget.keys()
    tiles = [k for k in keys if k[0] == "tile"]
    chunks = [k for k in keys if k[0] == "archive chunk"]
    assert tiles and chunks
    # every tile was demoted after its last task: all of them ahead of every kept chunk in
    # the order of eviction
    assert set(keys[:len(tiles)]) == set(tiles)


def test_a_global_archive_is_batched_across_its_seam(tmp_path):
    nc = global_file(tmp_path)
    ZarrArchive.ingest(str(tmp_path / "g.zarr"), [str(nc)], tile=3)
    rng = np.random.default_rng(2)
    q_lat, q_lon = rng.uniform(-10, 20, 4000), rng.uniform(-180, 540, 4000)
    q_z = rng.uniform(0, 200, 4000)
    pts = write_points(tmp_path / "p.parquet", lat=q_lat, lon=q_lon, depth=q_z)
    with CurrentDatabase(tmp_path / "g.db", create=True) as db:
        db.ingest([str(nc)])
        uw, vw = current_field(db).velocity(q_lat, q_lon, q_z, "spline")
    with open_source(str(tmp_path / "g.zarr")) as src:
        res = run_batch(src, read_points(pts), "spline", task_points=100)
    np.testing.assert_allclose(res.u, uw, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.v, vw, rtol=0, atol=1e-12)
    assert np.isfinite(res.u).all()


# -------------------------------------------------------------------- the command, on dask
@pytest.mark.slow
def test_the_command_on_a_two_worker_cluster_keeps_order_and_marks_invalid(cluster, tmp_path):
    lat, lon, depth = scattered(20000, seed=7)
    pts = write_points(tmp_path / "p.parquet", lat=lat, lon=lon, depth=depth,
                       id=np.arange(lat.size) * 7 % 20000)
    r = cli("batch", "--db", DB, "--points", pts, "--out", tmp_path / "r.parquet",
            "--method", "newton", "--scheduler", cluster.scheduler_address,
            "--task-points", 1500, "--quiet")
    assert r.returncode == 0, r.stderr
    assert "on the cluster at tcp://127.0.0.1:" in r.stdout
    t, u, v = read_result(tmp_path / "r.parquet")
    assert t.column_names == ["lat", "lon", "depth", "id", "u", "v", "valid", "reason"]
    assert t["id"].to_pylist() == (np.arange(lat.size) * 7 % 20000).tolist()
    ul, vl = library(DB, lat, lon, depth, "newton")
    np.testing.assert_allclose(u, ul, rtol=0, atol=1e-12)
    np.testing.assert_allclose(v, vl, rtol=0, atol=1e-12)
    valid = np.array(t["valid"].to_pylist())
    reason = t["reason"].to_pylist()
    assert np.array_equal(valid, np.isfinite(ul))
    assert all((r is None) == ok for r, ok in zip(reason, valid))
    outside = np.nonzero(((lat < -9.5) | (lat > 51.5)) & (lon <= 149.5))[0]
    assert outside.size and all(reason[k].startswith("latitude outside the data (")
                                for k in outside)
    east = np.nonzero(lon > 149.5)[0]
    assert east.size and all(reason[k] == "longitude outside the data (east bound 149.5)"
                             for k in east)
    assert pq.read_metadata(tmp_path / "r.parquet").metadata[b"ocean_current.engine"] == \
        b"dask.distributed"


@pytest.mark.slow
def test_workers_start_a_local_cluster_on_loopback_only(tmp_path):
    """`--workers 2` starts its own cluster: every socket it listens on is on 127.0.0.1 at an
    ephemeral port, and it is gone when the command ends."""
    import threading
    import time

    import psutil
    lat, lon, depth = scattered(60000, seed=8)
    pts = write_points(tmp_path / "p.csv", lat=lat, lon=lon, depth=depth)
    proc = subprocess.Popen([*CLI, "batch", "--db", DB, "--points", pts, "--out",
                             str(tmp_path / "r.csv"), "--workers", "2", "--method", "spline",
                             "--task-points", "500", "--quiet"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen: set = set()
    pids: set = set()  # (pid, start time): a pid alone may be another's by the end (32768)

    def watch():
        while proc.poll() is None:
            try:
                family = [psutil.Process(proc.pid)] + psutil.Process(proc.pid).children(True)
                for p in family:
                    pids.add((p.pid, p.create_time()))
                    for c in p.net_connections(kind="inet"):
                        if c.status == psutil.CONN_LISTEN:
                            seen.add((c.laddr.ip, c.laddr.port))
            except psutil.Error:
                pass
            time.sleep(0.05)
    w = threading.Thread(target=watch)
    w.start()
    out, err = proc.communicate(timeout=300)
    w.join()
    assert proc.returncode == 0, err
    assert "2 local worker(s)" in out
    assert len(seen) >= 3, seen  # scheduler, 2 workers (and their nannies)
    assert {ip for ip, _ in seen} == {"127.0.0.1"}, seen
    assert 8787 not in {port for _, port in seen}, seen  # dask's fixed HTTP port: ephemeral

    def alive(pid: int, started: float) -> bool:
        """The very process (not a later one given its pid), and not a zombie."""
        try:
            q = psutil.Process(pid)
            return q.create_time() == started and q.status() != psutil.STATUS_ZOMBIE
        except psutil.Error:
            return False
    # Gone with the command: a worker still exiting is waited for (bounded), one still
    # running after that outlived it.
    end = time.monotonic() + 30
    while any(alive(*p) for p in pids if p[0] != proc.pid) and time.monotonic() < end:
        time.sleep(0.1)
    assert not any(alive(*p) for p in pids if p[0] != proc.pid), "a worker outlived the command"
    _, u, _ = read_result(tmp_path / "r.csv")
    np.testing.assert_allclose(u, library(DB, lat, lon, depth, "spline")[0], rtol=0,
                               atol=1e-12)


@pytest.mark.slow
def test_a_worker_killed_mid_run_is_survived_with_the_same_result(cluster, archive, tmp_path):
    lat, lon, depth = scattered(40000, seed=9)
    pts = read_points(write_points(tmp_path / "p.parquet", lat=lat, lon=lon, depth=depth))
    killed = {}
    with Engine(scheduler=cluster.scheduler_address) as eng:
        before = eng.worker_pids()

        def kill_one(res):
            if not killed:
                victim = next(p for p in before.values() if p != res.pid)
                os.kill(victim, signal.SIGKILL)
                killed["pid"] = victim
                killed["done_then"] = 1
            else:
                killed["done_then"] += 1
        with open_source(archive) as src:
            res = run_batch(src, pts, "spline", engine=eng, task_points=300,
                            on_result=kill_one)
        after = eng.worker_pids()
    assert killed["pid"] not in after.values()        # that worker died (its nanny restarted it)
    assert res.stats["tasks"] > killed["done_then"] - 1 > 10  # it died with most work to do
    u, v = library(archive, lat, lon, depth, "spline")
    np.testing.assert_allclose(res.u, u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.v, v, rtol=0, atol=1e-12)


# ------------------------------------------------------------------------- input, refusals
@pytest.mark.slow
@pytest.mark.parametrize("ext", [".parquet", ".csv"])
def test_an_empty_input_gives_an_empty_output(ext, tmp_path):
    pts = tmp_path / f"p{ext}"
    if ext == ".csv":
        pts.write_text("lat,lon,depth\n")
    else:
        write_points(pts, lat=pa.array([], pa.float64()), lon=pa.array([], pa.float64()),
                     depth=pa.array([], pa.float64()))
    r = cli("batch", "--db", DB, "--points", pts, "--out", tmp_path / f"r{ext}")
    assert r.returncode == 0, r.stderr
    assert "has no points" in r.stderr
    t, u, _ = read_result(tmp_path / f"r{ext}")
    assert t.num_rows == 0 and {"u", "v", "valid", "reason"} <= set(t.column_names)


BAD = {
    "missing column": ("lat,lon\n10,120\n", "column(s) depth missing"),
    "NaN": ("lat,lon,depth\n10,120,5\n11,121,NaN\n", "column 'depth' is nan in row 2"),
    "inf": ("lat,lon,depth\n10,inf,5\n", "column 'lon' is inf in row 1"),
    "text": ("lat,lon,depth\n10,120,5\nten,121,6\n", "column 'lat' holds string, not numbers"),
    "empty value": ("lat,lon,depth\n10,120,5\n11,,6\n", "column 'lon' is empty in row 2"),
    "bad time": ("lat,lon,depth,time\n10,120,5,2020-01-15\n11,121,6,yesterday\n",
                 "row 2: time 'yesterday'"),
    "time beyond the data": ("lat,lon,depth,time\n10,120,5,2031-01-01T00:00:00Z\n",
                             "row 1: time '2031-01-01T00:00:00Z'"),
    "output columns": ("lat,lon,depth,u\n10,120,5,1\n", "which the output writes"),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(BAD))
def test_a_malformed_input_is_refused_in_one_line_and_nothing_is_written(case, tmp_path):
    text, expected = BAD[case]
    pts = tmp_path / "p.csv"
    pts.write_text(text)
    mode = ["--time-interpolation", "linear"] if "time" in case else []
    r = cli("batch", "--db", DB, "--points", pts, "--out", tmp_path / "r.parquet", *mode)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ocean-current: error: "), r.stderr
    assert expected in lines[0], lines[0]
    assert str(pts) in lines[0]
    assert not os.path.exists(tmp_path / "r.parquet")
    assert os.listdir(tmp_path) == ["p.csv"]


@pytest.mark.slow
def test_a_parquet_of_the_wrong_types_is_refused(tmp_path):
    pts = write_points(tmp_path / "p.parquet", lat=["10"], lon=[120.0], depth=[5.0])
    r = cli("batch", "--db", DB, "--points", pts, "--out", tmp_path / "r.parquet")
    assert r.returncode == 2 and "column 'lat' holds string, not numbers" in r.stderr
    pts = write_points(tmp_path / "q.parquet", lat=[10.0], lon=[120.0], depth=[5.0],
                       time=pa.array([0], pa.timestamp("s")))
    r = cli("batch", "--db", DB, "--points", pts, "--out", tmp_path / "r.parquet")
    assert r.returncode == 2 and "timestamp without a time zone" in r.stderr
    (tmp_path / "junk.parquet").write_bytes(b"PAR1 not really")
    r = cli("batch", "--db", DB, "--points", tmp_path / "junk.parquet", "--out",
            tmp_path / "r.parquet")
    assert r.returncode == 2 and "not a readable parquet table" in r.stderr


@pytest.mark.slow
def test_options_that_cannot_work_together_are_refused(tmp_path, cluster):
    pts = write_points(tmp_path / "p.csv", lat=[10.0], lon=[120.0], depth=[5.0],
                       time=["2020-01-15"])
    out = tmp_path / "r.csv"
    cases = [
        (["--workers", 2, "--scheduler", cluster.scheduler_address], "not both"),
        (["--time", "2020-02"], "--time would be ignored"),
        (["--origin-lat", 10, "--origin-lon", 120], "would be ignored"),
        (["--out", pts], "is the --points file"),
        (["--out", tmp_path / "r.txt"], "expected a .parquet, .pq or .csv"),
        (["--scheduler", "tcp://127.0.0.1:9"], "cannot connect"),
        (["--task-points", 0], "at least 1"),
        (["--method", "cubic"], "cubic"),
    ]
    for extra, expected in cases:
        args = ["batch", "--db", DB, "--points", pts, "--out", out, *extra]
        if "--out" in map(str, extra):
            args = ["batch", "--db", DB, "--points", pts, *extra]
        r = cli(*args)
        assert r.returncode == 2, (extra, r.stderr)
        assert expected in r.stderr and len(r.stderr.strip().splitlines()) == 1, (extra, r.stderr)
        assert not out.exists()
    east = write_points(tmp_path / "e.csv", east=[100.0], north=[0.0], depth=[5.0])
    r = cli("batch", "--db", DB, "--points", east, "--out", out)
    assert r.returncode == 2 and "need --origin-lat and --origin-lon" in r.stderr


@pytest.mark.slow
def test_every_point_invalid_exits_3_and_east_north_are_offsets(tmp_path):
    pts = write_points(tmp_path / "e.csv", east=[0.0, 1000.0], north=[0.0, 500.0],
                       depth=[9000.0, 9000.0])
    r = cli("batch", "--db", DB, "--points", pts, "--out", tmp_path / "r.csv",
            "--origin-lat", 20, "--origin-lon", 130)
    assert r.returncode == 3, r.stderr
    assert "every point is invalid (2 of 2); first: depth below the deepest level 5500.0 m" \
        in r.stderr
    t, _, _ = read_result(tmp_path / "r.csv")
    assert t.column_names[:5] == ["east", "north", "depth", "lat", "lon"]
    assert t["lat"][0].as_py() == 20.0 and t["lon"][1].as_py() > 130.0


@pytest.mark.slow
def test_the_single_process_path_imports_no_dask(tmp_path):
    lat, lon, depth = scattered(100)
    pts = write_points(tmp_path / "p.parquet", lat=lat, lon=lon, depth=depth)
    code = ("import sys; from ocean_current_core.apps.cli import main; "
            f"rc = main(['batch', '--db', {DB!r}, '--points', {pts!r}, '--out', "
            f"{str(tmp_path / 'r.parquet')!r}]); "
            "assert rc == 0; bad = [m for m in sys.modules if m.split('.')[0] in "
            "('dask', 'distributed')]; assert not bad, bad; print('ok')")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr


# ------------------------------------------------------------------------------- ensemble
@pytest.mark.slow
def test_an_ensemble_on_the_cluster_is_each_members_own_float(cluster, tmp_path):
    n, spread = 5, 3000.0
    r = cli("float", "--db", DB, "--origin-lat", 20, "--origin-lon", 130, "--cycles", 1,
            "--ensemble", n, "--spread-m", spread, "--seed", 4, "--methods", "trilinear",
            "--scheduler", cluster.scheduler_address, "--out", tmp_path / "ens")
    assert r.returncode == 0, r.stderr
    table = pq.read_table(tmp_path / "ens" / "ensemble.parquet")
    import json
    summary = json.load(open(tmp_path / "ens" / "ensemble_summary.json"))
    assert summary["engine"] == "dask.distributed" and summary["members"] == n
    _, _, lat, lon = starts((20.0, 130.0), n, spread, 4)
    with open_source(DB) as src:
        start = src.times()[0]
        for k in range(n):
            cur = time_varying(src, "linear", start)
            traj = simulate(cur, FloatParameters(), (float(lat[k]), float(lon[k])),
                            epoch_seconds(start), 1, "trilinear")
            mine = table.filter(pa.compute.equal(table["member"], k))
            assert mine.num_rows == len(traj.rows)
            assert mine["lat"].to_pylist() == [row[1] for row in traj.rows]
            assert mine["lon"].to_pylist() == [row[2] for row in traj.rows]
            assert mine["depth_m"].to_pylist() == [row[5] for row in traj.rows]
    first = summary["cycles_spread"][0]
    assert first["members"] == n and first["rms_distance_m"] > 0.2 * spread
    assert summary["start_spread"]["rms_distance_m"] > 0.2 * spread


@pytest.mark.slow
def test_ensemble_starts_are_seeded_and_refusals(tmp_path):
    a = starts((20.0, 130.0), 1000, 500.0, 1)
    b = starts((20.0, 130.0), 1000, 500.0, 1)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert 470 < np.std(a[0]) < 530 and 470 < np.std(a[1]) < 530
    assert np.array_equal(starts((20.0, 130.0), 10, 500.0, 1)[0], a[0][:10])
    base = ["float", "--db", DB, "--origin-lat", 20, "--origin-lon", 130, "--out",
            tmp_path / "x"]
    for extra, expected in [
        (["--ensemble", 3], "needs --spread-m"),
        (["--ensemble", 3, "--spread-m", 10, "--methods", "spline,pchip"], "one method"),
        (["--ensemble", 3, "--spread-m", -1], "--spread-m must be"),
        (["--spread-m", 10], "--spread-m go(es) with --ensemble"),
        (["--workers", 2], "--workers go(es) with --ensemble"),
    ]:
        r = cli(*base, *extra)
        assert r.returncode == 2 and expected in r.stderr, (extra, r.stderr)
        assert not os.path.exists(tmp_path / "x")
