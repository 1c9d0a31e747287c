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

``bench_ros --fleet N --route`` (:func:`run_fleet_route`) is the same on a global archive
(``make bench-big``'s): the vehicles cross tiles, one tile row apart, prefetch on.
"""

from __future__ import annotations

import contextlib
import json
import os
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from functools import partial

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, TwistStamped
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.client import Client
from rclpy.node import Node
from std_msgs.msg import String

from ocean_current_core.geodesy import offset_to_geographic
from ocean_current_ros.stream import TakeLoop

from benchmarks.common import SCRIPTS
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


Position = Callable[[int, int], tuple[float, float, float]]  # (pose k, vehicle j) -> x, y, z


class _FleetClient:
    """The node's process and this side of it: a publisher of poses per vehicle, the currents
    taken by a take loop, the node's ``~/status`` kept, the phases timed."""

    def __init__(self, node: Node, proc: subprocess.Popen, names: list[str],
                 setp: Client) -> None:
        self.node, self.proc, self.names, self.setp = node, proc, names, setp
        self.lock = threading.Lock()
        self.latencies: dict[str, list[float]] = {n: [] for n in names}
        self.status: list[dict] = []
        node.create_subscription(String, "/ocean_current/status",
                                 lambda m: self.status.append(json.loads(m.data)), 10)
        # The currents taken as docs/ros.md says a 1 kHz Python client must take them: by a
        # take loop on a node no executor spins (one loop for every vehicle's subscription).
        self.currents = rclpy.create_node("bench_fleet_currents", context=node.context)
        self.loop = TakeLoop(self.currents, name="bench currents")
        self.pubs = {}
        for n in names:
            self.pubs[n] = node.create_publisher(PoseStamped, f"/{n}/pose", 1000)
            callback = partial(self._on_current, n)
            self.loop.add(self.currents.create_subscription(
                TwistStamped, f"/{n}/current_velocity", callback, 1000), callback)

    def _on_current(self, name: str, msg: TwistStamped) -> None:
        sent = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        with self.lock:
            self.latencies[name].append((now_ns() - sent) / 1e6)

    def close(self) -> None:
        self.loop.close()
        self.currents.destroy_node()

    def warm(self, which: list[str], position: Position) -> None:
        """A pose at each vehicle's first position until its current came back (its first
        tile read: the cold start is not part of a phase)."""
        msg = PoseStamped()
        msg.pose.orientation.w = 1.0
        with self.lock:
            for n in which:
                self.latencies[n].clear()
        end = time.monotonic() + 120
        while time.monotonic() < end and not all(self.latencies[n] for n in which):
            for j, n in enumerate(which):
                if not self.latencies[n]:
                    x, y, z = position(0, j)
                    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
                    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns(), 10 ** 9)
                    self.pubs[n].publish(msg)
            time.sleep(0.05)
        if not all(self.latencies[n] for n in which):
            raise RuntimeError("no current came back during the warm-up")
        time.sleep(0.5)

    def phase(self, which: list[str], hz_each: float, count: int, position: Position) -> dict:
        """``count`` poses a vehicle at ``hz_each`` Hz each, interleaved from this thread;
        what came back, its latency, the node's CPU and RSS, and its counts over the phase."""
        with self.lock:
            for n in which:
                self.latencies[n].clear()
        seen = len(self.status)  # the node's counts from a status after the warm-up's
        end = time.monotonic() + 5
        while len(self.status) == seen and time.monotonic() < end:
            time.sleep(0.02)
        before = self.status[-1] if self.status else {}
        msg = PoseStamped()
        msg.pose.orientation.w = 1.0
        cpu0, t0 = _cpu_s(self.proc.pid), time.monotonic()
        for k in range(count):
            for j, n in enumerate(which):
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns(), 10 ** 9)
                x, y, z = position(k, j)
                msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = x, y, z
                self.pubs[n].publish(msg)
            delay = t0 + (k + 1) / hz_each - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        elapsed = time.monotonic() - t0
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and sum(len(self.latencies[n]) for n in which) < \
                count * len(which):
            time.sleep(0.01)
        cpu = _cpu_s(self.proc.pid) - cpu0
        with self.lock:
            lat = [x for n in which for x in self.latencies[n]]
        time.sleep(1.2)  # the node's next status, after the phase
        after = self.status[-1] if self.status else {}
        counts = {k: after.get(k, 0) - before.get(k, 0) for k in (
            "poses_received", "currents_published", "poses_outside", "poses_tile_not_ready",
            "poses_dropped", "errors")}
        return {"sent": count * len(which), "answered": len(lat), "seconds": elapsed,
                "latency_ms_median": statistics.median(lat) if lat else None,
                "latency_ms_p99": percentile(lat, 99),
                "latency_ms_max": max(lat) if lat else None,
                "node_cpu_fraction": cpu / elapsed, "node_rss_mb": _rss_mb(self.proc.pid),
                "node_counts": counts, "tiles": after.get("tiles"),
                "prefetch": after.get("prefetch")}

    def set_vehicles(self, names: list[str]) -> None:
        req = SetParameters.Request(parameters=[Parameter(name="vehicles", value=ParameterValue(
            type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=names))])
        done = threading.Event()
        fut = self.setp.call_async(req)
        fut.add_done_callback(lambda _f: done.set())
        if not done.wait(60) or not fut.result().results[0].successful:
            raise RuntimeError("the node did not take the fleet")


