"""The soak (issues 14 and 24): the node in its own process and a client in another
(``tests/soak_client.py``), poses at a fixed rate, a parameter change every few seconds
(method, time, origin: one cycle repeated) and a point-service call every few hundred poses.
Both sides count per second: poses sent (client), poses received and currents published (the
node's ``~/status``), currents received (client); at the end they are printed side by side with
where each hop first fell behind the one before, and a run that loses poses says which hop
lost them. Invariants: every pose answered (or counted outside), every call answered, no error
in the node's log; on runs of a minute or more, the memory flat (the second half's peak RSS
within 5 % of the first half's, after one cycle of warm-up).

``make test`` runs a short slice at a rate any loaded machine keeps (200 Hz for 6 s: counts,
no rate asserted); ``make soak`` runs 190 s at 1 kHz with a change every 10 s and a point call
every 500 poses, ``make soak-short`` 60 s of the same; ``make soak-campaign`` 20 soaks in a
row (``scripts/soak_campaign.sh``). Settings: ``OCEAN_CURRENT_SOAK_S``, ``_RATE``,
``_CHANGE_S``, ``_POINT_EVERY``, ``_PATTERN`` (the client's: ``threads``, as the README tells a
1 kHz client to be built, or ``timer``), and ``_RESULTS`` (a file to append one summary line
to). Bounded: a fixed count of poses, every wait with a deadline.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time

import pytest
from ros_helpers import Process, new_domain, ros_env, script
from soak_client import CYCLE
from test_ros_node import params_file

pytestmark = pytest.mark.slow  # every test here starts processes

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SECONDS = float(os.environ.get("OCEAN_CURRENT_SOAK_S", "6"))
RATE_HZ = float(os.environ.get("OCEAN_CURRENT_SOAK_RATE", "200"))
CHANGE_S = float(os.environ.get("OCEAN_CURRENT_SOAK_CHANGE_S", "2"))
POINT_EVERY = int(os.environ.get("OCEAN_CURRENT_SOAK_POINT_EVERY", "200"))
PATTERN = os.environ.get("OCEAN_CURRENT_SOAK_PATTERN", "threads")
RESULTS = os.environ.get("OCEAN_CURRENT_SOAK_RESULTS", "")
LABEL = os.environ.get("OCEAN_CURRENT_SOAK_LABEL", "")
HOPS = ("sent", "node_received", "node_published", "received")
HOP_NAMES = {"node_received": "client publisher -> DDS -> node's pose subscription",
             "node_published": "the node (received but neither published nor outside)",
             "received": "node publisher -> DDS -> client's current subscription"}


def rss_bytes(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def per_second(result: dict) -> dict[str, list[int]]:
    """The four hops' counts per second (the node's from its cumulative ``~/status``, each
    status counted in the second it arrived, seconds without one carried over)."""
    ps = result["per_second"]
    n = len(ps["sent"])
    out = {"sent": ps["sent"], "received": ps["received"],
           "node_received": [0] * n, "node_published": [0] * n}
    last = (result["warm"], result["warm"])
    for i, counts in enumerate(ps["node"]):
        if counts is not None:
            out["node_received"][i] = counts[0] - last[0]
            out["node_published"][i] = counts[1] - last[1]
            last = (counts[0], counts[1])
    return out


def divergence(result: dict) -> tuple[dict[str, int | None], dict[str, int]]:
    """For each hop after the first: the first second at whose end it was more than two
    seconds' poses behind the hop before (None: never; the node's counts come once a second,
    late while a parameter change is built), and its largest backlog."""
    counts = per_second(result)
    rate = result["rate_hz"]
    first: dict[str, int | None] = {}
    worst: dict[str, int] = {}
    for before, hop in zip(HOPS, HOPS[1:]):
        a = b = 0
        first[hop], worst[hop] = None, 0
        for i, (x, y) in enumerate(zip(counts[before], counts[hop])):
            a, b = a + x, b + y
            worst[hop] = max(worst[hop], a - b)
            if first[hop] is None and a - b > 2 * rate:
                first[hop] = i
    return first, worst


def lost_at(result: dict) -> str:
    """Which hops lost poses ('' when none did); the node's poses outside the data count as
    answered."""
    lost = []
    for n, hop in ((result["sent"] - result["node_received"], "node_received"),
                   (result["node_received"] - result["node_published"] - result["node_outside"],
                    "node_published"),
                   (result["node_published"] - result["received"], "received")):
        if n:
            lost.append(f"{n} lost at {hop} ({HOP_NAMES[hop]})")
    for n, where in ((result.get("node_dropped", 0), "the node's queue"),
                     (result.get("client_dropped", 0), "the client's queue")):
        if n:
            lost.append(f"of which {n} dropped from {where}, full")
    return "; ".join(lost)


def table(result: dict) -> str:
    counts = per_second(result)
    lag = result["per_second"]["lag_ms_max"]
    last = max((i for i in range(len(lag)) if any(counts[h][i] for h in HOPS)), default=0)
    lines = [f"{'s':>4} {'sent':>6} {'node_rx':>8} {'node_pub':>8} {'client_rx':>9} "
             f"{'lag_max_ms':>10}"]
    for i in range(last + 1):
        lines.append(f"{i:>4} {counts['sent'][i]:>6} {counts['node_received'][i]:>8} "
                     f"{counts['node_published'][i]:>8} {counts['received'][i]:>9} "
                     f"{lag[i]:>10.1f}")
    lines.append(f"{'all':>4} {result['sent']:>6} {result['node_received']:>8} "
                 f"{result['node_published']:>8} {result['received']:>9}")
    return "\n".join(lines)


def summary(result: dict, verdict: str, rss: dict) -> str:
    first, worst = divergence(result)
    behind = ", ".join(f"{h} behind from s {first[h]} (worst {worst[h]})" for h in HOPS[1:]
                       if first[h] is not None) or "no hop ever 2 s behind"
    lag = max(result["per_second"]["lag_ms_max"])
    return (f"{time.strftime('%Y-%m-%dT%H:%M:%S')} {LABEL or '-'} {verdict}: "
            f"{result['seconds']:.0f} s at {result['rate_hz']:.0f} Hz ({result['pattern']} "
            f"client), sent {result['sent']}, node received {result['node_received']}, "
            f"published {result['node_published']} (+{result['node_outside']} outside, "
            f"{result['node_errors']} errors), client received {result['received']}; "
            f"changes {result['changes_ok']}/{result['changes']}, points "
            f"{result['points_ok']}/{result['points']}; worst lag {lag:.0f} ms; {behind}; "
            f"{lost_at(result) or 'none lost'}; rss {rss}")


def test_the_node_answers_every_pose_across_parameter_changes(tmp_path, default_db_path):
    domain = new_domain()
    node = Process([script("current_node"), "--ros-args", "--params-file",
                    params_file(tmp_path, default_db_path, **CYCLE[0])], domain)
    out = tmp_path / "soak.json"
    rss: list[tuple[float, int]] = []
    stop = threading.Event()

    def sample() -> None:  # the node's RSS once a second, from the soak's start on
        start = time.monotonic()
        while not stop.wait(1.0):
            rss.append((time.monotonic() - start, rss_bytes(node.proc.pid)))
    sampler = threading.Thread(target=sample, daemon=True)
    try:
        client = subprocess.Popen(
            [sys.executable, os.path.join(ROOT, "tests", "soak_client.py"), "--domain",
             str(domain), "--rate", str(RATE_HZ), "--seconds", str(SECONDS), "--change-s",
             str(CHANGE_S), "--point-every", str(POINT_EVERY), "--pattern", PATTERN,
             "--out", str(out)], env=ros_env(domain), stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, text=True)
        sampler.start()
        try:
            client_out, _ = client.communicate(timeout=3 * SECONDS + 300)
        except subprocess.TimeoutExpired:
            client.kill()
            client_out, _ = client.communicate(timeout=30)
    finally:
        stop.set()
        stopping = time.monotonic()
        code = node.close(timeout=60.0)  # a loaded machine: a big heap takes a while to free
        stop_s = time.monotonic() - stopping
    assert client.returncode == 0 and out.exists(), (client.returncode, client_out[-2000:])
    result = json.loads(out.read_text())
    bad = [x for x in node.output.splitlines() if "[ERROR]" in x or "Traceback" in x]
    lost = lost_at(result)
    memory: dict = {}
    flat = True
    warm_s = len(CYCLE) * CHANGE_S
    if SECONDS >= 60 and CHANGE_S > 0:
        half = warm_s + (SECONDS - warm_s) / 2
        first = max((b for t, b in rss if warm_s <= t < half), default=0)
        second = max((b for t, b in rss if half <= t <= SECONDS), default=0)
        memory = {"first_half_peak_mb": round(first / 2 ** 20, 1),
                  "second_half_peak_mb": round(second / 2 ** 20, 1)}
        flat = second <= 1.05 * first
    ok = (not lost and result["sent"] == int(RATE_HZ * SECONDS) and
          result["node_received"] == result["sent"] and result["node_errors"] == 0 and
          result["received"] == result["node_published"] and not result["failures"] and
          result["changes_ok"] == result["changes"] and
          result["points_ok"] == result["points"] and flat and code == 0 and not bad)
    line = summary(result, "PASS" if ok else "FAIL", memory) + \
        f"; node stopped in {stop_s:.1f} s, exit {code}"
    print(f"\n{table(result)}\nsoak: {line}")
    if RESULTS:
        with open(RESULTS, "a") as fh:
            fh.write(line + "\n")
    assert result["sent"] == int(RATE_HZ * SECONDS), line
    assert not lost, line
    assert result["node_received"] == result["sent"] and result["node_errors"] == 0, line
    assert result["received"] == result["node_published"], line
    assert not result["failures"], result["failures"]
    assert result["changes_ok"] == result["changes"] and \
        result["points_ok"] == result["points"], line
    assert flat, (memory, [round(b / 2 ** 20) for _, b in rss])
    assert code == 0 and not bad, (code, bad[:5], node.output[-1500:])
