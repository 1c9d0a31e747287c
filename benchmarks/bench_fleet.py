"""``bench_ros --fleet N`` (issue 21, part 7): N vehicles at ``rate/N`` Hz each against one
vehicle at ``rate`` Hz, in one run, on one node process (loopback only).

The node starts serving one vehicle (``v0``); a stream of ``rate`` Hz on it for ``seconds``;
then ``vehicles`` is set to ``v0 .. v{N-1}`` at run time and the N streams run together, each
at ``rate/N`` Hz, interleaved from one thread (the same total rate). For each phase: poses
sent and answered, the pose-to-current latency (stamped at send, received on the same clock)
median and p99, the node's CPU (its utime + stime over the phase, from ``/proc``) and its RSS
at the end. The client takes the currents with a take loop (``ocean_current_ros.stream``),
as docs/ros.md says a 1 kHz client in Python must. The goals of the issue: every pose
answered; N x rate/N within 1.3 x the p99 of 1 x rate; RSS growing by less than 5 % per added
vehicle on the same field.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import threading
import time
from functools import partial

import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from ocean_current_ros.stream import TakeLoop

from benchmarks.ros_client import client_node, now_ns, percentile

_TICK = os.sysconf("SC_CLK_TCK")


def _cpu_s(pid: int) -> float:
    """utime + stime of ``pid`` (s), from /proc."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _TICK


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def run_fleet(db: str, vehicles: int = 10, rate_hz: float = 1000.0,
              seconds: float = 30.0) -> dict:
    """The two phases of the module docstring; a dict of their figures."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    domain = int(env.get("ROS_DOMAIN_ID", "57"))
    env["ROS_DOMAIN_ID"] = str(domain)
    exe = os.path.join(os.path.dirname(sys.executable), "current_node")
    proc = subprocess.Popen([exe, "--ros-args", "-p", f"database:={db}", "-p",
                             "origin_latitude:=29.0", "-p", "origin_longitude:=119.5",
                             "-p", "vehicles:=[v0]"],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    names = [f"v{k}" for k in range(vehicles)]
    result: dict = {"vehicles": vehicles, "rate_hz": rate_hz, "seconds": seconds}
    with client_node("bench_fleet", domain, proc, stop_timeout_s=15) as node:
        setp = node.create_client(SetParameters, "/ocean_current/set_parameters")
        if not setp.wait_for_service(timeout_sec=120):
            raise RuntimeError("the node did not come up in 120 s")
        lock = threading.Lock()
        latencies: dict[str, list[float]] = {n: [] for n in names}

        def on_current(name: str, msg: TwistStamped) -> None:
            sent = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            with lock:
                latencies[name].append((now_ns() - sent) / 1e6)

        # The currents taken as docs/ros.md says a 1 kHz Python client must take them: by a
        # take loop on a node no executor spins (one loop for every vehicle's subscription).
        currents = rclpy.create_node("bench_fleet_currents", context=node.context)
        loop = TakeLoop(currents, name="bench currents")
        pubs = {}
        for n in names:
            pubs[n] = node.create_publisher(PoseStamped, f"/{n}/pose", 1000)
            callback = partial(on_current, n)
            loop.add(currents.create_subscription(TwistStamped, f"/{n}/current_velocity",
                                                  callback, 1000), callback)

        def warm(which: list[str]) -> None:
            msg = PoseStamped()
            msg.pose.orientation.w = 1.0
            end = time.monotonic() + 60
            while time.monotonic() < end and not all(latencies[n] for n in which):
                for n in which:
                    if not latencies[n]:
                        pubs[n].publish(msg)
                time.sleep(0.05)
            if not all(latencies[n] for n in which):
                raise RuntimeError("no current came back during the warm-up")
            time.sleep(0.5)

        def phase(which: list[str], hz_each: float) -> dict:
            with lock:
                for n in which:
                    latencies[n].clear()
            count = int(seconds * hz_each)
            msg = PoseStamped()
            msg.pose.orientation.w = 1.0
            cpu0, t0 = _cpu_s(proc.pid), time.monotonic()
            for k in range(count):
                for j, n in enumerate(which):
                    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns(), 10 ** 9)
                    msg.pose.position.x = float((k + 37 * j) % 1000) * 20.0
                    msg.pose.position.y = float((k + 11 * j) % 700) * 15.0
                    msg.pose.position.z = -float(k % 300)
                    pubs[n].publish(msg)
                delay = t0 + (k + 1) / hz_each - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            elapsed = time.monotonic() - t0
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and sum(len(latencies[n]) for n in which) < \
                    count * len(which):
                time.sleep(0.01)
            cpu = _cpu_s(proc.pid) - cpu0
            with lock:
                lat = [x for n in which for x in latencies[n]]
            return {"sent": count * len(which), "answered": len(lat), "seconds": elapsed,
                    "latency_ms_median": statistics.median(lat) if lat else None,
                    "latency_ms_p99": percentile(lat, 99),
                    "node_cpu_fraction": cpu / elapsed, "node_rss_mb": _rss_mb(proc.pid)}

        warm(names[:1])
        result["one"] = phase(names[:1], rate_hz)
        req = SetParameters.Request(parameters=[Parameter(name="vehicles", value=ParameterValue(
            type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=names))])
        done = threading.Event()
        fut = setp.call_async(req)
        fut.add_done_callback(lambda _f: done.set())
        if not done.wait(60) or not fut.result().results[0].successful:
            raise RuntimeError("the node did not take the fleet")
        warm(names)
        result["fleet"] = phase(names, rate_hz / vehicles)
        loop.close()
        currents.destroy_node()
    one, fleet = result["one"], result["fleet"]
    result["p99_ratio"] = fleet["latency_ms_p99"] / one["latency_ms_p99"]
    result["rss_growth_per_vehicle_pct"] = (100.0 * (fleet["node_rss_mb"] - one["node_rss_mb"])
                                            / one["node_rss_mb"] / max(1, vehicles - 1))
    return result


def describe(r: dict) -> list[str]:
    """The figures in lines."""
    out = []
    for key, what in (("one", f"1 vehicle at {r['rate_hz']:.0f} Hz"),
                      ("fleet", f"{r['vehicles']} vehicles at "
                                f"{r['rate_hz'] / r['vehicles']:.0f} Hz each")):
        p = r[key]
        out.append(f"{what} for {p['seconds']:.1f} s: {p['answered']}/{p['sent']} answered, "
                   f"latency median {p['latency_ms_median']:.3f} ms, p99 "
                   f"{p['latency_ms_p99']:.3f} ms; node CPU {100 * p['node_cpu_fraction']:.0f} "
                   f"%, RSS {p['node_rss_mb']:.0f} MB")
    out.append(f"p99 ratio (fleet / one) {r['p99_ratio']:.2f} (goal 1.3); RSS growth "
               f"{r['rss_growth_per_vehicle_pct']:.2f} % per added vehicle (goal 5)")
    return out


__all__ = ["describe", "run_fleet"]