@contextlib.contextmanager
def _fleet(params: list[str], names: list[str]) -> Iterator[_FleetClient]:
    """The node in its own process with ``params`` (``name:=value``), and the client."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    domain = int(env.get("ROS_DOMAIN_ID", "57"))
    env["ROS_DOMAIN_ID"] = str(domain)
    exe = os.path.join(os.path.dirname(sys.executable), "current_node")
    args = [exe, "--ros-args"]
    for p in params:
        args += ["-p", p]
    proc = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    with client_node("bench_fleet", domain, proc, stop_timeout_s=30) as node:
        setp = node.create_client(SetParameters, "/ocean_current/set_parameters")
        if not setp.wait_for_service(timeout_sec=120):
            raise RuntimeError("the node did not come up in 120 s")
        client = _FleetClient(node, proc, names, setp)
        try:
            yield client
        finally:
            client.close()


def _growth(result: dict, vehicles: int) -> None:
    one, fleet = result["one"], result["fleet"]
    result["p99_ratio"] = fleet["latency_ms_p99"] / one["latency_ms_p99"]
    result["rss_growth_per_vehicle_pct"] = (100.0 * (fleet["node_rss_mb"] - one["node_rss_mb"])
                                            / one["node_rss_mb"] / max(1, vehicles - 1))


def run_fleet(db: str, vehicles: int = 10, rate_hz: float = 1000.0,
              seconds: float = 30.0) -> dict:
    """The two phases of the module docstring on the regional field (every pose in one
    grid); a dict of their figures."""
    names = [f"v{k}" for k in range(vehicles)]
    result: dict = {"vehicles": vehicles, "rate_hz": rate_hz, "seconds": seconds}

    def wander(k: int, j: int) -> tuple[float, float, float]:
        return (float((k + 37 * j) % 1000) * 20.0, float((k + 11 * j) % 700) * 15.0,
                -float(k % 300))
    with _fleet([f"database:={db}", "origin_latitude:=29.0", "origin_longitude:=119.5",
                 "vehicles:=[v0]"], names) as c:
        c.warm(names[:1], wander)
        result["one"] = c.phase(names[:1], rate_hz, int(seconds * rate_hz), wander)
        c.set_vehicles(names)
        c.warm(names, wander)
        result["fleet"] = c.phase(names, rate_hz / vehicles, int(seconds * rate_hz / vehicles),
                                  wander)
    _growth(result, vehicles)
    return result


ROUTE_ORIGIN = (5.0, -125.0)  # bench_big's: east along 5 N from 125 W, open water


def routes(vehicles: int, hz_each: float, seconds: float, step_m: float, spacing_m: float,
           start_m: float) -> tuple[Position, np.ndarray, np.ndarray]:
    """Vehicle ``j``'s pose ``k``: ``start_m + k * step_m`` east of the origin and
    ``j * spacing_m`` north, 20 m deep; and every pose's latitude and longitude (the node's
    own spherical conversion), to check the routes stay over water."""
    count = int(seconds * hz_each)

    def position(k: int, j: int) -> tuple[float, float, float]:
        return start_m + k * step_m, j * spacing_m, -20.0
    east = start_m + step_m * np.arange(count, dtype=float)
    lat = np.empty((vehicles, count))
    lon = np.empty((vehicles, count))
    for j in range(vehicles):
        lat[j], lon[j] = offset_to_geographic(*ROUTE_ORIGIN, east, np.full(count, j * spacing_m),
                                              "spherical")
    return position, lat, lon


def over_land(lat: np.ndarray, lon: np.ndarray) -> int:
    """Poses on the synthetic archive's land (scripts/make_big_archive.py's own rule), at
    which the node answers nothing (it counts them outside the data)."""
    sys.path.insert(0, SCRIPTS)
    import make_big_archive as big
    return int(big.land(lat, lon).sum())


def run_fleet_route(archive: str, vehicles: int = 10, hz_each: float = 100.0,
                    seconds: float = 30.0, step_m: float = 2000.0, spacing_m: float = 600e3,
                    method: str = "spline", lead_m: float | None = None) -> dict:
    """Ten vehicles crossing tiles of a global archive (issue 21, part 7): first one vehicle
    at ``hz_each`` Hz east along the route (``step_m`` a pose: time compressed), then all
    ``vehicles`` at ``hz_each`` Hz each, one tile row (``spacing_m``) apart, on tiles none of
    them has read (the fleet starts east of where the single vehicle stopped). Prefetch on,
    ``lead_m`` ahead of each vehicle (default: two seconds of its travel)."""
    names = [f"v{k}" for k in range(vehicles)]
    count = int(seconds * hz_each)
    if lead_m is None:
        lead_m = 2.0 * hz_each * step_m
    one, lat1, lon1 = routes(1, hz_each, seconds, step_m, spacing_m, 0.0)
    fleet, latn, lonn = routes(vehicles, hz_each, seconds, step_m, spacing_m,
                               count * step_m + 2 * lead_m)
    result: dict = {"archive": archive, "vehicles": vehicles, "hz_each": hz_each,
                    "seconds": seconds, "step_m": step_m, "spacing_m": spacing_m,
                    "method": method, "prefetch_lead_m": lead_m,
                    "route_lat_range": [float(latn.min()), float(latn.max())],
                    "route_lon_range": [float(min(lon1.min(), lonn.min())),
                                        float(max(lon1.max(), lonn.max()))],
                    "poses_over_land": {"one": over_land(lat1, lon1),
                                        "fleet": over_land(latn, lonn)}}
    with _fleet([f"database:={archive}", f"method:={method}",
                 f"origin_latitude:={ROUTE_ORIGIN[0]}", f"origin_longitude:={ROUTE_ORIGIN[1]}",
                 "tile_wait_s:=10.0", f"prefetch_lead_m:={lead_m}",
                 f"vehicles:=[{','.join(names)}]"], names) as c:
        c.warm(names[:1], one)
        result["one"] = c.phase(names[:1], hz_each, count, one)
        c.warm(names, fleet)
        result["fleet"] = c.phase(names, hz_each, count, fleet)
    _growth(result, vehicles)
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


def describe_route(r: dict) -> list[str]:
    """The route figures in lines."""
    out = [f"{r['archive']}: {r['method']}, {r['step_m'] / 1e3:.1f} km a pose at "
           f"{r['hz_each']:.0f} Hz ({r['step_m'] * r['hz_each'] / 1e3:.0f} km/s, time "
           f"compressed), vehicles {r['spacing_m'] / 1e3:.0f} km apart, latitudes "
           f"{r['route_lat_range'][0]:.1f}..{r['route_lat_range'][1]:.1f}, prefetch "
           f"{r['prefetch_lead_m'] / 1e3:.0f} km ahead; poses over land (none answered): "
           f"{r['poses_over_land']}"]
    for key, what in (("one", f"1 vehicle at {r['hz_each']:.0f} Hz"),
                      ("fleet", f"{r['vehicles']} vehicles at {r['hz_each']:.0f} Hz each")):
        p = r[key]
        t = p["tiles"] or {}
        out.append(f"{what} for {p['seconds']:.1f} s: {p['answered']}/{p['sent']} answered, "
                   f"latency median {p['latency_ms_median']:.2f} ms, p99 "
                   f"{p['latency_ms_p99']:.2f} ms, max {p['latency_ms_max']:.0f} ms; node CPU "
                   f"{100 * p['node_cpu_fraction']:.0f} %, RSS {p['node_rss_mb']:.0f} MB; node "
                   f"counts {p['node_counts']}; tiles {t}; prefetch {p['prefetch']}")
    out.append(f"p99 ratio (fleet / one) {r['p99_ratio']:.2f}; RSS growth "
               f"{r['rss_growth_per_vehicle_pct']:.2f} % per added vehicle")
    return out


__all__ = ["describe", "describe_route", "over_land", "routes", "run_fleet",
           "run_fleet_route"]
