"""Archive writers are serialised (issue 20, item 2): concurrent ingests into one Zarr archive,
each a real process through the command line, lose nothing and mix nothing; the writer lock's
wait is bounded and its refusal names the holder; URLs are read-only; a URL that serves an
SQLite file says so.

``OCEAN_CURRENT_ARCHIVE_PAIRS`` sets the number of pairs of each kind (``make archive-race``
runs 50 of each); the normal suite runs a short slice. Each pair's figures go to
``archive_race.json`` in ``OCEAN_CURRENT_RELIABILITY_OUT`` (``make archive-race``:
``out/reliability/``) when the variable is set."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time

import netCDF4
import numpy as np
import pytest
from http_helpers import serving
from nc_factory import write_grid

from ocean_current_core import CurrentDatabase
from ocean_current_core.archive import ZarrArchive
from ocean_current_core.archive.lock import lock_path, writer_lock
from ocean_current_core.errors import DatabaseError

pytestmark = pytest.mark.slow  # every test here starts processes

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CLI = [sys.executable, "-m", "ocean_current_core.apps.cli"]
CAMPAIGN = "OCEAN_CURRENT_ARCHIVE_PAIRS" in os.environ
PAIRS = int(os.environ.get("OCEAN_CURRENT_ARCHIVE_PAIRS", "0"))
SHAPE = (3, 20, 24)  # depth, lat, lon; tiles of 8 columns: 9 chunks a level set per snapshot


def make_file(path, days, seed):
    """A file of one or more snapshots with data of its own (seeded) and a land patch."""
    u = np.random.default_rng(seed).normal(0, 0.3, (len(days), *SHAPE))
    u[:, :, :4, :5] = np.nan  # land
    v = np.random.default_rng(seed + 10_000).normal(0, 0.3, u.shape)
    v[np.isnan(u)] = np.nan
    return str(write_grid(path, times=tuple(days), u=u, v=v,
                          lon=10.0 + np.arange(SHAPE[2]), lat=40.0 + 0.5 * np.arange(SHAPE[1]),
                          depth=[0.0, 10.0, 50.0]))


def digest(u, v) -> str:
    """A checksum of a snapshot's arrays: which cells are valid, and their values."""
    h = hashlib.sha256()
    for a in (np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64)):
        ok = np.isfinite(a)
        h.update(ok.tobytes())
        h.update(np.where(ok, a, 0.0).tobytes())
    return h.hexdigest()


def file_digests(path, cols: int | None = None) -> dict[str, str]:
    """Each snapshot's checksum (of its first ``cols`` columns: all by default), read from
    the source file with netCDF4 directly."""
    out = {}
    with netCDF4.Dataset(path) as ds:
        times = netCDF4.num2date(ds["time"][:], ds["time"].units, only_use_cftime_datetimes=True)
        for k, t in enumerate(times):
            key = f"{t.year:04d}-{t.month:02d}-{t.day:02d}T00:00:00Z"
            out[key] = digest(np.ma.filled(ds["u"][k, :, :, :cols].astype("f8"), np.nan),
                              np.ma.filled(ds["v"][k, :, :, :cols].astype("f8"), np.nan))
    return out


def archive_digests(path) -> dict[str, str]:
    arc = ZarrArchive(path)
    return {t: digest(arc.snapshot(t).u, arc.snapshot(t).v) for t in arc.times()}


def start(*args):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([*CLI, *map(str, args)], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def finish(procs, timeout=240.0):
    out = []
    for p in procs:
        try:
            so, se = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            so, se = p.communicate()
        out.append((p.returncode, so, se))
    return out


def cli(*args):
    """The command line in a process of its own."""
    r = finish([start(*args)])[0]
    return subprocess.CompletedProcess(args, r[0], r[1], r[2])


def run(capsys, *args):
    """The command line in this process (where no second process is needed)."""
    from ocean_current_core.apps.cli import main
    capsys.readouterr()
    try:
        code = main([str(x) for x in args])
    except SystemExit as exc:  # argparse: --help, usage errors
        code = int(exc.code or 0)
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, out, err)


def record(kind, figures):
    if CAMPAIGN:
        out = os.environ["OCEAN_CURRENT_RELIABILITY_OUT"]  # conftest: temporary unless named
        os.makedirs(out, exist_ok=True)
        with open(os.path.join(out, "archive_race.json"), "a") as fh:
            fh.write(json.dumps({"kind": kind, **figures}) + "\n")


