"""The Zarr archive, a second backend of the source protocol (first slice of issue 11): the
same answers as the SQLite store, region reads that touch only their chunks, refusals, and a
commit point that a killed ingest cannot break."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from nc_factory import global_file, month_file, write_grid

from ocean_current_core import CurrentDatabase, current_field
from ocean_current_core.archive import ZarrArchive, is_archive
from ocean_current_core.errors import DatabaseError, InputFileError, SnapshotExistsError
from ocean_current_core.interpolation import METHODS
from ocean_current_core.snapshot import Region

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    """The default dataset's three months in the SQLite store and in an archive with small
    tiles (16 x 16 columns), so that many points fall near tile edges."""
    import glob
    d = tmp_path_factory.mktemp("arc")
    files = sorted(glob.glob(os.path.join(ROOT, "data", "cora_synthetic_*.nc")))
    assert len(files) == 3
    ZarrArchive.ingest(str(d / "a.zarr"), files, tile=16)
    return ZarrArchive(str(d / "a.zarr")), CurrentDatabase(os.path.join(
        ROOT, "data", "default_cora_synthetic.db"))


@pytest.mark.slow
@pytest.mark.parametrize("method", METHODS)
def test_the_archive_answers_as_the_sqlite_store(both, method):
    arc, db = both
    assert arc.times() == db.times() and is_archive(arc.path)
    snap = db.snapshot()
    rng = np.random.default_rng(7)
    n = 5000
    lat = rng.uniform(snap.lat[0], snap.lat[-1], n)
    lon = rng.uniform(snap.lon[0], snap.lon[-1], n)
    # Points on and next to the tile edges (every 16th column) and corners.
    edge_i = np.arange(0, snap.lon.size, 16)
    edge_j = np.arange(0, snap.lat.size, 16)
    lon[:400] = np.repeat(snap.lon[edge_i], 400 // edge_i.size + 1)[:400] + \
        rng.choice([-1e-7, 0.0, 1e-7], 400)
    lat[400:800] = np.repeat(snap.lat[edge_j], 400 // edge_j.size + 1)[:400]
    z = rng.uniform(0, 3000, n)
    for time_arg, mode in (("2020-02", "none"), ("2020-02-01T00:00:00Z", "linear")):
        fa = current_field(arc, time_arg, time_interpolation=mode)
        fb = current_field(db, time_arg, time_interpolation=mode)
        ua, va = fa.velocity(lat, lon, z, method)
        ub, vb = fb.velocity(lat, lon, z, method)
        np.testing.assert_allclose(ua, ub, rtol=0, atol=1e-12, equal_nan=True)
        np.testing.assert_allclose(va, vb, rtol=0, atol=1e-12, equal_nan=True)
        for k in range(0, n, 97):
            try:
                b = fb.velocity(float(lat[k]), float(lon[k]), float(z[k]), method)
            except Exception as exc:  # the same refusal from both
                with pytest.raises(type(exc)):
                    fa.velocity(float(lat[k]), float(lon[k]), float(z[k]), method)
                continue
            assert fa.velocity(float(lat[k]), float(lon[k]), float(z[k]), method) == \
                pytest.approx(b, abs=1e-12)


def test_a_region_reads_only_its_chunks(both, tmp_path):
    import shutil
    arc, _ = both
    copy = tmp_path / "c.zarr"
    shutil.copytree(arc.path, copy)
    # Damage a chunk far from the region: the region still reads, the whole grid says which.
    chunks = sorted((copy / "u" / "c").rglob("*"))
    far = [c for c in chunks if c.is_file() and c.parts[-2:] == ("6", "6")]
    assert far, "no chunk (…, 6, 6)"
    for c in far:
        c.write_bytes(b"\x00garbage" * 10)
    a = ZarrArchive(str(copy))
    t = a.times()[0]
    region = Region(0, 16, 0, 16)
    part = a.read_region(t, region)
    np.testing.assert_array_equal(part.u, arc.read_region(t, region).u)
    with pytest.raises(DatabaseError, match=r"c\.zarr: cannot read snapshot"):
        a.snapshot(t)


def test_repeated_times_are_refused_and_replacement_gets_a_new_slot(tmp_path):
    path = str(tmp_path / "r.zarr")
    a = month_file(tmp_path, "a.nc", (0.0,), value=0.25)
    b = month_file(tmp_path, "b.nc", (0.0,), value=0.5)
    ZarrArchive.ingest(path, [a])
    token = ZarrArchive(path).change_token("2000-01-01T00:00:00Z")
    with pytest.raises(SnapshotExistsError, match=r"b\.nc: snapshot 2000-01-01T00:00:00Z is "
                                                  r"already in .*r\.zarr; use --replace"):
        ZarrArchive.ingest(path, [b])
    ZarrArchive.ingest(path, [b], replace=True)
    arc = ZarrArchive(path)
    assert arc.change_token("2000-01-01T00:00:00Z") != token
    assert np.all(arc.snapshot().u[np.isfinite(arc.snapshot().u)] == 0.5)
    assert [s["name"] for s in arc.info()["sources"]] == ["b.nc"]
    other = write_grid(tmp_path / "o.nc", lon=[1.0, 2.0], times=(40.0,))
    with pytest.raises(InputFileError, match=r"o\.nc: not on the grid of .*r\.zarr \(2 x 3 "
                                             r"against 4 x 3 columns x rows\)"):
        ZarrArchive.ingest(path, [str(other)])
    (tmp_path / "plain").mkdir()
    (tmp_path / "plain" / "x.txt").write_text("x")
    with pytest.raises(DatabaseError, match="not a Zarr archive"):
        ZarrArchive(str(tmp_path / "plain"))
    with pytest.raises(DatabaseError, match="exists and is not a Zarr archive"):
        ZarrArchive.ingest(str(tmp_path / "plain"), [a])


KILLED = r"""
import sys
from ocean_current_core.archive import ZarrArchive
ZarrArchive.ingest(sys.argv[1], sys.argv[2:], progress=lambda m: print(m, flush=True))
"""


def tree_digest(path) -> str:
    h = hashlib.sha256()
    for dirpath, _, files in sorted(os.walk(path)):
        for f in sorted(files):
            p = os.path.join(dirpath, f)
            h.update(p.encode() + open(p, "rb").read())
    return h.hexdigest()


@pytest.mark.slow
def test_a_killed_ingest_leaves_the_archive_as_it_was(tmp_path):
    path = str(tmp_path / "k.zarr")
    first = month_file(tmp_path, "first.nc", (0.0,), shape=(6, 40, 50))
    ZarrArchive.ingest(path, [first], tile=8)
    before = ZarrArchive(path)
    u_before = before.snapshot().u.copy()
    # Many snapshots: the writer is killed after it has written some of their chunks.
    big = month_file(tmp_path, "big.nc", tuple(float(d) for d in range(1, 61)),
                     shape=(6, 40, 50))
    proc = subprocess.Popen([sys.executable, "-c", KILLED, path, big], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        lines = 0
        end = time.monotonic() + 60
        while lines < 3 and time.monotonic() < end:  # three snapshots written, not committed
            if proc.stdout.readline():
                lines += 1
        assert lines == 3, proc.stderr.read()
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    after = ZarrArchive(path)
    assert after.times() == before.times() == ["2000-01-01T00:00:00Z"]
    np.testing.assert_array_equal(after.snapshot().u, u_before)
    # And the next ingest goes in cleanly over the leftovers.
    ZarrArchive.ingest(path, [big], tile=8)
    assert len(ZarrArchive(path).times()) == 61


# ---------------------------------------------------------------------------- tiles
from ocean_current_core.tiles import TiledField, tiled_field  # noqa: E402


@pytest.mark.slow
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("tile", [(16, 16), (7, 11)])
def test_tiles_give_the_whole_grids_answers(both, method, tile):
    arc, db = both
    snap = db.snapshot()
    rng = np.random.default_rng(11)
    n = 4000
    lat = rng.uniform(snap.lat[0], snap.lat[-1], n)
    lon = rng.uniform(snap.lon[0], snap.lon[-1], n)
    # On tile edges and corners: the columns and rows where tiles meet.
    lon[:500] = snap.lon[np.arange(0, snap.lon.size, tile[1])][rng.integers(0, 5, 500)]
    lat[:500] = snap.lat[np.arange(0, snap.lat.size, tile[0])][rng.integers(0, 5, 500)]
    lon[500:800] = snap.lon[np.arange(tile[1], snap.lon.size, tile[1]) - 1][
        rng.integers(0, 3, 300)] + 0.25
    z = rng.uniform(0, 3000, n)
    for src in (arc, db):
        for time_arg, mode in (("2020-03", "none"), ("2020-02-20T00:00:00Z", "linear")):
            whole = current_field(src, time_arg, time_interpolation=mode)
            tiled = tiled_field(src, time_arg, time_interpolation=mode, tile=tile)
            assert isinstance(tiled, TiledField)
            ut, vt = tiled.velocity(lat, lon, z, method)
            uw, vw = whole.velocity(lat, lon, z, method)
            np.testing.assert_allclose(ut, uw, rtol=0, atol=1e-12, equal_nan=True)
            np.testing.assert_allclose(vt, vw, rtol=0, atol=1e-12, equal_nan=True)
            for k in range(0, 800, 41):
                try:
                    w = whole.velocity(float(lat[k]), float(lon[k]), float(z[k]), method)
                except Exception as exc:
                    with pytest.raises(type(exc)):
                        tiled.velocity(float(lat[k]), float(lon[k]), float(z[k]), method)
                    continue
                assert tiled.velocity(float(lat[k]), float(lon[k]), float(z[k]), method) == \
                    pytest.approx(w, abs=1e-12)


def test_only_the_tiles_a_query_needs_are_read(both):
    arc, _ = both
    from ocean_current_core import MemoryBudget
    field = tiled_field(arc, "2020-01", tile=(16, 16), budget=MemoryBudget(2 ** 28))
    snap = arc.snapshot("2020-01")
    # Points in one tile only: one tile read, whatever the number of points.
    lat = np.full(50, float(snap.lat[3])) + np.linspace(0, 0.5, 50)
    lon = np.full(50, float(snap.lon[3])) + np.linspace(0, 0.5, 50)
    field.velocity(lat, lon, np.full(50, 10.0), "spline")
    assert field.tiles.reads == 1
    field.velocity(lat, lon, np.full(50, 20.0), "spline")
    assert field.tiles.reads == 1  # kept in the budget


@pytest.mark.parametrize("method", METHODS)
def test_a_global_grid_is_tiled_across_its_seam(tmp_path, method):
    nc = global_file(tmp_path)  # 18 columns; the seam cell is 340 -> 360
    with CurrentDatabase(tmp_path / "g.db", create=True) as db:
        db.ingest([str(nc)])
        whole = current_field(db)
        tiled = tiled_field(db, tile=(2, 5))
        q_lon = np.array([345.0, -5.0, 359.999, 0.0, 725.0, 100.0, 339.0])
        q_lat = np.array([5.0, -3.0, 15.0, 0.0, 12.0, -9.0, 19.0])
        q_z = np.array([10.0, 60.0, 150.0, 0.0, 199.0, 30.0, 100.0])
        ut, vt = tiled.velocity(q_lat, q_lon, q_z, method)
        uw, vw = whole.velocity(q_lat, q_lon, q_z, method)
        np.testing.assert_allclose(ut, uw, rtol=0, atol=1e-12)
        assert np.isfinite(ut).all()
        for k in range(q_lon.size):
            assert tiled.velocity(float(q_lat[k]), float(q_lon[k]), float(q_z[k]), method) == \
                pytest.approx((uw[k], vw[k]), abs=1e-12)


# ---------------------------------------------------------------------------- the commands
CLI = [sys.executable, "-m", "ocean_current_core.apps.cli"]


def cli(*args):
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)


@pytest.mark.slow
def test_the_commands_work_on_an_archive_as_on_the_database(tmp_path, default_db_path):
    import glob
    files = sorted(glob.glob(os.path.join(ROOT, "data", "cora_synthetic_*.nc")))
    arc = tmp_path / "c.zarr"
    r = cli("ingest", "--quiet", "--db", arc, "--tile", 32, *files)
    assert r.returncode == 0, r.stderr
    assert "3 snapshot(s)" in r.stdout and is_archive(str(arc))
    q = ("query", "--time", "2020-02", "--lat", 30.2, "--lon", 131.3, "--depth", 55, "--json")
    a = cli(q[0], "--db", arc, *q[1:])
    b = cli(q[0], "--db", default_db_path, *q[1:])
    assert a.returncode == b.returncode == 0
    ja, jb = json.loads(a.stdout), json.loads(b.stdout)
    assert (ja.pop("source"), jb.pop("source")) == (str(arc), str(default_db_path))
    assert ja == jb
    m = cli("months", "--db", arc)
    assert m.returncode == 0 and m.stdout.count("241774 cells") == 3
    i = cli("info", "--db", arc)
    assert i.returncode == 0 and "zarr archive" in i.stdout and "SYNTHETIC" in i.stdout
    # (bench refusing an archive: tests/test_bench.py, as `make bench` runs it)


@pytest.mark.slow
def test_archive_ingest_refusals_leave_nothing_behind(tmp_path):
    good = month_file(tmp_path, "a.nc", (0.0,))
    r = cli("ingest", "--db", tmp_path / "new.zarr", good, str(tmp_path / "missing.nc"))
    assert r.returncode == 2 and "missing.nc: no such file" in r.stderr
    assert not (tmp_path / "new.zarr").exists()  # a failed first ingest leaves no archive
    db = tmp_path / "x.db"
    assert cli("ingest", "--quiet", "--db", db, good).returncode == 0
    r = cli("ingest", "--db", db, "--format", "zarr", good)
    assert r.returncode == 2 and "--format zarr, but" in r.stderr
    arc = tmp_path / "y.zarr"
    assert cli("ingest", "--quiet", "--db", arc, good).returncode == 0
    r = cli("ingest", "--db", arc, "--format", "sqlite", good)
    assert r.returncode == 2 and "--format sqlite, but" in r.stderr
    # Content decides, not the name: an archive named like a database file is an archive.
    renamed = tmp_path / "looks_like.db"
    os.rename(arc, renamed)
    r = cli("months", "--db", renamed)
    assert r.returncode == 0 and "2000-01-01T00:00:00Z" in r.stdout


def test_a_float_on_an_archive_drifts_as_on_the_database(both):
    from ocean_current_core.field import TimeVaryingCurrent
    from ocean_current_core.floatsim import FloatParameters, simulate
    from ocean_current_core.tiles import TiledTimeVaryingCurrent, time_varying
    from ocean_current_core.times import epoch_seconds
    arc, db = both
    tiled = time_varying(arc, "linear")
    assert isinstance(tiled, TiledTimeVaryingCurrent)
    whole = TimeVaryingCurrent(db, "linear")
    rng = np.random.default_rng(5)
    e0, e1 = epoch_seconds(db.times()[0]), epoch_seconds(db.times()[-1])
    for _ in range(200):
        lat, lon = rng.uniform(10, 40), rng.uniform(110, 145)
        z, e = rng.uniform(0, 500), rng.uniform(e0, e1)
        try:
            expected = whole.velocity(lat, lon, z, e, "spline")
        except Exception as exc:
            with pytest.raises(type(exc)):
                tiled.velocity(lat, lon, z, e, "spline")
            continue
        assert tiled.velocity(lat, lon, z, e, "spline") == pytest.approx(expected, abs=1e-12)
    params = FloatParameters(drift_s=3600.0, surface_s=300.0)
    ta = simulate(tiled, params, (29.0, 118.0), e0, 1, "pchip", dt=10.0)
    tb = simulate(whole, params, (29.0, 118.0), e0, 1, "pchip", dt=10.0)
    assert not ta.stopped and len(ta.rows) == len(tb.rows)
    np.testing.assert_allclose(np.array([r[:8] for r in ta.rows], dtype=float),
                               np.array([r[:8] for r in tb.rows], dtype=float),
                               rtol=0, atol=1e-9)


IN_NAMESPACE = r"""
set -e
mount -t tmpfs -o size=$SIZE tmpfs "$MNT"
cp -r "$SRC" "$MNT/a.zarr"
cd "$ROOT"
before=$(cd "$MNT" && find a.zarr -type f | sort | xargs sha256sum | sha256sum)
if [ "$READONLY" = 1 ]; then mount -o remount,ro "$MNT"; fi
set +e
"$PY" -m ocean_current_core.apps.cli ingest --quiet --db "$MNT/a.zarr" "$NEW" 2>"$MNT.err"
code=$?
set -e
after=$(cd "$MNT" && find a.zarr -type f | sort | xargs sha256sum | sha256sum)
echo "code=$code"
[ "$before" = "$after" ] && echo same || echo changed
cat "$MNT.err"
"""


@pytest.mark.slow
@pytest.mark.parametrize("case", ["read-only", "disk-full"])
def test_a_write_that_cannot_happen_leaves_the_archive_as_it_was(tmp_path, case):
    path = str(tmp_path / "a.zarr")
    ZarrArchive.ingest(path, [month_file(tmp_path, "a.nc", (0.0,), shape=(6, 40, 50))], tile=8)
    new = month_file(tmp_path, "b.nc", tuple(float(d) for d in range(1, 40)),
                     shape=(6, 40, 50))
    size = sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(path) for f in fs)
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    env = dict(os.environ, SRC=path, MNT=str(mnt), NEW=new, ROOT=ROOT, PY=sys.executable,
               READONLY="1" if case == "read-only" else "0",
               SIZE=str(size + 600_000 if case == "disk-full" else 10_000_000))
    r = subprocess.run(["unshare", "-m", "sh", "-c", IN_NAMESPACE], env=env,
                       capture_output=True, text=True, timeout=300)
    out = r.stdout
    assert "code=2" in out, (out, r.stderr)
    assert "same" in out.splitlines(), out  # byte for byte what it was
    errors = [x for x in out.splitlines() if "error:" in x]
    assert len(errors) == 1 and "a.zarr: cannot write the archive" in errors[0], out
    assert "Traceback" not in out


@pytest.mark.slow
def test_whole_grid_tools_take_a_box_and_refuse_beyond_the_budget(both, tmp_path):
    arc, db = both
    for src in (arc.path, db.path):
        r = cli("validate", "--db", src, "--methods", "trilinear", "--cache-mb", 16)
        assert r.returncode == 2, r.stderr
        line = [x for x in r.stderr.splitlines() if "error:" in x]
        assert len(line) == 1 and "101 x 123 columns x 35 levels" in line[0] and \
            "over the memory budget of 16 MB; give a smaller --box" in line[0]
        r = cli("validate", "--db", src, "--methods", "trilinear", "--cache-mb", 16,
                "--box", "20,25,120,126", "--json")
        assert r.returncode == 0, r.stderr
        import json
        grid = json.loads(r.stdout)["grid"]
        # The nodes enclosing the box: a 0.5-degree grid, 5 x 6 degrees from node to node.
        assert (grid["n_lat"], grid["n_lon"]) == (11, 13)
    r = cli("report", "--db", arc.path, "--box", "20,25,120,126", "--out", tmp_path / "rep",
            "--float-cycles", 1)
    assert r.returncode == 0, r.stderr
    page = " ".join((tmp_path / "rep" / "index.html").read_text().split())
    assert "grid 13 x 11 x 35 (lon x lat x depth)" in page
    r = cli("validate", "--db", db.path, "--box", "0,1,0,1")
    assert r.returncode == 2 and "--box 0,1,0,1: outside the data" in r.stderr


# ---------------------------------------------------------------------------- prefetch
class SlowSource:
    """An archive whose region reads take ``delay`` seconds (a slow server), gated by an
    event so that the test decides when a read may finish."""

    def __init__(self, inner, gate):
        self.inner, self.gate = inner, gate
        self.budget = inner.budget

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def read_region(self, time, region):
        assert self.gate.wait(30), "the test never opened the gate"
        return self.inner.read_region(time, region)


def test_the_prefetcher_loads_ahead_and_a_query_waits_only_so_long(both):
    import threading as th

    from ocean_current_core import MemoryBudget
    from ocean_current_core.prefetch import Prefetcher
    from ocean_current_core.tiles import TileSet
    arc, _ = both
    t = arc.times()[0]
    tok = arc.change_token(t)
    gate = th.Event()
    slow = SlowSource(ZarrArchive(arc.path, budget=MemoryBudget(2 ** 28)), gate)
    tiles = TileSet(slow, t, (16, 16), slow.budget)
    pre = Prefetcher(tiles, lead_m=1_000_000.0)
    try:
        key = (t, tok, "spline", 1, 1)
        assert not pre.ready(key, wait_s=0.05)  # the read is held: not ready, no stall
        gate.set()
        assert pre.ready(key, wait_s=30.0) and tiles.is_loaded(*key)
        # Ahead: 1000 km east of a point in tile (1, 1) (0.5-degree columns) reaches tile (1, 2).
        lat, lon = float(arc.grid(t).lat[20]), float(arc.grid(t).lon[20])
        n = pre.ahead([t], [tok], "spline", lat, lon, 0.0, 0.0, 1.0, 0.0)
        assert n >= 1
        # Wait for the state asserted (the tile loaded and counted), not for the queue to
        # empty: the worker takes a tile off the queue before it has loaded it.
        end = time.monotonic() + 30
        while not (tiles.is_loaded(t, tok, "spline", 1, 2) and pre.stats()["prefetched"] >= 2) \
                and time.monotonic() < end:
            time.sleep(0.05)
        assert tiles.is_loaded(t, tok, "spline", 1, 2)
        assert pre.stats()["prefetched"] >= 2 and pre.stats()["prefetch_failures"] == 0
    finally:
        gate.set()
        pre.close()


@pytest.mark.slow
def test_an_archive_from_a_newer_version_and_an_unreachable_url_are_refused(tmp_path):
    import json
    path = tmp_path / "n.zarr"
    ZarrArchive.ingest(str(path), [month_file(tmp_path, "a.nc", (0.0,))])
    root = json.loads((path / "zarr.json").read_text())
    root["attributes"]["format_version"] = 99
    (path / "zarr.json").write_text(json.dumps(root))
    before = tree_digest(path)
    with pytest.raises(DatabaseError, match=r"n\.zarr: archive format version 99 is newer than "
                                            r"this software's 2; upgrade ocean_current"):
        ZarrArchive(str(path))
    r = cli("months", "--db", path)
    assert r.returncode == 2 and "format version 99 is newer" in r.stderr
    assert tree_digest(path) == before
    r = cli("months", "--db", "http://127.0.0.1:9/none.zarr")  # the discard port: refused
    lines = [x for x in r.stderr.splitlines() if "error:" in x]
    assert r.returncode == 2 and len(lines) == 1 and "cannot reach" in lines[0], r.stderr
