"""``make bench-ros``: the node's speed across processes, on loopback only.

The node runs in its own process (its console script); this process is the client. Measured:
the service round trip of ``query_current`` (median, p99), the pose-to-current latency (pose
stamped at send, current received; one clock), a 1 kHz pose stream for 30 s (every pose
answered? latency percentiles), and ``query_current_batch`` with 10 000 points. Every loop is
bounded in count and time.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import threading
import time

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from std_msgs.msg import String

from ocean_current_msgs.srv import QueryCurrent, QueryCurrentBatch

from benchmarks.common import count
from benchmarks.ros_client import client_node, now_ns, percentile


def run(db: str, stream_seconds: float = 30.0, rate_hz: float = 1000.0, calls: int = 2000,
        batch_repeats: int = 30) -> dict:
    """The figures of the module docstring: ``calls`` service calls and poses at 100 Hz, the
    stream, ``batch_repeats`` batch calls."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    domain = int(env.get("ROS_DOMAIN_ID", "57"))
    env["ROS_DOMAIN_ID"] = str(domain)     # the node on the client's domain, set or defaulted
    exe = os.path.join(os.path.dirname(sys.executable), "current_node")
    node_proc = subprocess.Popen([exe, "--ros-args", "-p", f"database:={db}", "-p",
                                  "origin_latitude:=29.0", "-p", "origin_longitude:=119.5"],
                                 env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    result: dict = {"rate_hz": rate_hz, "stream_seconds": stream_seconds}
    with client_node("bench_client", domain, node_proc, stop_timeout_s=15) as node:
        cli = node.create_client(QueryCurrent, "/query_current")
        batch = node.create_client(QueryCurrentBatch, "/query_current_batch")
        if not cli.wait_for_service(timeout_sec=120):  # a node coming up on a loaded machine
            raise RuntimeError("the node did not come up in 120 s")

        def call(client, req, timeout=10.0):
            done = threading.Event()
            fut = client.call_async(req)
            fut.add_done_callback(lambda _f: done.set())
            if not done.wait(timeout):
                raise RuntimeError("no answer in 10 s")
            return fut.result()

        rng = np.random.default_rng(0)
        lat = rng.uniform(28.5, 30.0, calls)
        lon = rng.uniform(119.0, 121.0, calls)
        dep = rng.uniform(0.0, 500.0, calls)
        for k in range(min(50, calls)):  # warm-up
            call(cli, QueryCurrent.Request(latitude=lat[k], longitude=lon[k], depth=dep[k]))
        rtt = []
        for k in range(calls):
            s = time.perf_counter()
            call(cli, QueryCurrent.Request(latitude=lat[k], longitude=lon[k], depth=dep[k]))
            rtt.append(time.perf_counter() - s)
        result["service_round_trip_ms"] = {"median": 1e3 * statistics.median(rtt),
                                           "p99": 1e3 * percentile(rtt, 99), "calls": len(rtt)}

        latencies: list[float] = []
        received = [0]
        lock = threading.Lock()

        def on_current(msg: TwistStamped) -> None:
            sent = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            with lock:
                latencies.append((now_ns() - sent) / 1e6)
                received[0] += 1
        node.create_subscription(TwistStamped, "/current_velocity", on_current, 1000)
        status: list[dict] = []
        node.create_subscription(String, "/ocean_current/status",
                                 lambda m: status.append(json.loads(m.data)), 10)
        pub = node.create_publisher(PoseStamped, "/pose", 1000)
        # Warm up until a current comes back: both directions are matched then.
        end = time.monotonic() + 20
        warm = PoseStamped()
        warm.pose.orientation.w = 1.0
        while received[0] == 0 and time.monotonic() < end:
            pub.publish(warm)
            time.sleep(0.05)
        time.sleep(0.5)

        def stream(n: int, hz: float) -> tuple[int, float]:
            with lock:
                latencies.clear()
                received[0] = 0
            msg = PoseStamped()
            msg.pose.orientation.w = 1.0
            t0 = time.monotonic()
            for k in range(n):
                now = now_ns()
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 1_000_000_000)
                msg.pose.position.x = float(k % 1000) * 20.0
                msg.pose.position.y = float(k % 700) * 15.0
                msg.pose.position.z = -float(k % 300)
                pub.publish(msg)
                delay = t0 + (k + 1) / hz - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            elapsed = time.monotonic() - t0
            deadline = time.monotonic() + 10
            while received[0] < n and time.monotonic() < deadline:
                time.sleep(0.01)
            return n, elapsed

        n, _ = stream(calls, 100.0)
        with lock:
            lat_ms = list(latencies)
        result["pose_to_current_latency_ms"] = {"median": statistics.median(lat_ms),
                                                "p99": percentile(lat_ms, 99), "sent": n,
                                                "answered": len(lat_ms), "rate_hz": 100.0}
        n, elapsed = stream(int(stream_seconds * rate_hz), rate_hz)
        with lock:
            lat_ms = list(latencies)
        result["stream"] = {"sent": n, "answered": len(lat_ms), "seconds": elapsed,
                            "achieved_rate_hz": n / elapsed,
                            "latency_ms_median": statistics.median(lat_ms) if lat_ms else None,
                            "latency_ms_p99": percentile(lat_ms, 99),
                            "latency_ms_max": max(lat_ms) if lat_ms else None}

        time.sleep(1.2)
        result["node_status"] = status[-1] if status else None
        blat = rng.uniform(28.5, 30.0, 10000).tolist()
        blon = rng.uniform(119.0, 121.0, 10000).tolist()
        bdep = rng.uniform(0.0, 500.0, 10000).tolist()
        req = QueryCurrentBatch.Request(latitude=blat, longitude=blon, depth=bdep)
        call(batch, req)
        bt = []
        for _ in range(batch_repeats):
            s = time.perf_counter()
            r = call(batch, req)
            bt.append(time.perf_counter() - s)
        result["batch_10000_ms"] = {"median": 1e3 * statistics.median(bt),
                                    "p99": 1e3 * percentile(bt, 99), "valid": int(sum(r.valid))}
    return result


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="bench-ros")
    p.add_argument("--db", required=True)
    p.add_argument("--seconds", type=float, default=30.0, help="length of the 1 kHz stream")
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--calls", type=count, default=2000,
                   help="service calls and 100 Hz poses (default: 2000)")
    p.add_argument("--batch-repeats", type=count, default=30,
                   help="timed batch calls (default: 30)")
    p.add_argument("--fleet", type=count, default=None, metavar="N",
                   help="instead: N vehicles at rate/N Hz each against 1 vehicle at rate Hz, "
                        "in one run (benchmarks/bench_fleet.py; --seconds each)")
    p.add_argument("--route", action="store_true",
                   help="with --fleet: the vehicles cross tiles of a global archive (--db "
                        "out/bench-big/own.zarr), 100 Hz each, --seconds each phase")
    p.add_argument("--route-step-m", type=float, default=2000.0,
                   help="with --route: metres a pose (default 2000: 200 km/s at 100 Hz)")
    p.add_argument("--route-lead-m", type=float, default=None,
                   help="with --route: the prefetch lead (default: 2 s of travel)")
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    if a.route and a.fleet is None:
        p.error("--route goes with --fleet N")
    if a.route:
        from benchmarks.bench_fleet import describe_route, run_fleet_route
        fr = run_fleet_route(os.path.abspath(a.db), a.fleet, seconds=a.seconds,
                             step_m=a.route_step_m, lead_m=a.route_lead_m)
        print(json.dumps(fr, indent=2) if a.json else "\n".join(describe_route(fr)))
        return 0
    if a.fleet is not None:
        from benchmarks.bench_fleet import describe, run_fleet
        fr = run_fleet(os.path.abspath(a.db), a.fleet, a.rate, a.seconds)
        print(json.dumps(fr, indent=2) if a.json else "\n".join(describe(fr)))
        return 0
    r = run(os.path.abspath(a.db), a.seconds, a.rate, a.calls, a.batch_repeats)
    if a.json:
        print(json.dumps(r, indent=2))
        return 0
    s = r["service_round_trip_ms"]
    print(f"query_current round trip: median {s['median']:.3f} ms, p99 {s['p99']:.3f} ms "
          f"({s['calls']} calls)")
    p2 = r["pose_to_current_latency_ms"]
    print(f"pose -> current latency at 100 Hz: median {p2['median']:.3f} ms, p99 "
          f"{p2['p99']:.3f} ms ({p2['answered']}/{p2['sent']} answered)")
    st = r["stream"]
    print(f"{a.rate:.0f} Hz pose stream for {st['seconds']:.1f} s: {st['answered']}/{st['sent']} "
          f"answered, achieved {st['achieved_rate_hz']:.0f} Hz, latency median "
          f"{st['latency_ms_median']:.3f} ms, p99 {st['latency_ms_p99']:.3f} ms, max "
          f"{st['latency_ms_max']:.3f} ms")
    if r.get("node_status"):
        ns = r["node_status"]
        print(f"node: {ns['poses_received']} poses received, {ns['currents_published']} "
              f"currents published, {ns['poses_outside']} outside the data")
    b = r["batch_10000_ms"]
    print(f"query_current_batch 10 000 points: median {b['median']:.2f} ms, p99 {b['p99']:.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
