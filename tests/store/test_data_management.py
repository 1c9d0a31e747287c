"""Data management (issue 20, item 9): ``delete`` removes one snapshot atomically and
``compact`` gives its space back, in both stores; a reader querying during a compaction never
gets wrong numbers; Ctrl-C (SIGINT) during either leaves the store as before or as after."""

from __future__ import annotations

import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest
from test_archive import tree_digest
from test_archive_writers import archive_digests, digest, file_digests, make_file, run

from ocean_current_core import CurrentDatabase
from ocean_current_core.archive import ZarrArchive
from ocean_current_core.errors import DatabaseError, TimeSelectionError
from ocean_current_core.snapshot import Region

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DAYS = ("2000-01-01T00:00:00Z", "2000-01-02T00:00:00Z", "2000-01-03T00:00:00Z",
        "2000-01-04T00:00:00Z")


def db_digests(path) -> dict[str, str]:
    with CurrentDatabase(path) as db:
        return {t: digest(db.snapshot(t).u, db.snapshot(t).v) for t in db.times()}


def tree_bytes(path) -> int:
    return sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(path) for f in fs)


@pytest.fixture
def four(tmp_path):
    """A file of four daily snapshots, its first day alone (the same data), and a
    replacement of days 2 and 3 with data of its own."""
    full = make_file(tmp_path / "four.nc", (0.0, 1.0, 2.0, 3.0), 7)
    first = make_file(tmp_path / "first.nc", (0.0,), 7)  # the same seed: day 0's data
    assert file_digests(first)[DAYS[0]] == file_digests(full)[DAYS[0]]
    repl = make_file(tmp_path / "repl.nc", (1.0, 2.0), 8)
    return full, first, repl


@pytest.mark.slow
@pytest.mark.parametrize("store", ["archive", "sqlite"])
def test_delete_removes_one_snapshot_and_refuses_a_time_not_there(tmp_path, four, store,
                                                                  capsys):
    full, _, _ = four
    path = str(tmp_path / ("d.zarr" if store == "archive" else "d.db"))
    assert run(capsys, "ingest", "--quiet", "--db", path, full).returncode == 0
    want = file_digests(full)
    read = archive_digests if store == "archive" else db_digests
    r = run(capsys, "delete", "--db", path, "--time", "2000-01-02")
    assert r.returncode == 0 and "deleted snapshot 2000-01-02T00:00:00Z from" in r.stdout
    del want[DAYS[1]]
    assert read(path) == want  # the others, with their own data
    m = run(capsys, "months", "--db", path)
    assert m.returncode == 0 and DAYS[1] not in m.stdout and m.stdout.count("2000-01-0") == 3
    q = run(capsys, "query", "--db", path, "--time", "2000-01-02", "--lat", 45, "--lon", 20,
            "--depth", 5)
    assert q.returncode == 2 and "no snapshot at '2000-01-02'" in q.stderr
    info = run(capsys, "info", "--db", path, "--json")
    assert json.loads(info.stdout)["sources"][0]["snapshots"] == 3
    # A time not there: one line with the count and the range, nothing changed.
    before = tree_digest(path) if store == "archive" else open(path, "rb").read()
    for time_, match in (("2000-01-02", "no snapshot at '2000-01-02' to delete; it holds 3 "
                                        "snapshot(s), 2000-01-01T00:00:00Z .. "
                                        "2000-01-04T00:00:00Z: 2000-01-01T00:00:00Z, "),
                         ("2000-01", "'2000-01' matches 3 snapshots"),
                         ("last tuesday", "")):
        r = run(capsys, "delete", "--db", path, "--time", time_)
        lines = [x for x in r.stderr.splitlines() if x.strip()]
        assert r.returncode == 2 and len(lines) == 1 and match in lines[0], r.stderr
    after = tree_digest(path) if store == "archive" else open(path, "rb").read()
    assert after == before
    # The library refuses alike.
    if store == "archive":
        with pytest.raises(TimeSelectionError, match=r"d\.zarr: no snapshot at '1999-12' to "):
            ZarrArchive.delete(path, "1999-12")
    else:
        with CurrentDatabase(path) as db, pytest.raises(TimeSelectionError,
                                                        match=r"d\.db: no snapshot at "):
            db.delete("1999-12")
    # Every snapshot deleted: an empty store, listed as such, still a store.
    for t in (DAYS[0], DAYS[2], DAYS[3]):
        assert run(capsys, "delete", "--db", path, "--time", t).returncode == 0
    assert run(capsys, "months", "--db", path).stdout.strip().endswith("no snapshots")
    assert json.loads(run(capsys, "info", "--db", path, "--json").stdout)["sources"] == []
    r = run(capsys, "delete", "--db", path, "--time", DAYS[0])
    assert r.returncode == 2 and "it holds no snapshot; nothing changed" in r.stderr


