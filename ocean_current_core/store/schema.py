"""The database file: its schema, how it is recognised, opened and upgraded.

One SQLite file in WAL mode; ``application_id`` says it is ours and ``user_version`` its schema
version. Version 2 added the snapshot checksums, version 3 the grid layouts of model output
(``layout``: 'regular' 1-D axes or 'curvilinear' 2-D positions; ``levels``: 'shared' z-levels
or 'columns', each column's own level depths; ``held_above``). An older file is read as it is
(its snapshots are all regular, shared, held) and upgraded (:func:`upgrade`, one transaction)
on its next write. Reading opens the file read-only, with
``immutable`` as the fallback where SQLite cannot make a WAL database's ``-shm`` (a read-only
directory: nothing can write there either); writing proves it can write before anything else.
"""

from __future__ import annotations

import datetime as _dt
import os
import sqlite3
import urllib.parse
import zlib

from ..errors import DatabaseError
from ..notes import log
from ..times import iso
from .blobs import checksum

APPLICATION_ID = 0x4F43464C  # "OCFL": ocean current field
SCHEMA_VERSION = 3
SQLITE_MAGIC = b"SQLite format 3\x00"

SCHEMA = """
CREATE TABLE schema_version (
    version     INTEGER NOT NULL,
    application TEXT    NOT NULL,
    applied_at  TEXT    NOT NULL
);
CREATE TABLE source_file (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,
    name        TEXT    NOT NULL,
    path        TEXT    NOT NULL,
    sha256      TEXT    NOT NULL,
    size_bytes  INTEGER NOT NULL,
    ingested_at TEXT    NOT NULL,
    u_variable  TEXT    NOT NULL,
    v_variable  TEXT    NOT NULL,
    u_units     TEXT    NOT NULL,
    v_units     TEXT    NOT NULL,
    grid        TEXT    NOT NULL,  -- JSON: axes, sizes, ranges, depth levels, axis variables
    attributes  TEXT    NOT NULL,  -- JSON: the file's global attributes
    synthetic   INTEGER NOT NULL DEFAULT 0
);
CREATE TABLE snapshot (
    id          INTEGER PRIMARY KEY AUTOINCREMENT,  -- never reused: a replacement gets a new id
    time        TEXT    NOT NULL UNIQUE,            -- ISO 8601 UTC, YYYY-MM-DDTHH:MM:SSZ
    epoch       REAL    NOT NULL,                   -- seconds since 1970-01-01T00:00:00Z
    source_id   INTEGER NOT NULL REFERENCES source_file(id),
    step_index  INTEGER NOT NULL,
    n_depth     INTEGER NOT NULL,
    n_lat       INTEGER NOT NULL,
    n_lon       INTEGER NOT NULL,
    valid_cells INTEGER NOT NULL,
    value_dtype TEXT    NOT NULL,                   -- '<f4' or '<f8', lossless for the data
    codec       TEXT    NOT NULL,                   -- 'zlib' (level 1) for the u/v blobs
    lon         BLOB    NOT NULL,                   -- '<f8', degrees east: (n_lon) ascending,
                                                    -- or (n_lat, n_lon) when curvilinear
    lat         BLOB    NOT NULL,                   -- '<f8', degrees north, likewise
    depth       BLOB    NOT NULL,                   -- '<f8', metres, positive down, ascending:
                                                    -- (n_depth), or (n_depth, n_lat, n_lon)
    u           BLOB    NOT NULL,                   -- codec(value_dtype), m/s, (depth, lat, lon)
    v           BLOB    NOT NULL,
    layout      TEXT    NOT NULL DEFAULT 'regular',
    levels      TEXT    NOT NULL DEFAULT 'shared',
    held_above  INTEGER NOT NULL DEFAULT 1,
    checksum    TEXT                                -- 'crc32:' + lon,lat,depth,u,v (schema 2)
);
CREATE TABLE current (
    snapshot_id INTEGER NOT NULL REFERENCES snapshot(id),
    lon         REAL    NOT NULL,  -- degrees east
    lat         REAL    NOT NULL,  -- degrees north
    depth       REAL    NOT NULL,  -- m, positive down
    u           REAL    NOT NULL,  -- m/s, eastward
    v           REAL    NOT NULL,  -- m/s, northward
    PRIMARY KEY (snapshot_id, lon, lat, depth)  -- by date, then a longitude/latitude range
) WITHOUT ROWID;
CREATE INDEX current_by_depth ON current (snapshot_id, depth);  -- by date and depth layer
CREATE VIEW current_data AS
    SELECT s.time AS time, c.lon AS lon, c.lat AS lat, c.depth AS depth, c.u AS u, c.v AS v
    FROM current AS c JOIN snapshot AS s ON s.id = c.snapshot_id;
"""




