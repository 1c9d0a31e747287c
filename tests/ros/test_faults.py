"""Faults injected (issue 14), each with the invariant it checks: the database replaced, deleted
or made unreadable under a serving node; the disk full during an ingest; the node killed during
a parameter change; the recorder killed mid-recording. ``make test`` runs each once; ``make
faults`` repeats each ``OCEAN_CURRENT_FAULT_REPEAT`` times with the kill at other moments."""

from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, TwistStamped
from nc_factory import write_grid
from ros_helpers import STARTUP, Process, new_domain, script
from test_ros_node import Rig

from ocean_current_core import CurrentDatabase
from ocean_current_msgs.srv import QueryCurrent, QueryCurrentBatch

pytestmark = pytest.mark.slow  # every test here starts processes

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
REPEAT = int(os.environ.get("OCEAN_CURRENT_FAULT_REPEAT", "1"))
SEED = int(os.environ.get("OCEAN_CURRENT_FUZZ_SEED", "20261213"))
OUT = os.environ["OCEAN_CURRENT_RELIABILITY_OUT"]  # conftest: a temporary one unless named
RUNS = range(REPEAT)


def note(name: str, **figures) -> None:
    """Add this run's figures to faults.json in OUT (``make faults``: out/reliability/)."""
    os.makedirs(OUT, exist_ok=True)
    path = os.path.join(OUT, "faults.json")
    data = json.load(open(path)) if os.path.exists(path) else {}
    entry = data.setdefault(name, {"runs": 0, "passed": 0})
    entry["runs"] += 1
    entry["passed"] += 1
    for k, v in figures.items():
        entry[k] = v
    with open(path, "w") as fh:
        json.dump(data, fh, indent=1)


def sha(path: str) -> str:
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def constant_db(tmp_path, name: str, value: float) -> str:
    """A database of one snapshot (2020-01-15) whose current is ``value`` m/s east everywhere
    (exact in float32)."""
    nc = constant_nc(tmp_path, name, value)
    path = str(tmp_path / f"{name}.db")
    with CurrentDatabase(path, create=True) as db:
        db.ingest([nc])
    return path


def constant_nc(tmp_path, name: str, value: float) -> str:
    lon, lat, depth = np.arange(110.0, 126.0), np.arange(20.0, 36.0), np.array([0.0, 50.0, 200.0])
    shape = (1, depth.size, lat.size, lon.size)
    return str(write_grid(tmp_path / f"{name}.nc", lon=lon, lat=lat, depth=depth,
                          times=(7319.0,), u=np.full(shape, value), v=np.zeros(shape)))


def status(rig) -> dict:
    return json.loads(rig.status[-1].data) if rig.status else {}


def wait_status(rig, predicate, timeout=20.0) -> dict:
    assert rig.client.wait_for(lambda: bool(rig.status) and predicate(status(rig)),
                               timeout=timeout), status(rig)
    return status(rig)


def point(rig, lat=29.0, lon=117.5, depth=10.0):
    return rig.client.call(rig.query, QueryCurrent.Request(latitude=lat, longitude=lon,
                                                           depth=depth))