def test_a_reader_that_opened_before_a_delete_reads_its_snapshot_after_later_ingests(
        tmp_path, four):
    """A deleted snapshot's slot is never written again: a reader that opened before the
    delete (it still maps the time to that slot) reads the deleted snapshot's own data after a
    later ingest, not the new snapshot's."""
    full, _, repl = four
    path = str(tmp_path / "s.zarr")
    ZarrArchive.ingest(path, [full], tile=8)
    old = ZarrArchive(path)
    ZarrArchive.delete(path, DAYS[3])  # the highest slot
    ZarrArchive.ingest(path, [make_file(tmp_path / "new.nc", (9.0,), 99)], tile=8)
    ZarrArchive.ingest(path, [repl], replace=True)
    want = file_digests(full)
    for t in DAYS:
        s = old.read_region(t, Region(0, 20, 0, 24))
        assert digest(s.u, s.v) == want[t], t
    assert sorted(ZarrArchive(path).times()) == [DAYS[0], DAYS[1], DAYS[2],
                                                 "2000-01-10T00:00:00Z"]


@pytest.mark.slow
@pytest.mark.parametrize("store", ["archive", "sqlite"])
def test_compact_returns_the_size_to_what_the_live_snapshots_need(tmp_path, four, store,
                                                                  capsys):
    full, first, repl = four
    big = store == "archive"
    path = str(tmp_path / ("c.zarr" if big else "c.db"))
    fresh = str(tmp_path / ("fresh.zarr" if big else "fresh.db"))
    size = tree_bytes if big else (lambda p: os.path.getsize(p) + (
        os.path.getsize(p + "-wal") if os.path.exists(p + "-wal") else 0))
    assert run(capsys, "ingest", "--quiet", "--tile", 8, "--db", path, full).returncode == 0
    assert run(capsys, "ingest", "--quiet", "--tile", 8, "--replace", "--db", path,
               repl).returncode == 0
    assert run(capsys, "delete", "--db", path, "--time", DAYS[3]).returncode == 0
    live = {DAYS[0]: file_digests(full)[DAYS[0]], **file_digests(repl)}
    read = archive_digests if big else db_digests
    assert read(path) == live
    before = size(path)
    r = run(capsys, "compact", "--db", path)
    assert r.returncode == 0 and f"compacted {path}: " in r.stdout, r.stderr
    assert ("3 dead slot(s) dropped" if big else "VACUUM") in r.stdout
    after = size(path)
    # The same live snapshots ingested into a new store, and nothing else.
    assert run(capsys, "ingest", "--quiet", "--tile", 8, "--db", fresh, first,
               repl).returncode == 0
    want = size(fresh)
    figures = {"store": store, "before": before, "after": after, "fresh": want}
    with capsys.disabled():
        print(f"compact {json.dumps(figures)}")
    assert read(path) == live == read(fresh)
    assert after < before
    # No more than a store that never held the dead snapshots (VACUUM packs the pages
    # tighter than ingest's page splits leave them: smaller is right too).
    assert after <= 1.05 * want, figures
    if big:  # only the live slots' chunks are left
        slots = sorted(int(e) for e in os.listdir(os.path.join(path, "u", "c")))
        assert slots == sorted(ZarrArchive(path)._map.values())
        r = run(capsys, "compact", "--db", path)
        assert r.returncode == 0 and "nothing to drop, already compact" in r.stdout


