"""The benchmark's baselines are what they claim to be (issue 10): the paper's way gives the
spline method's answers, and every side of a comparison is measured by the same protocol. And a
small slice of each benchmark of ``benchmarks/`` runs as its make target runs it (issue 22):
``python -m benchmarks.NAME`` from the checkout's root, refusing bad counts in one line."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from cli_helpers import ROOT, one_line

from benchmarks.bench_batch import estimate, make_points
from benchmarks.bench_batch import run as run_batch_bench
from ocean_current_core import CurrentDatabase, current_field
from ocean_current_core.apps.timing import measure, ocean_points, paper_query


def bench(name: str, *args: object, timeout: float = 300) -> subprocess.CompletedProcess:
    """``python -m benchmarks.NAME ARGS`` from the checkout's root, as ``make`` runs it."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", f"benchmarks.{name}", *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=timeout)


def test_the_papers_way_gives_the_spline_answer(default_db_path):
    with CurrentDatabase(default_db_path) as db:
        field = current_field(db, None)
        lat, lon, z = ocean_points(field, 300)
        sid = db.snapshot_id(field.time)
        diffs = []
        for k in range(300):
            pu, pv = paper_query(db.connection, sid, lat[k], lon[k], z[k])
            u, v = field.velocity(lat[k], lon[k], z[k], "spline")
            diffs.append(max(abs(pu - u), abs(pv - v)))
    d = np.array(diffs)
    answered = np.isfinite(d)
    # Where its range retrieval finds the corner columns, the paper's SQL + fit per query is
    # the precomputed spline to rounding (6e-17 measured); it finds them at >= 296 of 300.
    assert answered.sum() >= 296
    assert d[answered].max() < 1e-15


@pytest.mark.slow
def test_one_protocol_for_every_side(default_db_path):
    calls = []
    m = measure(lambda: calls.append(1), 7)
    assert len(calls) == 8 and m["repeats"] == 7  # one warm-up, then the timed calls
    # run() (the report's timing section) as `make bench` runs it: a small slice
    proc = bench("bench", "--db", default_db_path, "--points", 2000, "--single-points", 50,
                 "--batch-repeats", 2, "--json")
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert set(r["methods"]) == {"nearest", "trilinear", "newton", "spline", "pchip"}
    p = r["protocol"]
    assert (p["single_points"], p["batch_points"], p["batch_repeats"]) == (50, 2000, 2)
    lin, cub = r["scipy_rgi"]["linear"], r["scipy_rgi"]["cubic"]
    assert lin["points"] == cub["points"] == 2000  # the same points on every side
    assert lin["like_for_like"] and lin["compared_with"] == "trilinear"
    assert not cub["like_for_like"] and cub["compared_with"] == "spline"
    assert all("(same method)" in k or "different methods" in k or "paper" in k
               for k in r["ratios"])
    assert r["paper_baseline"]["queries"] == 50


@pytest.mark.slow  # runs the benchmark in a process of its own
def test_the_query_benchmark_refuses_an_archive_and_a_zero_count(default_db_path, tmp_path):
    arc = tmp_path / "a.zarr"
    from ocean_current_core.archive import ZarrArchive
    ZarrArchive.ingest(str(arc), [os.path.join(os.path.dirname(default_db_path),
                                               "cora_synthetic_2020-01.nc")])
    one_line(bench("bench", "--db", arc, "--points", 100), "bench runs on an SQLite database")
    for args in (("bench", "--db", default_db_path, "--points", 0),
                 ("bench_ingest", "--snapshots", 0, "--workdir", tmp_path / "b")):
        p = bench(*args)
        assert p.returncode == 2 and "must be at least 1" in p.stderr, (args, p.stderr)
        assert "Traceback" not in p.stderr
    assert not (tmp_path / "b").exists()


@pytest.mark.slow  # runs the benchmark in a process of its own
def test_the_ingest_benchmark_runs_a_small_slice(tmp_path):
    p = bench("bench_ingest", "--snapshots", 1, "--workdir", tmp_path, "--json")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["snapshots"] == 1 and r["rows_per_snapshot"] > 0
    assert r["workdir"] == str(tmp_path) and (tmp_path / "bench.db").exists()


@pytest.mark.slow  # runs the benchmark in a process of its own
def test_the_batch_benchmark_runs_a_small_slice(default_db_path, tmp_path):
    pts = make_points(str(tmp_path / "points.parquet"), default_db_path, 3000)
    r = run_batch_bench(default_db_path, pts, str(tmp_path / "result.parquet"), "trilinear", None)
    assert r["points"] == 3000 and r["workers"] == 0 and r["tasks"] >= 1
    assert not (tmp_path / "result.parquet").exists()  # written as the command does, then removed
    assert set(estimate(r, (2, 4))) == {"2", "4"}


@pytest.mark.slow  # runs the benchmark in a process of its own
def test_the_ros_benchmark_runs_a_small_slice(default_db_path):
    from ros_helpers import new_domain, ros_env
    env = dict(ros_env(new_domain()),
               PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-m", "benchmarks.bench_ros", "--db", default_db_path,
                        "--seconds", "0.5", "--rate", "100", "--calls", "20", "--batch-repeats",
                        "2", "--json"], capture_output=True, text=True, cwd=ROOT, env=env,
                       timeout=280)
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["service_round_trip_ms"]["calls"] == 20
    assert r["pose_to_current_latency_ms"]["sent"] == 20 and r["stream"]["sent"] == 50
    assert r["batch_10000_ms"]["valid"] > 0