# ---------------------------------------------------------------- the database under the node
@pytest.mark.parametrize("run", RUNS)
def test_a_snapshot_replaced_under_the_node_is_switched_to_whole(tmp_path, run):
    """Invariant: every current published is the old snapshot's or the new one's, never a mix,
    and none of the old comes after the first of the new."""
    db = constant_db(tmp_path, "a", 0.25)
    rig = Rig(tmp_path, db, time="2020-01-15", method="trilinear")
    got, _ = rig.client.collect(TwistStamped, "/current_velocity", depth=5000)
    try:
        rig.ready(got)
        stop = threading.Event()

        def poses():
            k = 0
            while not stop.is_set() and k < 20000:
                rig.publish_pose(100.0 * (k % 50), 50.0, -10.0, sec=1 + k // 100,
                                 nanosec=(k % 100) * 10_000_000)
                k += 1
                time.sleep(0.005)
        t = threading.Thread(target=poses)
        t.start()
        time.sleep(0.3 + random.Random(SEED + run).random())
        r = subprocess.run([sys.executable, "-m", "ocean_current_core.apps.cli", "ingest",
                            "--replace", "--quiet", "--db", db,
                            constant_nc(tmp_path, "b", 0.5)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        wait_status(rig, lambda s: s["reloads"] >= 1)
        # The state asserted below, not a pause: answers from the new snapshot have arrived.
        assert rig.client.wait_for(lambda: any(m.twist.linear.x == 0.5 for m in got),
                                   timeout=STARTUP), "no answer from the new snapshot"
        stop.set()
        t.join()
        n = len(got)
        assert rig.client.wait_for(lambda: len(got) == n, timeout=2.0)
        xs = [m.twist.linear.x for m in got]
        assert set(xs) <= {0.25, 0.5} and 0.25 in xs and 0.5 in xs, sorted(set(xs))[:5]
        first_new = xs.index(0.5)
        assert 0.25 not in xs[first_new:]
        assert point(rig).velocity.x == 0.5
        assert status(rig)["database_fault"] == ""
        note("snapshot replaced under the node (ingest --replace)", answers=len(xs),
             promise="old or new snapshot whole, switched within a second; never a mix")
    finally:
        rig.close()


@pytest.mark.parametrize("run", RUNS)
def test_a_database_deleted_or_damaged_under_the_node_is_reported_and_served_on(tmp_path, run):
    """Invariant: the node keeps answering from what it loaded, says what is wrong in its
    status, and switches to a good database put back at the path."""
    db = constant_db(tmp_path, "a", 0.25)
    rig = Rig(tmp_path, db, time="2020-01-15", method="spline")
    try:
        assert point(rig).velocity.x == 0.25
        os.rename(db, db + ".away")
        s = wait_status(rig, lambda s: "gone" in s["database_fault"])
        assert point(rig).velocity.x == 0.25
        with open(db, "wb") as fh:  # garbage where the database was
            fh.write(random.Random(SEED + run).randbytes(8192))
        s = wait_status(rig, lambda s: "cannot be served" in s["database_fault"])
        assert "replaced by another file" in s["database_fault"]
        assert point(rig).velocity.x == 0.25
        os.remove(db)
        shutil.copyfile(constant_db(tmp_path, "c", 0.75), db)
        s = wait_status(rig, lambda s: s["reloads"] >= 1 and not s["database_fault"])
        assert point(rig).velocity.x == 0.75
        note("database deleted, then garbage at its path, then a good one, under the node",
             promise="served on from what was loaded, the fault in ~/status; a good database "
             "put back is switched to")
    finally:
        rig.close()


IN_NAMESPACE = r"""
set -e
mount -t tmpfs -o size=$SIZE tmpfs "$MNT"
cp "$SRC" "$MNT/a.db"
before=$(sha256sum < "$MNT/a.db")
set +e
"$PY" -m ocean_current_core.apps.cli ingest --quiet --db "$MNT/a.db" "$NEW" 2>"$MNT.err"
code=$?
set -e
after=$(sha256sum < "$MNT/a.db")
echo "code=$code"
[ "$before" = "$after" ] && echo same || echo changed
ls "$MNT"
cat "$MNT.err"
"""


@pytest.mark.parametrize("run", RUNS)
def test_a_full_disk_during_ingest_leaves_the_database_as_it_was(tmp_path, run):
    from nc_factory import month_file
    src = str(tmp_path / "a.db")
    with CurrentDatabase(src, create=True) as db:
        db.ingest([month_file(tmp_path, "a.nc", (0.0,), shape=(6, 40, 50))])
    new = month_file(tmp_path, "b.nc", tuple(float(d) for d in range(1, 30 + 10 * run)),
                     shape=(6, 40, 50))
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    env = dict(os.environ, SRC=src, MNT=str(mnt), NEW=new, PY=sys.executable,
               SIZE=str(os.path.getsize(src) + 400_000))
    r = subprocess.run(["unshare", "-m", "sh", "-c", IN_NAMESPACE], env=env,
                       capture_output=True, text=True, timeout=300)
    out = r.stdout
    assert "code=2" in out, (out, r.stderr)
    assert "same" in out.splitlines(), out
    errors = [x for x in out.splitlines() if "error:" in x]
    assert len(errors) == 1 and "a.db" in errors[0], out
    assert "Traceback" not in out
    note("disk full during ingest (SQLite, tmpfs in a private mount namespace)",
         promise="one-line error, exit 2, the database byte for byte as before")


# ------------------------------------------------------------------------------- kills
@pytest.mark.parametrize("run", RUNS)
def test_a_node_killed_during_a_parameter_change_restarts_to_the_same_answers(tmp_path, run):
    from rcl_interfaces.srv import SetParameters
    from ros_helpers import parameter
    db = str(tmp_path / "copy.db")
    shutil.copyfile(os.path.join(ROOT, "data", "default_cora_synthetic.db"), db)
    digest = sha(db)
    rng = np.random.default_rng(SEED + run)
    req = QueryCurrentBatch.Request(latitude=rng.uniform(20, 35, 200).tolist(),
                                    longitude=rng.uniform(110, 130, 200).tolist(),
                                    depth=rng.uniform(0, 500, 200).tolist())
    rig = Rig(tmp_path, db)
    before = rig.client.call(rig.batch, req)
    assert before.success and sum(before.valid) > 50
    change = SetParameters.Request(parameters=[parameter("method", "pchip"),
                                               parameter("time", "2020-02")])
    rig.set_params.call_async(change)
    time.sleep(random.Random(SEED + run).uniform(0.0, 0.3))
    rig.node.proc.send_signal(signal.SIGKILL)
    rig.node.proc.wait(timeout=20)
    rig.client.close()
    assert rig.node.proc.returncode == -signal.SIGKILL
    assert sha(db) == digest  # the node never writes the database
    again = Rig(tmp_path, db)
    try:
        after = again.client.call(again.batch, req)
        assert list(after.valid) == list(before.valid)
        assert np.array_equal(np.array(after.east), np.array(before.east), equal_nan=True)
        assert np.array_equal(np.array(after.north), np.array(before.north), equal_nan=True)
    finally:
        again.close()
    assert sha(db) == digest
    note("node SIGKILLed during a parameter change, then restarted",
         promise="the same answers after the restart; the database byte for byte unchanged")


@pytest.mark.parametrize("run", RUNS)
def test_a_recorder_killed_mid_recording_leaves_every_closed_split_readable(tmp_path, run):
    """Invariant: after a SIGKILL the bag reads with rosbags, holding exactly the first
    messages sent (no gap), at least every one up to the last split."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore
    from pathlib import Path

    from ros_helpers import Client
    domain = new_domain()
    bag = tmp_path / "bag"
    rec = Process([script("current_recorder"), "--output", str(bag), "--max-bag-duration",
                   "0.5"], domain)
    client = Client(domain)
    pub = client.node.create_publisher(PoseStamped, "/pose", 1000)
    try:
        assert client.wait_for(lambda: pub.get_subscription_count() > 0, timeout=STARTUP)
        sent = 0
        end = time.monotonic() + 2.2 + random.Random(SEED + run).random()
        while time.monotonic() < end:
            msg = PoseStamped()
            msg.header.stamp.sec = sent
            pub.publish(msg)
            sent += 1
            time.sleep(0.002)
        rec.proc.send_signal(signal.SIGKILL)
        rec.proc.wait(timeout=20)
    finally:
        client.close()
        rec.close()
    store = get_typestore(Stores.ROS2_JAZZY)

    def seen():
        with AnyReader([Path(bag)], default_typestore=store) as reader:
            return [store.deserialize_cdr(raw, c.msgtype).header.stamp.sec
                    for c, _, raw in reader.messages()]
    stamps = seen()
    assert len(stamps) > 100 and stamps == list(range(stamps[0], stamps[0] + len(stamps)))
    splits = len(list(bag.glob("*.mcap")))
    assert splits >= 3, splits
    os.remove(bag / "metadata.yaml")  # killed between a split's move and the list's rewrite
    r = subprocess.run([sys.executable, "-m", "ocean_current_core.apps.cli", "bag-repair",
                        str(bag)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert f"{splits} closed split(s), {len(stamps)} message(s)" in r.stdout
    assert "left out: 1 unfinished split" in r.stdout
    assert seen() == stamps
    note("recorder SIGKILLed mid-recording (splits of 0.5 s)", sent=sent, readable=len(stamps),
         promise="every message up to the last split readable with rosbags; bag-repair "
         "rebuilds the list")
