"""The SQLite current database: round trips, replacement, time selection, atomicity."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import sqlite3
import subprocess
import sys
import time

import numpy as np
import pytest
from nc_factory import month_file, write_grid

from ocean_current_core import CurrentDatabase
from ocean_current_core.errors import (DatabaseError, InputFileError, SnapshotExistsError,
                                       TimeSelectionError)
from ocean_current_core.store import SCHEMA_VERSION

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CLI = [sys.executable, "-m", "ocean_current_core.apps.cli"]


def sha(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def test_round_trip_rows_and_snapshot(tmp_path):
    rng = np.random.default_rng(5)
    u = rng.normal(0, 0.4, (2, 3, 3, 4))
    v = rng.normal(0, 0.4, (2, 3, 3, 4))
    u[0, 2, 1, 1] = np.nan
    p = str(write_grid(tmp_path / "a.nc", times=(0.0, 31.0), u=u, v=v, dtype="f8"))
    db = CurrentDatabase(tmp_path / "c.db", create=True)
    [result] = db.ingest([p])
    assert result.times == ["2000-01-01T00:00:00Z", "2000-02-01T00:00:00Z"]
    assert result.rows == 2 * 36 - 1
    snap = db.snapshot("2000-01")
    assert snap.u.shape == (3, 3, 4) and snap.time == "2000-01-01T00:00:00Z"
    assert np.array_equal(snap.u, u[0], equal_nan=True) and np.isnan(snap.v[2, 1, 1])
    rows = db.connection.execute(
        "SELECT lon, lat, depth, u, v FROM current_data WHERE time = ? ORDER BY depth, lat, lon",
        ("2000-02-01T00:00:00Z",)).fetchall()
    assert len(rows) == 36
    assert np.array_equal(np.array([r[3] for r in rows]).reshape(3, 3, 4), u[1])
    # The paper's retrievals as plain SQL: a depth layer, a longitude/latitude range.
    layer = db.connection.execute("SELECT count(*) FROM current_data WHERE time LIKE '2000-01%' "
                                  "AND depth = 50").fetchone()[0]
    assert layer == 11
    box = db.connection.execute("SELECT count(*) FROM current_data WHERE time LIKE '2000-02%' "
                                "AND lon BETWEEN 10.5 AND 12.5 AND lat BETWEEN 40 AND 41"
                                ).fetchone()[0]
    assert box == 2 * 2 * 3
    db.close()


def test_time_selection(tmp_path):
    db = CurrentDatabase(tmp_path / "c.db", create=True)
    db.ingest([month_file(tmp_path, "a.nc", (0.0, 10.0, 31.0))])
    assert db.resolve_time("2000-02") == "2000-02-01T00:00:00Z"
    assert db.resolve_time("2000-01-11") == "2000-01-11T00:00:00Z"
    assert db.resolve_time("2000-01-11T00:00:00Z") == "2000-01-11T00:00:00Z"
    assert db.resolve_time(None) == "2000-01-01T00:00:00Z"
    with pytest.raises(TimeSelectionError, match="'2000-01' matches 2 snapshots: "
                       "2000-01-01T00:00:00Z, 2000-01-11T00:00:00Z"):
        db.resolve_time("2000-01")
    with pytest.raises(TimeSelectionError, match="no snapshot at '2001-01'.*available: "
                       "2000-01-01T00:00:00Z"):
        db.resolve_time("2001-01")
    with pytest.raises(TimeSelectionError, match="month 13"):
        db.resolve_time("2000-13")


def test_duplicate_refused_and_replace_reloads_the_cache(tmp_path):
    db_path = tmp_path / "c.db"
    db = CurrentDatabase(db_path, create=True)
    db.ingest([month_file(tmp_path, "a.nc", (0.0,), value=0.25)])
    first = db.snapshot("2000-01")
    assert db.snapshot("2000-01") is first  # cached
    with pytest.raises(SnapshotExistsError, match=r"b\.nc: snapshot 2000-01-01T00:00:00Z is "
                       r"already in .*c\.db \(from a\.nc\); use --replace"):
        db.ingest([month_file(tmp_path, "b.nc", (0.0,), value=0.5)])
    [r] = db.ingest([month_file(tmp_path, "b.nc", (0.0,), value=0.5)], replace=True)
    assert r.replaced == ["2000-01-01T00:00:00Z"]
    second = db.snapshot("2000-01")
    assert second is not first and np.all(second.u == 0.5)
    assert db.connection.execute("SELECT count(*) FROM current").fetchone()[0] == 36
    # Another connection's replacement is seen too.
    other = CurrentDatabase(db_path)
    other.ingest([month_file(tmp_path, "c.nc", (0.0,), value=0.75)], replace=True)
    assert np.all(db.snapshot("2000-01").u == 0.75)
    # The catalog says exactly what the database holds (issue 8: replaced files used to stay
    # as "0 snapshot(s)" sources): only c.nc is left.
    sources = db.info()["sources"]
    assert [(s["name"], s["snapshots"]) for s in sources] == [("c.nc", 1)]
    assert db.connection.execute(
        "SELECT count(*) FROM source_file WHERE id NOT IN (SELECT source_id FROM snapshot)"
    ).fetchone()[0] == 0
    other.close()
    db.close()


def test_new_months_can_be_added(tmp_path):
    db = CurrentDatabase(tmp_path / "c.db", create=True)
    db.ingest([month_file(tmp_path, "a.nc", (0.0,))])
    db.ingest([month_file(tmp_path, "b.nc", (31.0,))])
    assert [m["time"][:7] for m in db.months()] == ["2000-01", "2000-02"]
    info = db.info()
    assert info["rows"] == 72 and info["snapshots"] == 2 and info["schema_version"] == 3
    src = info["sources"][0]
    assert src["name"] == "a.nc" and len(src["sha256"]) == 64 and src["units"] == ["m s-1"] * 2


def _bad_inputs(tmp_path):
    """Each: (description, list of files, expected message regex)."""
    trunc = tmp_path / "trunc.nc"
    good = month_file(tmp_path, "big.nc", tuple(float(d) for d in range(40, 46)),
                      shape=(6, 20, 30))
    data = open(good, "rb").read()
    trunc.write_bytes(data[: len(data) // 3])
    notnc = tmp_path / "text.nc"
    notnc.write_text("hello\n")
    allnan = np.full((1, 3, 3, 4), np.nan)
    return [
        ("missing", [str(tmp_path / "missing.nc")], r"missing\.nc: no such file"),
        ("not-netcdf", [str(notnc)], r"text\.nc: not a readable NetCDF file"),
        ("truncated", [str(trunc)], r"trunc\.nc: "),
        ("no-v", [str(write_grid(tmp_path / "onlyu.nc", uv_names=("water_u", "water_v"),
                                 v_present=False, times=(100.0,)))],
         r"onlyu\.nc: no northward velocity component"),
        ("unit", [str(write_grid(tmp_path / "unit.nc", units="furlong/fortnight",
                                 times=(100.0,)))], r"unit\.nc: .*unknown velocity unit"),
        ("non-monotonic", [str(write_grid(tmp_path / "nm.nc", lat=[1.0, 3.0, 2.0],
                                          times=(100.0,)))], r"nm\.nc: axis 'lat' is not"),
        ("all-invalid", [str(write_grid(tmp_path / "nan.nc", u=allnan, v=allnan,
                                        lat=40.0 + 0.5 * np.arange(3), times=(100.0,)))],
         r"nan\.nc: every velocity"),
        ("existing", [month_file(tmp_path, "again.nc", (0.0,))],
         r"again\.nc: snapshot 2000-01-01T00:00:00Z is already in"),
        ("second-of-two-bad", [month_file(tmp_path, "fine.nc", (200.0,)),
                               str(tmp_path / "missing2.nc")], r"missing2\.nc: no such file"),
    ]


@pytest.mark.slow
def test_bad_inputs_leave_the_database_byte_for_byte(tmp_path):
    db_path = tmp_path / "c.db"
    with CurrentDatabase(db_path, create=True) as db:
        db.ingest([month_file(tmp_path, "a.nc", (0.0,))])
    before = sha(db_path)
    for name, files, pattern in _bad_inputs(tmp_path):
        proc = subprocess.run(CLI + ["ingest", "--db", str(db_path), *files],
                              capture_output=True, text=True, cwd=ROOT, timeout=300)
        assert proc.returncode != 0, name
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1, (name, proc.stderr)
        assert lines[0].startswith("ocean-current: error: "), name
        import re
        assert re.search(pattern, lines[0]), (name, lines[0])
        assert sha(db_path) == before, name
        assert not os.path.exists(str(db_path) + "-wal") or \
            os.path.getsize(str(db_path) + "-wal") == 0, name


@pytest.mark.slow
def test_a_failed_first_ingest_leaves_no_database(tmp_path):
    db_path = tmp_path / "new.db"
    p = subprocess.run(CLI + ["ingest", "--db", str(db_path), str(tmp_path / "missing.nc")],
                       capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 2 and "missing.nc: no such file" in p.stderr
    assert not os.path.exists(db_path) and not os.path.exists(str(db_path) + "-wal")


def test_all_invalid_step_rolls_the_whole_file_back(tmp_path):
    db = CurrentDatabase(tmp_path / "c.db", create=True)
    u = np.full((2, 3, 3, 4), 0.1)
    u[1] = np.nan
    p = str(write_grid(tmp_path / "half.nc", times=(0.0, 1.0), u=u, v=u))
    with pytest.raises(InputFileError, match="every velocity of snapshot 2000-01-02"):
        db.ingest([p])
    assert db.times() == [] and db.connection.execute(
        "SELECT count(*) FROM source_file").fetchone()[0] == 0


def test_database_that_is_not_ours(tmp_path):
    foreign = tmp_path / "foreign.db"
    c = sqlite3.connect(foreign)
    c.execute("CREATE TABLE t (x)")
    c.commit()
    c.close()
    before = sha(foreign)
    with pytest.raises(DatabaseError, match=r"foreign\.db: not an ocean current database"):
        CurrentDatabase(foreign, create=True)
    assert sha(foreign) == before
    text = tmp_path / "notes.txt"
    text.write_text("my notes\n")
    with pytest.raises(DatabaseError, match=r"notes\.txt: not an SQLite database"):
        CurrentDatabase(text, create=True)
    assert text.read_text() == "my notes\n"
    with pytest.raises(DatabaseError, match=r"nothing\.db: no such database"):
        CurrentDatabase(tmp_path / "nothing.db")


@pytest.mark.slow
def test_newer_schema_is_refused(tmp_path):
    db_path = tmp_path / "c.db"
    with CurrentDatabase(db_path, create=True):
        pass
    c = sqlite3.connect(db_path)
    c.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    c.commit()
    c.close()
    before = sha(db_path)
    proc = subprocess.run(CLI + ["ingest", "--db", str(db_path),
                                 month_file(tmp_path, "a.nc", (0.0,))],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 2
    assert f"schema version {SCHEMA_VERSION + 1} is newer than this software's" in proc.stderr
    assert sha(db_path) == before


def _dump(db_path) -> list:
    c = sqlite3.connect(db_path)
    try:
        return [(t, c.execute(f"SELECT count(*) FROM {t}").fetchone()[0])
                for t in ("source_file", "snapshot", "current")] + \
            list(c.execute("SELECT time, id FROM snapshot ORDER BY time"))
    finally:
        c.close()


@pytest.mark.slow
def test_a_killed_ingest_leaves_the_database_as_it_was(tmp_path):
    db_path = tmp_path / "c.db"
    with CurrentDatabase(db_path, create=True) as db:  # one grid per database: big.nc's
        db.ingest([month_file(tmp_path, "a.nc", (0.0,), shape=(30, 60, 80))])
    before = _dump(db_path)
    big = month_file(tmp_path, "big.nc", tuple(float(d) for d in range(100, 112)),
                     shape=(30, 60, 80))
    proc = subprocess.Popen(CLI + ["ingest", "--db", str(db_path), big], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        # Wait until at least three snapshots of the file are written inside its transaction.
        seen = 0
        deadline = time.monotonic() + 60
        while seen < 3 and time.monotonic() < deadline:
            line = proc.stderr.readline()
            if not line:
                break
            seen += "big.nc:" in line
        assert seen == 3, "the ingest did not report progress"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert _dump(db_path) == before
    with CurrentDatabase(db_path) as db:  # still usable, and the file can go in afterwards
        db.ingest([big])
        assert len(db.times()) == 13


READER = r"""
import sqlite3, sys, time, zlib
import numpy as np
path, want, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
c = sqlite3.connect(path, timeout=30, isolation_level=None)
end = time.monotonic() + seconds  # a bound, not the measure: it stops at `want` values
reads = 0
values = set()
while len(values) < want and time.monotonic() < end:
    c.execute("BEGIN")
    sid, n, blob = c.execute("SELECT id, valid_cells, u FROM snapshot "
                             "WHERE time = '2000-01-01T00:00:00Z'").fetchone()
    rows = c.execute("SELECT count(*), min(u), max(u) FROM current WHERE snapshot_id = ?",
                     (sid,)).fetchone()
    c.execute("COMMIT")
    u = np.frombuffer(zlib.decompress(blob), dtype="<f4")
    u = u[np.isfinite(u)]
    assert rows[0] == n, ("partial snapshot", rows, n)
    assert rows[1] == rows[2] == float(u.min()) == float(u.max()), ("mixed snapshot", rows)
    values.add(rows[1])
    reads += 1