@pytest.mark.slow  # runs the benchmark in a process of its own
def test_the_fleet_benchmark_runs_a_small_slice(default_db_path):
    from ros_helpers import new_domain, ros_env
    env = dict(ros_env(new_domain()),
               PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-m", "benchmarks.bench_ros", "--db", default_db_path,
                        "--fleet", "3", "--seconds", "0.5", "--rate", "60", "--json"],
                       capture_output=True, text=True, cwd=ROOT, env=env, timeout=280)
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["one"]["sent"] == 30 and r["fleet"]["sent"] == 30  # 1 x 60 Hz, 3 x 20 Hz
    assert r["one"]["answered"] == 30 and r["fleet"]["answered"] == 30
    assert r["fleet"]["node_rss_mb"] > 0 and r["p99_ratio"] > 0


@pytest.mark.slow  # runs the benchmark in a process of its own
def test_the_big_benchmark_imports_and_says_how_to_run_it():
    # (its slice needs the multi-GB archives of scripts/make_big_archive.py: `make bench-big`)
    p = bench("bench_big", "--help", timeout=120)
    assert p.returncode == 0, p.stderr
    assert "usage:" in p.stdout


@pytest.mark.slow  # runs the benchmark (and its file server) in processes of their own
def test_the_latency_benchmark_runs_a_small_slice(tmp_path):
    p = bench("bench_latency", tmp_path, "--delays", "0,20", "--concurrency", "8",
              "--tiles", 1, "--method", "trilinear", "--json")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert [(x["delay_ms"], x["concurrency"]) for x in r["rows"]] == [
        (0.0, "before (10, uo then vo)"), (0.0, "8"), (20.0, "before (10, uo then vo)"),
        (20.0, "8")]
    assert all(x["requests"] == 200 and x["read_s"] > 0 for x in r["rows"])  # 2 x 25 x 2 x 2
    assert r["rows"][3]["ideal_read_s"] == pytest.approx(200 / 8 * 0.020)
    p = bench("bench_latency", tmp_path, "--tiles", 0)
    assert p.returncode == 2 and "argument --tiles: 0 must be at least 1" in p.stderr, p.stderr


@pytest.mark.slow  # runs the benchmark in a process of its own
def test_the_start_benchmark_runs_a_small_slice(default_db_path):
    p = bench("bench_start", "--db", default_db_path, "--repeats", 1, "--json")
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["repeats"] == 1
    assert set(r["commands"]) == {"import numpy", "--version", "--help", "query on SQLite",
                                  "query on an archive"}
    assert r["commands"]["import numpy"]["x_numpy"] == 1.0
    assert all(m["median_s"] > 0 for m in r["commands"].values())
    p = bench("bench_start", "--repeats", 0)
    assert p.returncode == 2 and "bench-start: error: argument --repeats: 0 must be at least 1" \
        in p.stderr, p.stderr


@pytest.mark.slow  # runs the benchmark in a process of its own
def test_the_fleet_route_benchmark_crosses_tiles_of_an_archive(tmp_path):
    # bench-big's route (ten vehicles crossing tiles of the global archive), on a small
    # archive of 8 x 8-column tiles, 1 degree apart: 30 poses of 40 km cross 1-2 tiles a
    # vehicle, a row of tiles apart (600 km), every pose over water.
    from nc_factory import write_grid
    from ros_helpers import new_domain, ros_env

    from ocean_current_core.archive import ZarrArchive
    lon, lat = np.arange(-130.0, -60.0), np.arange(-5.0, 40.0)
    y, x = np.meshgrid(np.radians(lat), np.radians(lon), indexing="ij")
    u = np.broadcast_to(0.3 * np.cos(3 * y) * np.sin(2 * x), (1, 3, *y.shape))
    nc = write_grid(tmp_path / "g.nc", lon=lon, lat=lat, depth=[0.0, 50.0, 100.0], u=u,
                    v=0.5 * u)
    ZarrArchive.ingest(str(tmp_path / "g.zarr"), [str(nc)], tile=8)
    env = dict(ros_env(new_domain()),
               PYTHONPATH=os.pathsep.join([ROOT, os.environ.get("PYTHONPATH", "")]))
    p = subprocess.run([sys.executable, "-m", "benchmarks.bench_ros", "--db",
                        str(tmp_path / "g.zarr"), "--fleet", "3", "--route", "--seconds", "0.3",
                        "--route-step-m", "40000", "--route-lead-m", "100000", "--json"],
                       capture_output=True, text=True, cwd=ROOT, env=env, timeout=280)
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout)
    assert r["one"]["sent"] == 30 and r["fleet"]["sent"] == 90  # 1 x 30, 3 x 30 poses
    assert r["one"]["answered"] == 30 and r["fleet"]["answered"] == 90
    assert r["fleet"]["node_counts"]["poses_outside"] == 0
    assert r["fleet"]["tiles"]["tiles_read"] > r["one"]["tiles"]["tiles_read"] >= 2
    assert -125.0 <= r["route_lon_range"][0] < r["route_lon_range"][1] < -60.0
