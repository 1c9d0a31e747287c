"""The soak (issue 14): the node at 1 kHz poses with a parameter change every few seconds (method,
time, origin, one cycle repeated) and service calls interleaved. Invariants: every pose
answered or counted outside, no error in the node's log, the memory flat (the second half's
peak RSS within 5 % of the first half's, after one cycle of warm-up). ``make test`` runs 36 s
with a change every 4 s;
``make soak`` runs 10 minutes with a change every 10 s (``OCEAN_CURRENT_SOAK_S``,
``OCEAN_CURRENT_SOAK_CHANGE_S``). Bounded: a fixed count of poses and calls."""

from __future__ import annotations

import json
import os
import threading
import time

from geometry_msgs.msg import PoseStamped, TwistStamped
from rcl_interfaces.srv import SetParameters
from ros_helpers import Client, Process, new_domain, parameter, script, warm_up
from std_msgs.msg import String
from test_ros_node import params_file

from ocean_current_msgs.srv import QueryCurrent, QueryCurrentBatch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SECONDS = float(os.environ.get("OCEAN_CURRENT_SOAK_S", "36"))
CHANGE_S = float(os.environ.get("OCEAN_CURRENT_SOAK_CHANGE_S", "4"))
RATE_HZ = 1000
CYCLE = [dict(method="spline", time="2020-01", origin_latitude=29.0, origin_longitude=117.5),
         dict(method="pchip", time="2020-02", origin_latitude=30.0, origin_longitude=118.0),
         dict(method="trilinear", time="2020-03", origin_latitude=28.5,
              origin_longitude=117.0)]


def rss_bytes(pid: int) -> int:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith("VmRSS"):
                return int(line.split()[1]) * 1024
    return 0


def test_the_node_soaks_at_1khz_with_flat_memory(tmp_path, default_db_path):
    domain = new_domain()
    node = Process([script("current_node"), "--ros-args", "--params-file",
                    params_file(tmp_path, default_db_path, **CYCLE[0])], domain)
    client = Client(domain)
    figures: dict = {}
    try:
        n = client.node
        setp = n.create_client(SetParameters, "/ocean_current/set_parameters")
        query = n.create_client(QueryCurrent, "/query_current")
        batch = n.create_client(QueryCurrentBatch, "/query_current_batch")
        assert setp.wait_for_service(timeout_sec=30), "the node did not come up"
        got, _ = client.collect(TwistStamped, "/current_velocity", depth=100000)
        status, _ = client.collect(String, "/ocean_current/status")
        pub = n.create_publisher(PoseStamped, "/pose", 10000)  # as deep as the node's queue
        msg, warm = warm_up(client, pub, got, status)
        got.clear()
        stop = threading.Event()
        failures: list = []
        rss: list[tuple[float, int]] = []
        calls = {"changes": 0, "point": 0, "batch": 0}

        def background(start: float) -> None:
            k = 0
            next_change, next_point, next_batch, next_rss = CHANGE_S, 0.1, 1.0, 0.0
            while not stop.is_set():
                t = time.monotonic() - start
                try:
                    if t >= next_rss:
                        rss.append((t, rss_bytes(node.proc.pid)))
                        next_rss += 1.0
                    if t >= next_change:
                        k += 1
                        req = SetParameters.Request(parameters=[
                            parameter(a, b) for a, b in CYCLE[k % len(CYCLE)].items()])
                        res = client.call(setp, req, timeout=30).results
                        if not all(r.successful for r in res):
                            failures.append(("change", [r.reason for r in res]))
                        calls["changes"] += 1
                        next_change += CHANGE_S
                    if t >= next_point:
                        r = client.call(query, QueryCurrent.Request(
                            latitude=29.0, longitude=117.5, depth=10.0), timeout=30)
                        if not r.success:
                            failures.append(("point", r.message))
                        calls["point"] += 1
                        next_point += 0.1
                    if t >= next_batch:
                        r = client.call(batch, QueryCurrentBatch.Request(
                            latitude=[29.0] * 1000, longitude=[117.5] * 1000,
                            depth=[float(d) for d in range(1000)]), timeout=30)
                        if not r.success:
                            failures.append(("batch", r.message))
                        calls["batch"] += 1
                        next_batch += 1.0
                except AssertionError as exc:
                    failures.append(("timeout", str(exc)))
                time.sleep(0.01)

        start = time.monotonic()
        bg = threading.Thread(target=background, args=(start,))
        bg.start()
        sent = 0
        try:
            while sent < int(RATE_HZ * SECONDS):
                msg.header.stamp.sec, msg.header.stamp.nanosec = 1000 + sent // 1000, \
                    (sent % 1000) * 1_000_000
                msg.pose.position.x = 10.0 * (sent % 500)
                msg.pose.position.y = -5.0 * (sent % 300)
                pub.publish(msg)
                sent += 1
                ahead = start + sent / RATE_HZ - time.monotonic()
                if ahead > 0:
                    time.sleep(ahead)
        finally:
            stop.set()
            bg.join(timeout=60)
        elapsed = time.monotonic() - start
        assert not failures, failures[:5]
        assert client.wait_for(lambda: status and json.loads(status[-1].data)[
            "poses_received"] >= warm + sent, timeout=60), status[-1].data
        assert client.wait_for(lambda: len(got) >= json.loads(status[-1].data)[
            "currents_published"] - warm, timeout=30)
        st = json.loads(status[-1].data)
        assert st["poses_received"] == warm + sent, st        # none lost on the way
        assert st["currents_published"] + st["poses_outside"] == warm + sent, st
        assert st["errors"] == 0, st
        assert len(got) == st["currents_published"] - warm
        # The first cycle of changes warms up (each configuration's tables built and cached
        # once); the rest is split in halves, whose peaks must agree within 5 %.
        warm_s = len(CYCLE) * CHANGE_S
        half = warm_s + (SECONDS - warm_s) / 2
        first = max(b for t, b in rss if warm_s <= t < half)
        second = max(b for t, b in rss if t >= half)
        figures = {"seconds": round(elapsed, 1), "poses": sent, "rate_hz": round(sent / elapsed),
                   "answered": len(got), "outside": st["poses_outside"], **calls,
                   "rss_first_half_peak_mb": round(first / 2 ** 20, 1),
                   "rss_second_half_peak_mb": round(second / 2 ** 20, 1),
                   "rss_samples": len(rss), "warm_up_s": warm_s,
                   "rss_mb_by_second": [round(b / 2 ** 20) for _, b in rss]}
        assert second <= 1.05 * first, figures
        assert calls["changes"] >= 2 * len(CYCLE) - 1 or SECONDS < 2 * len(CYCLE) * CHANGE_S
    finally:
        client.close()
        code = node.close()
    log = node.output
    bad = [x for x in log.splitlines() if "[ERROR]" in x or "Traceback" in x]
    assert code == 0 and not bad, (code, bad[:5])
    os.makedirs(os.path.join(ROOT, "out", "reliability"), exist_ok=True)
    with open(os.path.join(ROOT, "out", "reliability", "soak.json"), "w") as fh:
        json.dump(figures, fh, indent=1)
    print(f"\nsoak: {figures}")