def check_pair(arc, results, expected: dict[str, str]):
    """Both processes exited 0, each reported its snapshots, none wrote a traceback; the
    archive holds exactly ``expected`` (time -> checksum of the file that wrote it)."""
    for rc, so, se in results:
        assert "Traceback" not in se, se
        assert rc == 0, se
        assert "ingested 1 file(s) into the archive" in so and "2 snapshot(s)" in so, so
    got = archive_digests(arc)
    assert sorted(got) == sorted(expected), (sorted(got), sorted(expected))
    wrong = [t for t in expected if got[t] != expected[t]]
    assert not wrong, f"snapshots holding another's data: {wrong}"
    assert not os.path.exists(lock_path(arc)), "the lock file is left behind"


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Per pair k: two files of two snapshots each (days 10k+1.. and 10k+5..), and a
    replacement for the base file's days (0, 1), all with data of their own."""
    d = tmp_path_factory.mktemp("race")
    n = max(PAIRS, 3)
    base = make_file(d / "base.nc", (0.0, 1.0), 1)
    out = {"base": base, "dir": d, "pairs": []}
    for k in range(n):
        a = make_file(d / f"a{k}.nc", (10.0 * k + 2, 10.0 * k + 3), 100 + k)
        b = make_file(d / f"b{k}.nc", (10.0 * k + 6, 10.0 * k + 7), 200 + k)
        r = make_file(d / f"r{k}.nc", (0.0, 1.0), 300 + k)
        out["pairs"].append((a, b, r))
    return out


def _fresh_base(files, name):
    arc = str(files["dir"] / name)
    ZarrArchive.ingest(arc, [files["base"]], tile=8)
    return arc


@pytest.mark.timeout(6000 if CAMPAIGN else 300)
def test_concurrent_ingests_into_one_archive_lose_nothing(files):
    n = PAIRS or 2
    t0 = time.monotonic()
    for k in range(n):
        a, b, _ = files["pairs"][k]
        arc = _fresh_base(files, f"ii{k}.zarr")
        results = finish([start("ingest", "--quiet", "--tile", 8, "--db", arc, f)
                          for f in (a, b)])
        check_pair(arc, results, {**file_digests(files["base"]), **file_digests(a),
                                  **file_digests(b)})
    record("ingest vs ingest", {"pairs": n, "seconds": round(time.monotonic() - t0, 1),
                                "lost": 0, "wrong": 0})


@pytest.mark.timeout(6000 if CAMPAIGN else 300)
def test_two_processes_creating_one_archive_both_succeed(files):
    n = PAIRS or 1
    t0 = time.monotonic()
    for k in range(n):
        a, b, _ = files["pairs"][k]
        arc = str(files["dir"] / f"cc{k}.zarr")
        results = finish([start("ingest", "--quiet", "--tile", 8, "--format", "zarr",
                                "--db", arc, f) for f in (a, b)])
        check_pair(arc, results, {**file_digests(a), **file_digests(b)})
    record("create vs create", {"pairs": n, "seconds": round(time.monotonic() - t0, 1),
                                "lost": 0, "wrong": 0})


@pytest.mark.timeout(6000 if CAMPAIGN else 300)
def test_a_replacement_and_an_ingest_at_once_keep_both(files):
    n = PAIRS or 1
    t0 = time.monotonic()
    for k in range(n):
        a, _, r = files["pairs"][k]
        arc = _fresh_base(files, f"ri{k}.zarr")
        results = finish([start("ingest", "--quiet", "--tile", 8, "--replace", "--db", arc, r),
                          start("ingest", "--quiet", "--tile", 8, "--db", arc, a)])
        check_pair(arc, results, {**file_digests(r), **file_digests(a)})
        # The base file's snapshots were all replaced: the catalog names only the two.
        assert {s["name"] for s in ZarrArchive(arc).info()["sources"]} == \
            {os.path.basename(a), os.path.basename(r)}
    record("replace vs ingest", {"pairs": n, "seconds": round(time.monotonic() - t0, 1),
                                 "lost": 0, "wrong": 0})


HOLD = r"""
import sys, time
from ocean_current_core.archive.lock import writer_lock
with writer_lock(sys.argv[1]):
    print("held", flush=True)
    time.sleep(float(sys.argv[2]))
"""


