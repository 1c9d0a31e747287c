"""The database under damage, read-only media, old schemas and bad paths (issue 8): a one-line
error naming the file and the problem, never a traceback, and nothing lost."""

from __future__ import annotations

import hashlib
import logging
import os
import sqlite3
import subprocess
import sys

import numpy as np
import pytest
from nc_factory import month_file

from ocean_current_core import CurrentDatabase
from ocean_current_core.errors import DatabaseError
from ocean_current_core.store import SCHEMA_VERSION, checksum

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CLI = [sys.executable, "-m", "ocean_current_core.apps.cli"]


def sha(path) -> str:
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def cli(*args, wrap=(), **kw):
    return subprocess.run([*wrap, *CLI, *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, timeout=120, **kw)


def one_line_error(proc, pattern: str, code: int = 2) -> str:
    import re
    assert proc.returncode == code, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr
    err = [line for line in proc.stderr.splitlines() if "error:" in line]
    assert len(err) == 1, proc.stderr
    assert re.search(pattern, err[0]), err[0]
    return err[0]


@pytest.fixture
def small_db(tmp_path):
    path = tmp_path / "small.db"
    with CurrentDatabase(path, create=True) as db:
        db.ingest([month_file(tmp_path, "a.nc", (0.0,), shape=(3, 5, 6))])
    return path


@pytest.mark.slow
@pytest.mark.parametrize("db,pattern", [
    pytest.param("", "the database path is empty", id="empty"),
    pytest.param("{tmp}", "is a directory, not a database file", id="directory"),
    pytest.param("{tmp}/no/such/dir/x.db", r"the directory .*/no/such/dir does not exist",
                 id="missing-parent"),
])
def test_unusable_database_paths_are_named(tmp_path, db, pattern):
    nc = month_file(tmp_path, "a.nc", (0.0,))
    before = sorted(os.listdir(tmp_path))
    proc = cli("ingest", "--db", db.format(tmp=tmp_path), nc)
    one_line_error(proc, pattern)
    assert "ingested" not in proc.stdout
    assert sorted(os.listdir(tmp_path)) == before


def flip(path, offset: int, n: int = 1024) -> None:
    with open(path, "r+b") as fh:
        fh.seek(offset)
        data = bytearray(fh.read(n))
        fh.seek(offset)
        fh.write(bytes(b ^ 0xFF for b in data))


def blob_offset(path, blob: bytes) -> int:
    data = open(path, "rb").read()
    at = data.find(blob[64:128])
    assert at > 0
    return at


def checkpoint(path) -> None:
    c = sqlite3.connect(path)
    c.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    c.close()


@pytest.mark.slow
def test_a_damaged_blob_is_named_by_query_validate_and_report(small_db, tmp_path):
    checkpoint(small_db)
    c = sqlite3.connect(small_db)
    time, u = c.execute("SELECT time, u FROM snapshot").fetchone()
    c.close()
    flip(small_db, blob_offset(small_db, u), 64)
    pattern = rf"snapshot {time} is damaged \(the checksum of its u does not match\)"
    one_line_error(cli("query", "--db", small_db, "--lat", 40.5, "--lon", 11.5, "--depth", 5),
                   pattern)
    one_line_error(cli("validate", "--db", small_db), pattern)
    one_line_error(cli("report", "--db", small_db, "--out", tmp_path / "r"), pattern)


@pytest.mark.slow
def test_a_kilobyte_flipped_mid_file_gives_the_same_answer_or_a_one_line_error(tmp_path):
    path = tmp_path / "big.db"
    with CurrentDatabase(path, create=True) as db:
        db.ingest([month_file(tmp_path, f"m{k}.nc", (31.0 * k,), shape=(6, 20, 30))
                   for k in range(3)])
    checkpoint(path)
    query = ("query", "--db", path, "--time", "2000-02", "--lat", 43.3, "--lon", 21.2,
             "--depth", 12, "--json")
    good = cli(*query)
    assert good.returncode == 0
    size = os.path.getsize(path)
    for k, offset in enumerate((size // 2, size // 3, 2 * size // 3)):
        damaged = tmp_path / f"d{k}.db"
        damaged.write_bytes(path.read_bytes())
        flip(damaged, offset)
        for args in (query, ("info", "--db", damaged), ("months", "--db", damaged),
                     ("validate", "--db", damaged, "--time", "2000-02")):
            args = tuple(damaged if a == path else a for a in args)
            proc = cli(*args)
            assert "Traceback" not in proc.stderr, proc.stderr
            if proc.returncode == 0 and args[0] == "query":  # the damage missed what it reads
                assert proc.stdout.replace(str(damaged), str(path)) == good.stdout
            elif proc.returncode != 0:
                one_line_error(proc, "damaged|malformed|not a database|cannot", proc.returncode)


def make_version(path, version: int = 1) -> None:
    """Turn a database of today's schema into what version 1 (no checksum, no layout columns)
    or 2 (no layout columns) wrote."""
    c = sqlite3.connect(path, isolation_level=None)
    for column in (("checksum",) if version == 1 else ()) + ("held_above", "levels", "layout"):
        c.execute(f"ALTER TABLE snapshot DROP COLUMN {column}")
    c.execute("DELETE FROM schema_version")
    c.execute(f"INSERT INTO schema_version VALUES ({version}, 'ocean_current', "
              "'2026-01-01T00:00:00Z')")
    c.execute(f"PRAGMA user_version = {version}")
    c.close()


def make_version_1(path) -> None:
    """Turn a database into what version 1 wrote."""
    make_version(path, 1)


def test_a_version_2_database_is_read_then_upgraded_to_3_on_its_next_write(small_db, tmp_path):
    with CurrentDatabase(small_db) as db:
        expected = db.snapshot().u.copy()
        token = db.change_token(db.times()[0])
    make_version(small_db, 2)
    before = sha(small_db)
    with CurrentDatabase(small_db) as db:
        assert db.schema_version == 2
        np.testing.assert_array_equal(db.snapshot().u, expected)
        assert db.change_token(db.times()[0]) == token  # the checksums are kept
    assert sha(small_db) == before  # reading wrote nothing
    with CurrentDatabase(small_db) as db:
        db.ingest([month_file(tmp_path, "b.nc", (31.0,), shape=(3, 5, 6))])
        assert db.schema_version == SCHEMA_VERSION == 3
        np.testing.assert_array_equal(db.snapshot(db.times()[0]).u, expected)
    c = sqlite3.connect(small_db)
    rows = c.execute("SELECT layout, levels, held_above FROM snapshot ORDER BY time").fetchall()
    assert rows == [("regular", "shared", 1)] * 2
    assert [r[0] for r in c.execute("SELECT version FROM schema_version ORDER BY version")] \
        == [2, 3]


def test_a_version_1_database_is_read_then_upgraded_on_its_next_write(small_db, tmp_path,
                                                                     caplog):
    with CurrentDatabase(small_db) as db:
        expected = db.snapshot().u.copy()
    make_version_1(small_db)
    before = sha(small_db)
    caplog.set_level(logging.WARNING, logger="ocean_current")
    with CurrentDatabase(small_db) as db:
        assert db.schema_version == 1
        np.testing.assert_array_equal(db.snapshot().u, expected)
    with CurrentDatabase(small_db) as db:
        db.info()
    said = [r.message for r in caplog.records if "without blob checksums" in r.message]
    assert len(said) == 1  # said once
    assert sha(small_db) == before  # reading wrote nothing
    with CurrentDatabase(small_db) as db:
        db.ingest([month_file(tmp_path, "b.nc", (31.0,), shape=(3, 5, 6))])
        assert db.schema_version == SCHEMA_VERSION
    c = sqlite3.connect(small_db)
    assert c.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    rows = c.execute("SELECT lon, lat, depth, u, v, checksum FROM snapshot").fetchall()
    assert len(rows) == 2 and all(r[5] == checksum(r[:5]) for r in rows)
    assert [r[0] for r in c.execute("SELECT version FROM schema_version ORDER BY version")] \
        == [1, SCHEMA_VERSION]
    c.close()


@pytest.mark.slow
def test_a_damaged_version_1_database_is_not_upgraded(small_db, tmp_path):
    make_version_1(small_db)
    checkpoint(small_db)
    c = sqlite3.connect(small_db)
    u = c.execute("SELECT u FROM snapshot").fetchone()[0]
    c.close()
    flip(small_db, blob_offset(small_db, u), 64)
    before = sha(small_db)
    one_line_error(cli("ingest", "--db", small_db, month_file(tmp_path, "b.nc", (31.0,),
                                                              shape=(3, 5, 6))),
                   "is damaged .*the upgrade to schema version 3 is not made")
    assert sha(small_db) == before


@pytest.mark.slow
def test_an_immutable_database_is_read_and_refuses_ingest_cleanly(small_db, tmp_path):
    checkpoint(small_db)
    before = sha(small_db)
    nc = month_file(tmp_path, "b.nc", (31.0,), shape=(3, 5, 6))
    subprocess.run(["chattr", "+i", str(small_db)], check=True)
    try:
        listing = sorted(os.listdir(tmp_path))
        one_line_error(cli("ingest", "--db", small_db, nc), r"small\.db: cannot write the "
                                                            "database .*read-only")
        assert sorted(os.listdir(tmp_path)) == listing  # no -wal/-shm left behind
        proc = cli("months", "--db", small_db)
        assert proc.returncode == 0 and "2000-01-01T00:00:00Z" in proc.stdout, proc.stderr
    finally:
        subprocess.run(["chattr", "-i", str(small_db)], check=True)
    assert sha(small_db) == before


def read_only_mount(directory) -> tuple[str, ...]:
    """A prefix that runs a command with ``directory`` bind-mounted read-only (a private mount
    namespace: the rest of the machine does not see it)."""
    script = ('mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" "$0" && shift && '
              'exec "$@"')
    return ("unshare", "-m", "sh", "-c", script, str(directory), "_")


@pytest.mark.slow
def test_a_database_in_a_read_only_directory_is_read_and_refuses_ingest(small_db, tmp_path):
    checkpoint(small_db)
    before = sha(small_db)
    wrap = read_only_mount(tmp_path)
    probe = subprocess.run([*wrap, "touch", str(tmp_path / "probe")], capture_output=True)
    assert probe.returncode != 0 and not (tmp_path / "probe").exists()  # really read-only
    proc = cli("query", "--db", small_db, "--lat", 40.5, "--lon", 11.5, "--depth", 5, wrap=wrap)
    assert proc.returncode == 0, proc.stderr
    assert " m/s" in proc.stdout
    nc = month_file(tmp_path, "b.nc", (31.0,), shape=(3, 5, 6))
    one_line_error(cli("ingest", "--db", small_db, nc, wrap=wrap), "cannot write the database")
    assert sha(small_db) == before
    assert not os.path.exists(f"{small_db}-wal")


def test_the_library_raises_its_own_error_for_sqlite_faults(small_db):
    db = CurrentDatabase(small_db)
    db.connection.close()  # any SQLite error below the API: here, a closed connection
    with pytest.raises(DatabaseError, match=r"small\.db: cannot list the snapshots"):
        db.times()


class _CtrlCAfterCommit:
    """A connection that runs every statement, and raises KeyboardInterrupt just after a COMMIT
    has finished: where a Ctrl-C lands when it arrives during the COMMIT's C call."""

    def __init__(self, conn):
        self.conn = conn

    def execute(self, sql, *args):
        out = self.conn.execute(sql, *args)
        if sql == "COMMIT":
            raise KeyboardInterrupt
        return out

    @property
    def in_transaction(self):
        return self.conn.in_transaction


def test_a_ctrl_c_just_after_a_commit_stays_a_ctrl_c(tmp_path):
    """The ROLLBACK of the interrupted transaction is not tried when the COMMIT has finished
    (there is none to roll back; it raised over the KeyboardInterrupt: a traceback and exit 1
    instead of 'interrupted', exit 130). The committed work stays committed."""
    from ocean_current_core.store import schema
    conn = sqlite3.connect(str(tmp_path / "a.db"), isolation_level=None)
    with pytest.raises(KeyboardInterrupt):
        schema.initialise(_CtrlCAfterCommit(conn))
    assert not conn.in_transaction
    assert conn.execute("SELECT version FROM schema_version").fetchone()[0] == \
        schema.SCHEMA_VERSION