def now() -> str:
    """The current time as an ISO 8601 UTC key."""
    return iso(_dt.datetime.now(_dt.timezone.utc))


def check_database_path(path: str) -> None:
    """Refuse a path that cannot be a database file before SQLite sees it."""
    if not path or not path.strip():
        raise DatabaseError("the database path is empty; give a file name, e.g. --db "
                            "currents.db")
    if os.path.isdir(path):
        raise DatabaseError(f"{path}: is a directory, not a database file")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        raise DatabaseError(f"{path}: the directory {parent} does not exist")


def check_header(path: str) -> None:
    """Refuse a file that is not SQLite before SQLite touches it."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(16)
    except OSError as exc:
        raise DatabaseError(f"{path}: cannot read the database ({exc})") from None
    if head != SQLITE_MAGIC:
        raise DatabaseError(f"{path}: not an SQLite database (first bytes {head[:8]!r}); "
                            "refusing to touch it")


def _uri(path: str, **params: str) -> str:
    query = "&".join(f"{k}={v}" for k, v in params.items())
    return f"file:{urllib.parse.quote(os.path.abspath(path))}?{query}"


def _connect(uri: str) -> sqlite3.Connection:
    conn = sqlite3.connect(uri, uri=True, timeout=30.0, isolation_level=None,
                           check_same_thread=False)
    conn.execute("PRAGMA busy_timeout = 30000")
    return conn


def open_for_reading(path: str) -> tuple[sqlite3.Connection, bool]:
    """A read-only connection, and whether it had to be opened ``immutable``."""
    try:
        conn = _connect(_uri(path, mode="ro"))
        conn.execute("SELECT count(*) FROM sqlite_master").fetchone()
        return conn, False
    except sqlite3.OperationalError as exc:
        first = exc
    try:
        conn = _connect(_uri(path, mode="ro", immutable="1"))
        conn.execute("SELECT count(*) FROM sqlite_master").fetchone()
    except sqlite3.Error as exc:
        raise DatabaseError(f"{path}: cannot open the database for reading ({first}; "
                            f"immutable: {exc})") from None
    return conn, True


def open_for_writing(path: str) -> sqlite3.Connection:
    """A read-write connection, or a DatabaseError that names why not, leaving no -wal/-shm
    file behind that this attempt made."""
    side = [path + s for s in ("-wal", "-shm", "-journal")]
    before = {p for p in side if os.path.exists(p)}
    existed = os.path.exists(path)
    conn = None
    try:
        conn = _connect(_uri(path, mode="rwc"))
        # WAL + NORMAL: a crash or kill never leaves a partial transaction; only a power
        # loss may forget the very last commit.
        conn.execute("PRAGMA synchronous = NORMAL")
        # Prove that the file can be written: SQLite opens a write-protected file read-only
        # without a word, and only the first write would fail.
        conn.execute("BEGIN IMMEDIATE")
        try:
            conn.execute("CREATE TABLE _ocean_current_write_probe (x)")
        finally:
            rollback(conn)
    except sqlite3.Error as exc:
        if conn is not None:
            conn.close()
        for p in side:
            if p not in before and os.path.exists(p):
                try:
                    os.remove(p)
                except OSError:
                    pass
        if not existed and os.path.exists(path) and os.path.getsize(path) == 0:
            os.remove(path)
        raise DatabaseError(f"{path}: cannot write the database ({exc}): a read-only "
                            "file, directory or filesystem?") from None
    return conn


def rollback(conn: sqlite3.Connection) -> None:
    """Roll back the open transaction, if one is still open: a Ctrl-C can arrive just after a
    COMMIT has finished (Python raises it at the next instruction), when there is nothing to roll
    back and a ROLLBACK would raise over the KeyboardInterrupt."""
    if conn.in_transaction:
        conn.execute("ROLLBACK")


def initialise(conn: sqlite3.Connection) -> None:
    """Create the schema in an empty file, in one transaction."""
    conn.execute("PRAGMA journal_mode = WAL")
    conn.execute("BEGIN IMMEDIATE")
    try:
        for statement in SCHEMA.split(";"):
            if statement.strip():
                conn.execute(statement)
        conn.execute("INSERT INTO schema_version VALUES (?, ?, ?)",
                     (SCHEMA_VERSION, "ocean_current", now()))
        conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")
        conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        conn.execute("COMMIT")
    except BaseException:
        rollback(conn)
        raise


LAYOUT_COLUMNS = ("ALTER TABLE snapshot ADD COLUMN layout TEXT NOT NULL DEFAULT 'regular'",
                  "ALTER TABLE snapshot ADD COLUMN levels TEXT NOT NULL DEFAULT 'shared'",
                  "ALTER TABLE snapshot ADD COLUMN held_above INTEGER NOT NULL DEFAULT 1")


def upgrade(conn: sqlite3.Connection, path: str, version: int) -> None:
    """Version 1 or 2 -> 3 in one transaction: (from 1) a checksum for every snapshot,
    computed after its blobs have been proved whole (zlib's own Adler-32 check on
    decompression); the layout columns, every existing snapshot regular and shared."""
    conn.execute("BEGIN IMMEDIATE")
    try:
        for statement in LAYOUT_COLUMNS:
            conn.execute(statement)
        rows = [] if version >= 2 else conn.execute(
            "SELECT id, time, lon, lat, depth, u, v, codec FROM snapshot").fetchall()
        if version < 2:
            conn.execute("ALTER TABLE snapshot ADD COLUMN checksum TEXT")
        for sid, time, *blobs, codec in rows:
            if codec == "zlib":
                for name, blob in zip(("u", "v"), blobs[3:]):
                    try:
                        zlib.decompress(blob)
                    except zlib.error as exc:
                        raise DatabaseError(
                            f"{path}: snapshot {time} is damaged ({name}: {exc}); the "
                            f"upgrade to schema version {SCHEMA_VERSION} is not made") from None
            conn.execute("UPDATE snapshot SET checksum = ? WHERE id = ?",
                         (checksum(blobs), sid))
        conn.execute("INSERT INTO schema_version VALUES (?, ?, ?)",
                     (SCHEMA_VERSION, "ocean_current", now()))
        conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        conn.execute("COMMIT")
    except BaseException:
        rollback(conn)
        raise
    log.warning(f"{path}: upgraded from schema version {version} to {SCHEMA_VERSION} "
                f"({len(rows)} snapshot checksums, layout columns)")


def diagnosis(conn: sqlite3.Connection) -> str:
    """SQLite's quick_check, where a statement failed: says whether the file is damaged."""
    try:
        rows = conn.execute("PRAGMA quick_check(3)").fetchall()
    except sqlite3.Error as exc:
        return f"quick_check failed: {exc}"
    found = "; ".join(r[0] for r in rows)
    return "quick_check: ok" if found == "ok" else f"quick_check: damaged: {found}"