READER = r"""
import json, os, sys, time
sys.path[:0] = [os.path.join(sys.argv[1], "tests"), os.path.join(sys.argv[1], "tests", "archive")]
from test_archive_writers import digest
from ocean_current_core.archive import ZarrArchive
from ocean_current_core.errors import DatabaseError
from ocean_current_core.snapshot import Region
path, stop = sys.argv[2], sys.argv[3]
want = json.loads(sys.argv[4])      # time -> {checksum of the old data, of the new}
old = ZarrArchive(path)             # opened before the replacement: maps to the old slots
print("open", flush=True)
sys.stdin.readline()                # the replacement is committed: go
counts = {"old_right": 0, "old_refused": 0, "fresh_right": 0, "live_right": 0, "wrong": 0,
          "other_error": 0, "first": time.time()}
tile = Region(0, 20, 0, 23)         # not the whole grid: read from the chunks, never cached
def check(arc, t, right):
    try:
        s = arc.read_region(t, tile)
    except DatabaseError as exc:
        if "compacted since it was opened" in str(exc) and arc is old:
            return "old_refused"
        counts.setdefault("errors", []).append(str(exc)[:200])
        return "other_error"
    return right if digest(s.u, s.v) == want[t][right] else "wrong"
last = False
for _ in range(100000):
    last = os.path.exists(stop)
    for t in want:
        key = "live" if want[t]["live"] else "old"
        counts[check(old, t, key + "_right")] += 1
        counts[check(ZarrArchive(path), t, "fresh_right")] += 1
    if last:
        break
counts["last"] = time.time()
counts["final_old"] = {t: check(old, t, ("live" if want[t]["live"] else "old") + "_right")
                       for t in want}
print(json.dumps(counts), flush=True)
"""