def test_a_second_writer_waits_a_bounded_time_and_is_refused_naming_the_holder(files,
                                                                              capsys):
    arc = _fresh_base(files, "held.zarr")
    from test_archive import tree_digest
    before = tree_digest(arc)
    with writer_lock(arc):
        assert os.path.exists(lock_path(arc))
        a = files["pairs"][0][0]
        r = run(capsys, "ingest", "--quiet", "--lock-wait", 0.5, "--db", arc, a)
        lines = [x for x in r.stderr.splitlines() if x.strip()]
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert f"held.zarr: another writer (pid {os.getpid()} on " in lines[0]
        assert "for the 0.5 s waited; nothing written" in lines[0]
        for command in (("delete", "--time", "2000-01-01"), ("compact",)):
            r = run(capsys, command[0], "--db", arc, "--lock-wait", 0, *command[1:])
            assert r.returncode == 2 and f"(pid {os.getpid()} on " in r.stderr, r.stderr
        r = run(capsys, "ingest", "--quiet", "--lock-wait", -1, "--db", arc, a)
        assert r.returncode == 2 and "--lock-wait must be a number of seconds, 0 or more" \
            in r.stderr
        assert tree_digest(arc) == before
    assert not os.path.exists(lock_path(arc))  # the holder removes it before letting go
    # A holder killed outright holds nothing: the kernel drops its lock with it.
    holder = subprocess.Popen([sys.executable, "-c", HOLD, arc, "60"], cwd=ROOT, text=True,
                              stdout=subprocess.PIPE)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(DatabaseError, match=rf"another writer \(pid {holder.pid} on "):
            with writer_lock(arc, 0.2):
                pass
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait(timeout=30)
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait(timeout=30)
    with writer_lock(arc, 30.0):
        pass
    assert run(capsys, "ingest", "--quiet", "--db", arc, files["pairs"][0][0]).returncode == 0
    assert len(ZarrArchive(arc).times()) == 4


def test_a_waiting_writer_writes_after_the_holder_and_keeps_its_snapshots(files):
    arc = _fresh_base(files, "wait.zarr")
    a, b, _ = files["pairs"][1]
    holder = subprocess.Popen([sys.executable, "-c", HOLD, arc, "1.5"], cwd=ROOT, text=True,
                              stdout=subprocess.PIPE)
    try:
        assert holder.stdout.readline().strip() == "held"
        r = cli("ingest", "--quiet", "--tile", 8, "--lock-wait", 120, "--db", arc, a)
    finally:
        holder.wait(timeout=60)
    assert r.returncode == 0, r.stderr
    assert archive_digests(arc) == {**file_digests(files["base"]), **file_digests(a)}


def test_urls_are_read_only(files, capsys):
    url = "http://127.0.0.1:9/a.zarr"
    with pytest.raises(DatabaseError, match=r"http://127\.0\.0\.1:9/a\.zarr: an archive over "
                                            r"HTTP is read-only; cannot write to it"):
        ZarrArchive.ingest(url, [files["base"]])
    with pytest.raises(DatabaseError, match="read-only; cannot delete from it"):
        ZarrArchive.delete(url, "2000-01-01")
    with pytest.raises(DatabaseError, match="read-only; cannot compact it"):
        ZarrArchive.compact(url)
    for command in (("ingest", files["base"]), ("delete", "--time", "2000-01-01"),
                    ("compact",)):
        r = run(capsys, command[0], "--db", url, *command[1:])
        lines = [x for x in r.stderr.splitlines() if x.strip()]
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert "over HTTP is read-only" in lines[0] and url in lines[0]


@pytest.fixture
def served(tmp_path):
    """A real HTTP server on 127.0.0.1 at an ephemeral port, serving tmp_path; stopped."""
    with serving(str(tmp_path)) as url:
        yield url


def test_an_sqlite_file_over_http_is_named_as_such(files, tmp_path, served, capsys):
    with CurrentDatabase(tmp_path / "c.db", create=True) as db:
        db.ingest([files["base"]])
    (tmp_path / "notes.txt").write_text("not a store")
    ZarrArchive.ingest(str(tmp_path / "a.zarr"), [files["base"]])
    for name, message in (
            ("c.db", "c.db: an SQLite database served over HTTP; SQLite databases are read "
                     "from a local path only"),
            ("notes.txt", "notes.txt: not a Zarr archive: no zarr.json or .zmetadata under it "
                          "(the URL serves text/plain"),
            ("none.zarr", "none.zarr: not a Zarr archive: the server answers HTTP 404")):
        r = run(capsys, "months", "--db", f"{served}/{name}")
        lines = [x for x in r.stderr.splitlines() if x.strip()]
        assert r.returncode == 2 and len(lines) == 1, r.stderr
        assert message in lines[0], lines[0]
        assert "cannot reach" not in lines[0]
    r = run(capsys, "months", "--db", f"{served}/a.zarr")  # an archive over HTTP still reads
    assert r.returncode == 0 and r.stdout.count("2000-01-0") == 2, r.stderr


def test_help_texts_name_every_kind_of_store(capsys):
    r = run(capsys, "query", "--help")
    assert "SQLite file, a Zarr archive directory, or an http(s):// URL" in \
        " ".join(r.stdout.split())
    r = run(capsys, "ingest", "--help")
    assert "an SQLite file or a local Zarr archive directory" in " ".join(r.stdout.split())
    with open(os.path.join(ROOT, "ocean_current_ros", "current_node.py")) as fh:
        node = fh.read()
    described = " ".join(node.split('("database",', 1)[1].split("),", 1)[0].split())
    assert all(kind in described for kind in ("SQLite file", "Zarr archive", "URL")), described
