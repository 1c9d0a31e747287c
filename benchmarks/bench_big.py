"""``make bench-big``: the node on the SYNTHETIC global 1/12 degree, 50-level archives (made by
scripts/make_big_archive.py), in the project's layout and in the CMEMS geoChunked layout, on
local disk and over loopback HTTP, side by side; and ingest into the archive against the SQLite
store. Every process discovers on localhost only; the HTTP server listens on 127.0.0.1 at an
ephemeral port and is stopped at the end. Bounded: a fixed number of poses and calls.

Reads that hide latency (issue 23): the geoChunked vehicle route again over a file server that
answers every request 50 ms late (``--delay-ms``; a process of its own, started and stopped
here), prefetch on; and the cold-tile table of ``benchmarks.bench_latency`` (0, 50, 100 ms).

usage: python -m benchmarks.bench_big OUT_DIR [--poses 2000] [--delay-ms 50] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from std_msgs.msg import String

from ocean_current_msgs.srv import QueryCurrent

from benchmarks.common import SCRIPTS
from benchmarks.ros_client import client_node, percentile

ORIGIN = (5.0, -125.0)          # the track runs east along 5 N from 125 W (open water)
STEP_M = 6000.0                 # per pose: 2000 poses cross 108 degrees, 20 tiles of 64 columns


def _rss(pid: int) -> dict:
    out = {}
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith(("VmRSS", "VmHWM")):
                out[line.split(":")[0]] = int(line.split()[1]) * 1024
    return out


def run_node(location: str, lead_m: float, poses: int, domain: int) -> dict:
    """One store: cold start, a 100 Hz vehicle across 20 tiles, point calls, memory."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain))
    exe = os.path.join(os.path.dirname(sys.executable), "current_node")
    started = time.monotonic()
    proc = subprocess.Popen([exe, "--ros-args", "-p", f"database:={location}", "-p",
                             "method:=spline", "-p", f"origin_latitude:={ORIGIN[0]}", "-p",
                             f"origin_longitude:={ORIGIN[1]}", "-p", "tile_wait_s:=10.0", "-p",
                             f"prefetch_lead_m:={lead_m}"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    res: dict = {"database": location, "prefetch_lead_m": lead_m}
    with client_node("bench_big_client", domain, proc, stop_timeout_s=30) as node:
        cli = node.create_client(QueryCurrent, "/query_current")
        if not cli.wait_for_service(timeout_sec=120):
            raise RuntimeError("the node did not come up in 120 s")
        res["process_start_to_service_s"] = time.monotonic() - started
        arrivals: list[tuple[int, int]] = []
        lock = threading.Lock()

        def on_current(msg: TwistStamped) -> None:
            with lock:
                arrivals.append((msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec,
                                 time.time_ns()))
        node.create_subscription(TwistStamped, "/current_velocity", on_current, 10000)
        status: list[dict] = []
        node.create_subscription(String, "/ocean_current/status",
                                 lambda m: status.append(json.loads(m.data)), 10)
        pub = node.create_publisher(PoseStamped, "/pose", 1000)
        end = time.monotonic() + 30
        while (pub.get_subscription_count() == 0 or
               node.count_publishers("/current_velocity") == 0) and time.monotonic() < end:
            time.sleep(0.01)

        def pose(k: int) -> None:
            m = PoseStamped()
            now = time.time_ns()
            m.header.stamp.sec, m.header.stamp.nanosec = now // 1_000_000_000, now % 1_000_000_000
            m.pose.position.x, m.pose.position.z = STEP_M * k, -20.0
            m.pose.orientation.w = 1.0
            pub.publish(m)
        # Cold: the first pose until the first current (the first tile read and precomputed).
        t0 = time.monotonic()
        end = t0 + 60
        while not arrivals and time.monotonic() < end:
            pose(0)
            time.sleep(0.05)
        if not arrivals:
            raise RuntimeError("no current for the first pose in 60 s")
        res["first_pose_to_first_current_s"] = time.monotonic() - t0
        res["process_start_to_first_current_s"] = time.monotonic() - started
        time.sleep(0.5)
        with lock:
            arrivals.clear()
        # The vehicle: 100 Hz, east across 20 tiles (time compressed).
        sent = 0
        start = time.monotonic()
        for k in range(poses):
            pose(k)
            sent += 1
            ahead = start + (k + 1) / 100.0 - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)
        end = time.monotonic() + 30
        while time.monotonic() < end:
            st = status[-1] if status else {}
            if st.get("poses_received", 0) >= sent and len(arrivals) >= \
                    st.get("currents_published", 0) - 0:
                break
            time.sleep(0.2)
        time.sleep(1.5)
        lat_ms = [(r - s) / 1e6 for s, r in arrivals]
        st = status[-1] if status else {}
        res["stream"] = {"poses": sent, "answered": len(arrivals),
                         "latency_ms_p50": percentile(lat_ms, 50),
                         "latency_ms_p99": percentile(lat_ms, 99),
                         "latency_ms_max": max(lat_ms) if lat_ms else float("nan"),
                         "outside_the_data": st.get("poses_outside"),
                         "tile_not_ready": st.get("poses_tile_not_ready"),
                         "tiles": st.get("tiles"), "prefetch": st.get("prefetch")}
        # Point service: a cold tile (far from the track), then the same point warm.
        def call(lat: float, lon: float) -> tuple[float, bool]:
            done = threading.Event()
            t = time.perf_counter()
            fut = cli.call_async(QueryCurrent.Request(latitude=lat, longitude=lon, depth=20.0))
            fut.add_done_callback(lambda _f: done.set())
            if not done.wait(60):
                raise RuntimeError("no answer in 60 s")
            return time.perf_counter() - t, fut.result().success
        cold = [call(-40.0 + 3.0 * k, 20.0 + 6.0 * k)[0] for k in range(10)]
        warm = [call(-40.0, 20.0)[0] for _ in range(200)]
        res["point_service_ms"] = {"cold_tile_median": 1e3 * statistics.median(cold),
                                   "warm_median": 1e3 * statistics.median(warm),
                                   "warm_p99": 1e3 * percentile(warm, 99)}
        res["node_memory_bytes"] = _rss(proc.pid)
    return res


def ingest_rates(work: str) -> dict:
    """Cells per second into the archive and into the SQLite store, the same regional file
    (240 x 240 columns x 50 levels of the synthetic field), and the bytes a node needs per cell
    to serve it from the SQLite store (its whole snapshot and spline tables)."""
    import netCDF4
    sys.path.insert(0, SCRIPTS)
    import make_big_archive as big

    from ocean_current_core import CurrentDatabase, current_field
    from ocean_current_core.archive import ZarrArchive
    lat, lon = big.LAT[1000:1240], big.LON[400:640]
    u, v = big.field(0, lat, lon, big.DEPTH)
    path = os.path.join(work, "box.nc")
    with netCDF4.Dataset(path, "w") as ds:
        for name, values in (("lon", lon), ("lat", lat), ("depth", big.DEPTH)):
            ds.createDimension(name, values.size)
            var = ds.createVariable(name, "f8", (name,))
            var.units = {"lon": "degrees_east", "lat": "degrees_north", "depth": "m"}[name]
            var[:] = values
        ds.createDimension("time", 1)
        t = ds.createVariable("time", "f8", ("time",))
        t.units = "days since 2024-01-01"
        t[:] = [0.0]
        for name, data in (("u", u), ("v", v)):
            var = ds.createVariable(name, "f4", ("time", "depth", "lat", "lon"), zlib=True,
                                    fill_value=np.float32(9.969209968386869e36))
            var.units = "m s-1"
            var[0] = np.where(np.isfinite(data), data, 9.969209968386869e36)
    cells = u.size
    out = {"cells": cells}
    t0 = time.perf_counter()
    ZarrArchive.ingest(os.path.join(work, "box.zarr"), [path])
    out["archive_cells_per_s"] = cells / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    with CurrentDatabase(os.path.join(work, "box.db"), create=True) as db:
        db.ingest([path])
    out["sqlite_cells_per_s"] = cells / (time.perf_counter() - t0)
    with CurrentDatabase(os.path.join(work, "box.db")) as db:
        f = current_field(db)
        f.prepare("spline")
        snap = f.snapshots[0]
        interp = f.interpolators("spline")[0][1]
        out["sqlite_serving_bytes_per_cell"] = (snap.nbytes + interp.nbytes) / cells
    return out


SERVE = r"""
import functools, http.server, sys
class Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass
server = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                         functools.partial(Quiet, directory=sys.argv[1]))
print(server.server_address[1], flush=True)
server.serve_forever()
"""


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out")
    p.add_argument("--poses", type=int, default=2000)
    p.add_argument("--delay-ms", type=float, default=50.0,
                   help="the delaying server's delay for the latency run (default: 50)")
    p.add_argument("--only-latency", action="store_true",
                   help="only the runs over the delaying server and the cold-tile table")
    p.add_argument("--cold-tiles", type=int, default=3,
                   help="cold tiles per case of the cold-tile table (0: no table)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args()
    from benchmarks import bench_latency
    # The file server in a process of its own, as a remote server would be (in this process
    # it would share the load generator's interpreter).
    server = subprocess.Popen([sys.executable, "-c", SERVE, a.out], stdout=subprocess.PIPE,
                              text=True)
    url = f"http://127.0.0.1:{int(server.stdout.readline())}"
    runs = [("own", "local", os.path.join(a.out, "own.zarr"), 600_000.0),
            ("own", "local", os.path.join(a.out, "own.zarr"), 0.0),
            ("geoChunked", "local", os.path.join(a.out, "geo.zarr"), 600_000.0),
            ("geoChunked", "local", os.path.join(a.out, "geo.zarr"), 0.0),
            ("own", "http", f"{url}/own.zarr", 600_000.0),
            ("geoChunked", "http", f"{url}/geo.zarr", 600_000.0)]
    if a.only_latency:
        runs = []
    results = []
    domain = int(os.environ.get("ROS_DOMAIN_ID", "57"))
    rates: dict = {}
    try:
        for k, (layout, where, location, lead) in enumerate(runs):
            print(f"[{k + 1}/{len(runs)}] {layout} {where}, prefetch lead {lead / 1e3:g} km",
                  file=sys.stderr, flush=True)
            r = run_node(location, lead, a.poses, domain)
            r.update(layout=layout, where=where)
            results.append(r)
        # The same route over a server answering every request late (issue 23).
        with bench_latency.delaying_server(a.out, a.delay_ms) as slow:
            where = f"http+{a.delay_ms:g}ms"
            print(f"[latency] geoChunked {where}, prefetch lead 600 km", file=sys.stderr,
                  flush=True)
            r = run_node(f"{slow}/geo.zarr", 600_000.0, a.poses, domain)
            r.update(layout="geoChunked", where=where)
            results.append(r)
        if not a.only_latency:
            with tempfile.TemporaryDirectory() as work:
                rates = ingest_rates(work)
    finally:
        server.terminate()
        server.wait(timeout=30)
    print("[latency] cold tiles over the delaying server", file=sys.stderr, flush=True)
    cold = bench_latency.run(a.out, [0.0, 50.0, 100.0], [1, 32], a.cold_tiles, "spline") \
        if a.cold_tiles > 0 else {"rows": []}
    if a.json:
        print(json.dumps({"runs": results, "ingest": rates, "cold_tiles": cold}, indent=2))
        return 0
    print(f"{'layout':11s} {'where':6s} {'lead':>6s} {'RSS peak':>9s} {'start->1st':>10s} "
          f"{'pose->1st':>9s} {'p50 ms':>7s} {'p99 ms':>7s} {'max ms':>7s} {'answered':>10s} "
          f"{'pt cold':>8s} {'pt warm':>8s}")
    for r in results:
        s = r["stream"]
        print(f"{r['layout']:11s} {r['where']:6s} {r['prefetch_lead_m'] / 1e3:5.0f}k "
              f"{r['node_memory_bytes']['VmHWM'] / 2**20:7.0f}MB "
              f"{r['process_start_to_first_current_s']:9.2f}s "
              f"{r['first_pose_to_first_current_s']:8.2f}s {s['latency_ms_p50']:7.2f} "
              f"{s['latency_ms_p99']:7.1f} {s['latency_ms_max']:7.0f} "
              f"{s['answered']:>5d}/{s['poses']:<4d} "
              f"{r['point_service_ms']['cold_tile_median']:6.0f}ms "
              f"{r['point_service_ms']['warm_median']:6.2f}ms")
        print(f"{'':19s} outside {s['outside_the_data']}, tile not ready {s['tile_not_ready']}, "
              f"tiles {s['tiles']}, prefetch {s['prefetch']}")
    if rates:
        print(f"ingest, {rates['cells']} cells: archive {rates['archive_cells_per_s']:.3g} "
              f"cells/s, SQLite {rates['sqlite_cells_per_s']:.3g} cells/s; the SQLite node "
              f"needs {rates['sqlite_serving_bytes_per_cell']:.0f} B a cell (snapshot + "
              "spline tables)")
    print("cold geoChunked tile over the delaying server (spline, median of 3): delay, "
          "concurrency, requests, read s (goal: 3 x requests/concurrency x delay + decode), "
          "tile s")
    for c in cold["rows"]:
        print(f"  {c['delay_ms']:4.0f} ms {c['concurrency']:>24s} {c['requests']:4d} "
              f"{c['read_s']:7.3f} s ({c['goal_read_s']:.3f}) {c['tile_s']:7.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