@pytest.mark.slow
def test_a_reader_during_compact_never_gets_wrong_numbers(tmp_path):
    """A reader process holds an archive opened before a replacement (so it maps the
    replaced times to slots that compaction drops) and reads, during the compaction, every
    time through that old handle and through a fresh one each round: each read is the right
    data (checksum against the file) or, for a dropped slot, the one-line refusal."""
    days = tuple(float(d) for d in range(12))
    old_file = make_file(tmp_path / "old.nc", days, 21)
    new_file = make_file(tmp_path / "new.nc", days[:8], 22)  # the first 8 replaced
    path = str(tmp_path / "r.zarr")
    ZarrArchive.ingest(path, [old_file], tile=4)  # small tiles: many chunks to drop
    old, new = file_digests(old_file, 23), file_digests(new_file, 23)
    want = {t: {"live_right": old[t], "old_right": old[t], "fresh_right": new.get(t, old[t]),
                "live": t not in new} for t in old}
    stop = tmp_path / "stop"
    proc = subprocess.Popen([sys.executable, "-c", READER, ROOT, path, str(stop),
                             json.dumps(want)], cwd=ROOT, text=True, stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        assert proc.stdout.readline().strip() == "open", proc.stderr.read()
        ZarrArchive.ingest(path, [new_file], replace=True)
        proc.stdin.write("go\n")
        proc.stdin.flush()
        time.sleep(0.5)  # let it read before the compaction too (not asserted on)
        started = time.time()
        result = ZarrArchive.compact(path)
        ended = time.time()
        stop.write_text("")
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    assert proc.returncode == 0, err
    counts = json.loads(out.strip().splitlines()[-1])
    print(f"reader during compact: {json.dumps(counts)}; compact {started:.3f}..{ended:.3f}, "
          f"{result}")
    assert result["slots_dropped"] == 8
    assert counts["wrong"] == 0 and counts["other_error"] == 0, counts
    assert counts["fresh_right"] > 0 and counts["live_right"] > 0
    # After the compaction the old handle refuses the dropped slots and reads the live ones.
    assert counts["final_old"] == {t: ("old_refused" if t in new else "live_right")
                                   for t in want}


@pytest.mark.slow
def test_a_writer_during_compact_waits_and_both_complete(tmp_path, four):
    full, _, repl = four
    path = str(tmp_path / "w.zarr")
    ZarrArchive.ingest(path, [full], tile=4)
    ZarrArchive.ingest(path, [repl], tile=4, replace=True)
    extra = make_file(tmp_path / "extra.nc", (20.0, 21.0), 5)
    env = dict(os.environ, PYTHONPATH=ROOT)
    proc = subprocess.Popen([sys.executable, "-m", "ocean_current_core.apps.cli", "ingest",
                             "--quiet", "--db", path, extra], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        dropped = 0
        for _ in range(50):  # compactions while the writer starts, writes and commits
            dropped += ZarrArchive.compact(path)["slots_dropped"]
            if proc.poll() is not None:
                break
            time.sleep(0.1)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    assert proc.returncode == 0 and "2 snapshot(s)" in out, err
    ZarrArchive.compact(path)
    assert dropped == 2
    assert archive_digests(path) == {DAYS[0]: file_digests(full)[DAYS[0]],
                                     DAYS[3]: file_digests(full)[DAYS[3]],
                                     **file_digests(repl), **file_digests(extra)}


INTERRUPTED = r"""
import sys
from ocean_current_core.apps.cli import main
import ocean_current_core.archive, ocean_current_core.store  # everything imported first
print("ready", flush=True)
sys.stdin.readline()
try:
    code = main(sys.argv[1:])
except KeyboardInterrupt:  # in main's set-up (its parser), before its own handler: not the
    code = 130             # store's concern, which is what this test is about
sys.exit(code)
"""


def interrupt(args, delay):
    """Run the command line in a process of its own and SIGINT it ``delay`` s after it has
    been told to start (everything imported before). Its exit: 0 (done before the signal),
    130 (interrupted), or -SIGINT (the signal came in the interpreter's shutdown, after the
    command had returned, where Python's default handler ends the process)."""
    proc = subprocess.Popen([sys.executable, "-c", INTERRUPTED, *map(str, args)], cwd=ROOT,
                            text=True, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    try:
        assert proc.stdout.readline().strip() == "ready"
        proc.stdin.write("go\n")
        proc.stdin.flush()
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    assert "Traceback" not in err, err
    return proc.returncode, out, err


def sqlite_state(path):
    """The snapshots, and the proof that the store is whole: quick_check, no row of a
    snapshot that is not there, as many rows as the snapshots' valid cells."""
    c = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        assert c.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        orphans = c.execute("SELECT count(*) FROM current WHERE snapshot_id NOT IN "
                            "(SELECT id FROM snapshot)").fetchone()[0]
        rows = c.execute("SELECT count(*) FROM current").fetchone()[0]
        cells = c.execute("SELECT coalesce(sum(valid_cells), 0) FROM snapshot").fetchone()[0]
        sources = c.execute("SELECT count(*) FROM source_file WHERE id NOT IN "
                            "(SELECT source_id FROM snapshot)").fetchone()[0]
        assert orphans == 0 and rows == cells and sources == 0
        return sorted(t for (t,) in c.execute("SELECT time FROM snapshot"))
    finally:
        c.close()


TRIALS = int(os.environ.get("OCEAN_CURRENT_INTERRUPT_TRIALS", "2"))


@pytest.mark.slow
def test_sigint_during_an_sqlite_delete_or_compact_leaves_it_before_or_after(tmp_path):
    """Four snapshots of 48 000 cells: a delete is one transaction of that many rows, so
    SIGINT lands inside it as well as before and after."""
    from nc_factory import write_grid
    u = np.random.default_rng(40).normal(0, 0.3, (4, 10, 60, 80))
    big = str(write_grid(tmp_path / "big.nc", times=(0.0, 1.0, 2.0, 3.0), u=u, v=-u,
                         lon=np.arange(80.0), lat=np.arange(60.0) * 0.5,
                         depth=np.arange(10.0) * 10))
    rng = random.Random(20)
    path = str(tmp_path / "i.db")
    with CurrentDatabase(path, create=True) as db:
        db.ingest([big])
    times = sqlite_state(path)
    want = db_digests(path)
    seen = {"before": 0, "after": 0}
    for _ in range(TRIALS):
        target = times[-1]
        code, _, err = interrupt(["delete", "--db", path, "--time", target],
                                 rng.uniform(0.0, 1.0))
        now = sqlite_state(path)
        assert now in (times, [t for t in times if t != target]), now
        assert code in (0, 130, -signal.SIGINT), err
        state = "after" if target not in now else "before"
        assert (code == 0) <= (state == "after")  # exit 0 only if it was done
        seen[state] += 1
        if state == "after":
            times = now
            del want[target]
            if len(times) == 1:
                break
        code, _, err = interrupt(["compact", "--db", path], rng.uniform(0.0, 0.5))
        assert code in (0, 130, -signal.SIGINT), err
        assert sqlite_state(path) == times
    print(f"sqlite delete under SIGINT: {seen}")
    assert db_digests(path) == want


@pytest.mark.slow
def test_sigint_during_an_archive_delete_or_compact_leaves_it_before_or_after(tmp_path):
    rng = random.Random(21)
    days = tuple(float(d) for d in range(10))
    path = str(tmp_path / "i.zarr")
    ZarrArchive.ingest(path, [make_file(tmp_path / "a.nc", days, 31)], tile=2)
    repl = make_file(tmp_path / "b.nc", days, 32)
    ZarrArchive.ingest(path, [repl], tile=2, replace=True)  # 10 dead slots, 600 chunks each
    want = file_digests(repl)
    seen = {"before": 0, "after": 0, "compact_interrupted": 0}
    for _ in range(TRIALS):
        code, _, err = interrupt(["compact", "--db", path], rng.uniform(0.0, 0.8))
        assert code in (0, 130, -signal.SIGINT), err
        seen["compact_interrupted"] += code == 130
        assert archive_digests(path) == want  # what it holds is what it held, always
        target = sorted(want)[0]
        code, _, err = interrupt(["delete", "--db", path, "--time", target],
                                 rng.uniform(0.0, 0.3))
        assert code in (0, 130, -signal.SIGINT), err
        got = archive_digests(path)
        if target in got:
            assert got == want and code != 0
            seen["before"] += 1
        else:
            del want[target]
            assert got == want
            seen["after"] += 1
    print(f"archive under SIGINT: {seen}")
    ZarrArchive.compact(path)  # an interrupted compaction is finished by the next
    assert sorted(int(e) for e in os.listdir(os.path.join(path, "u", "c"))) == \
        sorted(ZarrArchive(path)._map.values())
    assert not [f for d, _, fs in os.walk(path) for f in fs if f.endswith(".partial")]
    assert not os.path.exists(path + ".lock")


@pytest.mark.slow
def test_compact_and_delete_refuse_what_they_cannot_manage(tmp_path, capsys):
    (tmp_path / "plain").mkdir()
    r = run(capsys, "compact", "--db", tmp_path / "plain")
    assert r.returncode == 2 and "a directory that is not a Zarr archive" in r.stderr
    r = run(capsys, "delete", "--db", tmp_path / "none.db", "--time", "2000-01")
    assert r.returncode == 2 and "none.db: no such database" in r.stderr
    assert not (tmp_path / "none.db").exists()
    with pytest.raises(DatabaseError, match=r"plain: not a Zarr archive"):
        ZarrArchive.compact(str(tmp_path / "plain"))
    np.testing.assert_equal(os.listdir(tmp_path / "plain"), [])