print(reads, len(values))
"""


@pytest.mark.slow
def test_a_reader_never_sees_a_partial_snapshot(tmp_path):
    db_path = tmp_path / "c.db"
    shape = (20, 40, 50)
    files = [month_file(tmp_path, f"v{i}.nc", (0.0,), value=0.125 * (i + 1), shape=shape)
             for i in range(4)]
    with CurrentDatabase(db_path, create=True) as db:
        db.ingest([files[0]])
    reader = subprocess.Popen([sys.executable, "-c", READER, str(db_path), "4", "120"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with CurrentDatabase(db_path) as db:
            # Replace until the reader has seen all four versions (at most 200 times).
            for k in range(200):
                if reader.poll() is not None:
                    break
                db.ingest([files[(k + 1) % 4]], replace=True)
        out, err = reader.communicate(timeout=60)
    finally:
        if reader.poll() is None:
            reader.kill()
    assert reader.returncode == 0, err
    reads, distinct = map(int, out.split())
    assert distinct == 4  # it read whole snapshots while every replacement went on


@pytest.mark.slow
def test_cli_months_and_info(tmp_path):
    db_path = str(tmp_path / "c.db")
    a = month_file(tmp_path, "a.nc", (0.0, 31.0))
    run = lambda *args: subprocess.run(CLI + list(args), capture_output=True, text=True,  # noqa
                                       cwd=ROOT, timeout=300)
    p = run("ingest", "--db", db_path, a)
    assert p.returncode == 0 and "2 snapshot(s), 72 rows" in p.stdout
    months = json.loads(run("months", "--db", db_path, "--json").stdout)
    assert [m["time"] for m in months] == ["2000-01-01T00:00:00Z", "2000-02-01T00:00:00Z"]
    info = json.loads(run("info", "--db", db_path, "--json").stdout)
    assert info["rows"] == 72 and info["depth_range_m"] == [0.0, 50.0]
    text = run("info", "--db", db_path).stdout
    assert "snapshots       2" in text and "a.nc" in text
