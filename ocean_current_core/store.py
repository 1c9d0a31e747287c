"""The current database: one SQLite file, the paper's "lightweight database".

Two representations of each snapshot are written in the same transaction:

* ``current``: the paper's current data list, one row per valid cell
  ``(snapshot_id, lon, lat, depth, u, v)``, so that the paper's retrievals (by date, by depth
  layer, by a longitude/latitude range) are plain SQL (the view ``current_data`` adds the time);
* ``snapshot``: the grid axes and the u/v arrays as binary blobs, the fast path that
  :meth:`CurrentDatabase.snapshot` loads in milliseconds.

A catalog (``source_file``) records every ingested file; ``schema_version`` and SQLite's
``application_id``/``user_version`` identify the file as ours. WAL mode lets readers go on while
a file is ingested; each file goes in as one transaction, whole or not at all.

Schema version 2 adds a checksum (CRC-32 of each blob) to every snapshot, checked when it is
loaded, so that a damaged file is named as damaged instead of decoding to garbage or a zlib
traceback. A version-1 database is read as it is (without checksums, said once) and upgraded,
in one transaction, on its next write.

A database is opened read-only unless it is written to (``create=True`` or an ingest), so that
it can be read from a read-only directory or image; where SQLite cannot even read it there (a
WAL database needs its ``-shm`` file), it is opened ``immutable``, which is safe because
nothing can write in such a directory either.
"""

from __future__ import annotations

import datetime as _dt
import functools
import json
import math
import os
import sqlite3
import threading
import urllib.parse
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from .errors import DatabaseError, InputFileError, SnapshotExistsError, TimeSelectionError
from .notes import log, say_once
from .readers import CurrentFile, open_current_file
from .snapshot import Snapshot
from .timeutil import classify, epoch_seconds, iso

APPLICATION_ID = 0x4F43464C  # "OCFL": ocean current field
SCHEMA_VERSION = 2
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
    lon         BLOB    NOT NULL,                   -- '<f8', degrees east, ascending
    lat         BLOB    NOT NULL,                   -- '<f8', degrees north, ascending
    depth       BLOB    NOT NULL,                   -- '<f8', metres, positive down, ascending
    u           BLOB    NOT NULL,                   -- codec(value_dtype), m/s, (depth, lat, lon)
    v           BLOB    NOT NULL,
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


@dataclass(frozen=True)
class IngestResult:
    """What one ingested file added."""

    file: str
    times: list[str]
    rows: int
    replaced: list[str]


def _now() -> str:
    return iso(_dt.datetime.now(_dt.timezone.utc))


def _pack(a: np.ndarray, dtype: str) -> bytes:
    return np.ascontiguousarray(a, dtype=np.dtype(dtype)).tobytes()


def _lossless_dtype(u: np.ndarray, v: np.ndarray) -> str:
    """'<f4' when float32 holds every value exactly, else '<f8'."""
    for a in (u, v):
        f = np.isfinite(a)
        if not np.array_equal(a[f].astype(np.float32).astype(np.float64), a[f]):
            return "<f8"
    return "<f4"


BLOB_NAMES = ("lon", "lat", "depth", "u", "v")


def checksum(blobs: Sequence[bytes]) -> str:
    """The stored checksum of a snapshot's blobs (lon, lat, depth, u, v): CRC-32 of each."""
    return "crc32:" + ",".join(f"{zlib.crc32(b):08x}" for b in blobs)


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


def _sql_errors(what: str):
    """Turn SQLite's own errors into a DatabaseError naming the file (a damaged file, a lock
    held too long, a read-only file...), so that no ``sqlite3`` traceback reaches a user."""
    def wrap(method):
        @functools.wraps(method)
        def inner(self, *args, **kwargs):
            try:
                return method(self, *args, **kwargs)
            except sqlite3.Error as exc:
                raise DatabaseError(f"{self.path}: cannot {what}: {exc} "
                                    f"({self._diagnosis()})") from None
        return inner
    return wrap


class CurrentDatabase:
    """An ocean current database in one SQLite file.

    ``CurrentDatabase(path)`` opens an existing database (read-only until it is written to);
    ``create=True`` makes a new one when the file does not exist (or is empty) and opens it
    for writing. A file that is not ours, or that has a newer schema version, is refused before
    anything is written.
    """

    def __init__(self, path: str | os.PathLike[str], *, create: bool = False) -> None:
        self.path = os.fspath(path)
        check_database_path(self.path)
        self._lock = threading.RLock()
        self._cache: dict[str, Snapshot] = {}
        self._writable = False
        self.immutable = False
        exists = os.path.exists(self.path) and os.path.getsize(self.path) > 0
        if not exists and not create:
            raise DatabaseError(f"{self.path}: no such database (create one with "
                                f"'ocean-current ingest --db {self.path} FILE')")
        if exists:
            self._check_header()
        if create:
            self._conn = self._open_for_writing()
        else:
            self._conn = self._open_for_reading()
        try:
            app_id = self._conn.execute("PRAGMA application_id").fetchone()[0]
            version = self._conn.execute("PRAGMA user_version").fetchone()[0]
            tables = self._conn.execute(
                "SELECT count(*) FROM sqlite_master WHERE type = 'table'").fetchone()[0]
        except sqlite3.DatabaseError as exc:
            self._conn.close()
            raise DatabaseError(f"{self.path}: not a usable SQLite database ({exc})") from None
        if app_id == 0 and tables == 0 and version == 0:
            if not create:
                self._conn.close()
                raise DatabaseError(f"{self.path}: an empty SQLite file, not an ocean current "
                                    "database")
            self._initialise()
            version = SCHEMA_VERSION
        elif app_id != APPLICATION_ID:
            self._conn.close()
            raise DatabaseError(f"{self.path}: not an ocean current database (SQLite "
                                f"application_id {app_id:#x}, expected {APPLICATION_ID:#x})")
        elif version > SCHEMA_VERSION:
            self._conn.close()
            raise DatabaseError(f"{self.path}: schema version {version} is newer than this "
                                f"software's {SCHEMA_VERSION}; upgrade ocean_current to read it")
        elif version < 1:
            self._conn.close()
            raise DatabaseError(f"{self.path}: schema version {version} is not valid")
        self.schema_version = version
        if version < SCHEMA_VERSION:
            say_once(f"v{version}:{os.path.abspath(self.path)}",
                      f"{self.path}: schema version {version}, read without blob checksums; "
                      f"it is upgraded to version {SCHEMA_VERSION} on its next write")

    # ------------------------------------------------------------------ set-up
    def _check_header(self) -> None:
        try:
            with open(self.path, "rb") as fh:
                head = fh.read(16)
        except OSError as exc:
            raise DatabaseError(f"{self.path}: cannot read the database ({exc})") from None
        if head != SQLITE_MAGIC:
            raise DatabaseError(f"{self.path}: not an SQLite database (first bytes {head[:8]!r}); "
                                "refusing to touch it")

    def _uri(self, **params: str) -> str:
        query = "&".join(f"{k}={v}" for k, v in params.items())
        return f"file:{urllib.parse.quote(os.path.abspath(self.path))}?{query}"

    def _connect(self, uri: str) -> sqlite3.Connection:
        conn = sqlite3.connect(uri, uri=True, timeout=30.0, isolation_level=None,
                               check_same_thread=False)
        conn.execute("PRAGMA busy_timeout = 30000")
        return conn

    def _open_for_reading(self) -> sqlite3.Connection:
        try:
            conn = self._connect(self._uri(mode="ro"))
            conn.execute("SELECT count(*) FROM sqlite_master").fetchone()
            return conn
        except sqlite3.OperationalError as exc:
            first = exc
        # A WAL database in a directory where its -shm cannot be made: nothing can write there
        # either, so reading it as immutable is safe.
        try:
            conn = self._connect(self._uri(mode="ro", immutable="1"))
            conn.execute("SELECT count(*) FROM sqlite_master").fetchone()
        except sqlite3.Error as exc:
            raise DatabaseError(f"{self.path}: cannot open the database for reading ({first}; "
                                f"immutable: {exc})") from None
        self.immutable = True
        return conn

    def _open_for_writing(self) -> sqlite3.Connection:
        """A read-write connection, or a DatabaseError that names why not, leaving no -wal/-shm
        file behind that this attempt made."""
        side = [self.path + s for s in ("-wal", "-shm", "-journal")]
        before = {p for p in side if os.path.exists(p)}
        existed = os.path.exists(self.path)
        conn = None
        try:
            conn = self._connect(self._uri(mode="rwc"))
            # WAL + NORMAL: a crash or kill never leaves a partial transaction; only a power
            # loss may forget the very last commit.
            conn.execute("PRAGMA synchronous = NORMAL")
            # Prove that the file can be written: SQLite opens a write-protected file read-only
            # without a word, and only the first write would fail.
            conn.execute("BEGIN IMMEDIATE")
            try:
                conn.execute("CREATE TABLE _ocean_current_write_probe (x)")
            finally:
                conn.execute("ROLLBACK")
        except sqlite3.Error as exc:
            if conn is not None:
                conn.close()
            for p in side:
                if p not in before and os.path.exists(p):
                    try:
                        os.remove(p)
                    except OSError:
                        pass
            if not existed and os.path.exists(self.path) and os.path.getsize(self.path) == 0:
                os.remove(self.path)
            raise DatabaseError(f"{self.path}: cannot write the database ({exc}): a read-only "
                                "file, directory or filesystem?") from None
        self._writable = True
        return conn

    def _writer(self) -> sqlite3.Connection:
        """The connection, reopened for writing (and the schema upgraded) on the first write."""
        if not self._writable:
            conn = self._open_for_writing()
            self._conn.close()
            self._conn = conn
        if self.schema_version < SCHEMA_VERSION:
            self._upgrade()
        return self._conn

    def _initialise(self) -> None:
        c = self._conn
        c.execute("PRAGMA journal_mode = WAL")
        c.execute("BEGIN IMMEDIATE")
        try:
            for statement in SCHEMA.split(";"):
                if statement.strip():
                    c.execute(statement)
            c.execute("INSERT INTO schema_version VALUES (?, ?, ?)",
                      (SCHEMA_VERSION, "ocean_current", _now()))
            c.execute(f"PRAGMA application_id = {APPLICATION_ID}")
            c.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
            c.execute("COMMIT")
        except BaseException:
            c.execute("ROLLBACK")
            raise

    def _upgrade(self) -> None:
        """Version 1 -> 2 in one transaction: a checksum for every snapshot, computed after its
        blobs have been proved whole (zlib's own Adler-32 check on decompression)."""
        c = self._conn
        with self._lock:
            c.execute("BEGIN IMMEDIATE")
            try:
                c.execute("ALTER TABLE snapshot ADD COLUMN checksum TEXT")
                rows = c.execute("SELECT id, time, lon, lat, depth, u, v, codec FROM snapshot"
                                 ).fetchall()
                for sid, time, *blobs, codec in rows:
                    if codec == "zlib":
                        for name, blob in zip(("u", "v"), blobs[3:]):
                            try:
                                zlib.decompress(blob)
                            except zlib.error as exc:
                                raise DatabaseError(
                                    f"{self.path}: snapshot {time} is damaged ({name}: {exc}); "
                                    "the upgrade to schema version 2 is not made") from None
                    c.execute("UPDATE snapshot SET checksum = ? WHERE id = ?",
                              (checksum(blobs), sid))
                c.execute("INSERT INTO schema_version VALUES (?, ?, ?)",
                          (SCHEMA_VERSION, "ocean_current", _now()))
                c.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
                c.execute("COMMIT")
            except BaseException:
                c.execute("ROLLBACK")
                raise
        self.schema_version = SCHEMA_VERSION
        log.warning(f"{self.path}: upgraded to schema version {SCHEMA_VERSION} "
                    f"({len(rows)} snapshot checksums)")

    def _diagnosis(self) -> str:
        """SQLite's quick_check, where a statement failed: says whether the file is damaged."""
        try:
            rows = self._conn.execute("PRAGMA quick_check(3)").fetchall()
        except sqlite3.Error as exc:
            return f"quick_check failed: {exc}"
        found = "; ".join(r[0] for r in rows)
        return "quick_check: ok" if found == "ok" else f"quick_check: damaged: {found}"

    def close(self) -> None:
        """Close the connection (the WAL is checkpointed when the last one closes)."""
        with self._lock:
            self._conn.close()

    def __enter__(self) -> CurrentDatabase:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def connection(self) -> sqlite3.Connection:
        """The SQLite connection, for plain SQL retrievals (read only, please)."""
        return self._conn

    # ------------------------------------------------------------------ ingest
    @_sql_errors("ingest into the database")
    def ingest(self, paths: Sequence[str], *, replace: bool = False,
               progress=None, **reader_options) -> list[IngestResult]:
        """Ingest NetCDF files, one transaction per file.

        Every file is opened and validated (variables, units, axes, times, duplicates) before
        any is written. An existing snapshot is refused unless ``replace`` is true; then it is
        replaced atomically. ``reader_options`` go to :func:`open_current_file`.
        """
        files: list[CurrentFile] = []
        try:
            seen: dict[str, str] = {}
            for p in paths:
                f = open_current_file(p, **reader_options)
                files.append(f)
                for t in f.times:
                    if t in seen:
                        raise InputFileError(f"{p}: snapshot {t} is also in {seen[t]}")
                    seen[t] = p
            if not replace:
                for f in files:
                    existing = self._existing(f.times)
                    if existing:
                        raise SnapshotExistsError(
                            f"{f.path}: snapshot {existing[0]} is already in {self.path} "
                            f"(from {self._source_of(existing[0])}); use --replace to replace it")
            self._writer()
            results = []
            for f in files:
                results.append(self._ingest_file(f, replace, progress))
            return results
        finally:
            for f in files:
                f.close()

    def _existing(self, times: Iterable[str]) -> list[str]:
        times = list(times)
        out = []
        for i in range(0, len(times), 500):
            chunk = times[i:i + 500]
            q = f"SELECT time FROM snapshot WHERE time IN ({','.join('?' * len(chunk))})"
            out += [r[0] for r in self._conn.execute(q, chunk)]
        return sorted(out)

    def _source_of(self, time: str) -> str:
        row = self._conn.execute("SELECT f.name FROM snapshot s JOIN source_file f "
                                 "ON f.id = s.source_id WHERE s.time = ?", (time,)).fetchone()
        return row[0] if row else "?"

    def _ingest_file(self, f: CurrentFile, replace: bool, progress) -> IngestResult:
        digest = f.sha256()
        c = self._conn
        rows_total = 0
        replaced: list[str] = []
        with self._lock:
            c.execute("BEGIN IMMEDIATE")
            try:
                cur = c.execute(
                    "INSERT INTO source_file (name, path, sha256, size_bytes, ingested_at, "
                    "u_variable, v_variable, u_units, v_units, grid, attributes, synthetic) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                    (f.name, f.path, digest, f.size_bytes, _now(), f.u_name, f.v_name,
                     f.u_units, f.v_units, json.dumps(f.grid_description()),
                     json.dumps(f.attributes), int(f.synthetic)))
                source_id = cur.lastrowid
                for step, time in enumerate(f.times):
                    u, v = f.read_step(step)
                    valid = np.isfinite(u)
                    n_valid = int(valid.sum())
                    if n_valid == 0:
                        raise InputFileError(f"{f.path}: every velocity of snapshot {time} is "
                                             f"invalid (fill value, NaN or land) in "
                                             f"{f.u_name!r}/{f.v_name!r}")
                    old = c.execute("SELECT id FROM snapshot WHERE time = ?", (time,)).fetchone()
                    if old is not None:
                        if not replace:
                            raise SnapshotExistsError(
                                f"{f.path}: snapshot {time} is already in {self.path}; use "
                                "--replace to replace it")
                        c.execute("DELETE FROM current WHERE snapshot_id = ?", (old[0],))
                        c.execute("DELETE FROM snapshot WHERE id = ?", (old[0],))
                        replaced.append(time)
                    dtype = _lossless_dtype(u, v)
                    blobs = (_pack(f.lon, "<f8"), _pack(f.lat, "<f8"), _pack(f.depth, "<f8"),
                             zlib.compress(_pack(u, dtype), 1), zlib.compress(_pack(v, dtype), 1))
                    cur = c.execute(
                        "INSERT INTO snapshot (time, epoch, source_id, step_index, n_depth, "
                        "n_lat, n_lon, valid_cells, value_dtype, codec, lon, lat, depth, u, v, "
                        "checksum) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                        (time, epoch_seconds(time), source_id, step, *u.shape, n_valid, dtype,
                         "zlib", *blobs, checksum(blobs)))
                    sid = cur.lastrowid
                    # Rows in primary-key order (lon, lat, depth): the B-tree is appended to.
                    ut, vt = u.transpose(2, 1, 0), v.transpose(2, 1, 0)
                    mask = valid.transpose(2, 1, 0)
                    i, j, k = np.nonzero(mask)
                    c.executemany(
                        "INSERT INTO current (snapshot_id, lon, lat, depth, u, v) "
                        "VALUES (?, ?, ?, ?, ?, ?)",
                        zip([sid] * n_valid, f.lon[i].tolist(), f.lat[j].tolist(),
                            f.depth[k].tolist(), ut[mask].tolist(), vt[mask].tolist()))
                    rows_total += n_valid
                    if progress:
                        progress(f"{f.name}: {time} ({n_valid} cells)")
                # The catalog says exactly what the database holds: a source whose snapshots
                # have all been replaced goes.
                c.execute("DELETE FROM source_file WHERE id NOT IN "
                          "(SELECT DISTINCT source_id FROM snapshot)")
                c.execute("COMMIT")
            except BaseException:
                c.execute("ROLLBACK")
                raise
        return IngestResult(f.path, list(f.times), rows_total, replaced)

    # ------------------------------------------------------------------ catalog
    @_sql_errors("list the snapshots")
    def times(self) -> list[str]:
        """Every snapshot time, ascending."""
        with self._lock:
            return [r[0] for r in self._conn.execute("SELECT time FROM snapshot ORDER BY time")]

    @_sql_errors("list the snapshots")
    def months(self) -> list[dict]:
        """One entry per snapshot: time, source file, grid shape, valid cells."""
        q = ("SELECT s.time, f.name, s.n_depth, s.n_lat, s.n_lon, s.valid_cells, f.synthetic "
             "FROM snapshot s JOIN source_file f ON f.id = s.source_id ORDER BY s.time")
        with self._lock:
            return [{"time": t, "source": n, "shape": [a, b, c], "valid_cells": vc,
                     "synthetic": bool(sy)}
                    for t, n, a, b, c, vc, sy in self._conn.execute(q)]

    @_sql_errors("read the catalog")
    def info(self) -> dict:
        """Sources, grid, depth range and row counts."""
        with self._lock:
            c = self._conn
            sources = []
            for row in c.execute(
                    "SELECT f.id, f.name, f.sha256, f.size_bytes, f.ingested_at, f.u_variable, "
                    "f.v_variable, f.u_units, f.v_units, f.grid, f.synthetic, "
                    "(SELECT count(*) FROM snapshot s WHERE s.source_id = f.id) "
                    "FROM source_file f ORDER BY f.id"):
                grid = json.loads(row[9])
                sources.append({
                    "name": row[1], "sha256": row[2], "size_bytes": row[3],
                    "ingested_at": row[4], "variables": [row[5], row[6]],
                    "units": [row[7], row[8]], "synthetic": bool(row[10]),
                    "snapshots": row[11],
                    "grid": {k: grid[k] for k in ("lon", "lat", "depth")},
                })
            snap = c.execute("SELECT count(*), min(time), max(time), sum(valid_cells) "
                             "FROM snapshot").fetchone()
            # Ranges from the snapshots' own axes (a few kB each), not from a scan of the row
            # table (which holds one row per valid cell: minutes at the paper's 1.9e8 rows).
            ranges: dict[str, list[float]] = {}
            for axes in c.execute("SELECT lon, lat, depth FROM snapshot"):
                for name, blob in zip(("lon", "lat", "depth"), axes):
                    a = np.frombuffer(blob, dtype="<f8")
                    lo, hi = ranges.get(name, [math.inf, -math.inf])
                    ranges[name] = [min(lo, float(a.min())), max(hi, float(a.max()))]
            version = c.execute("SELECT max(version) FROM schema_version").fetchone()[0]
        empty = [None, None]
        return {
            "database": self.path, "schema_version": version,
            "size_bytes": os.path.getsize(self.path),
            "snapshots": snap[0], "first": snap[1], "last": snap[2],
            "rows": snap[3] or 0, "valid_cells": snap[3] or 0,
            "depth_range_m": ranges.get("depth", empty), "lon_range": ranges.get("lon", empty),
            "lat_range": ranges.get("lat", empty), "sources": sources,
        }

    # ------------------------------------------------------------------ retrieval
    @_sql_errors("find the snapshot")
    def resolve_time(self, time: str | None) -> str:
        """The one snapshot time that ``time`` names (full timestamp, YYYY-MM-DD or YYYY-MM);
        ``None`` is the first snapshot."""
        with self._lock:
            if time is None:
                row = self._conn.execute("SELECT min(time) FROM snapshot").fetchone()
                if row[0] is None:
                    raise TimeSelectionError(f"{self.path}: the database has no snapshot")
                return row[0]
            kind, key = classify(time)
            if kind == "instant":
                found = [r[0] for r in self._conn.execute(
                    "SELECT time FROM snapshot WHERE time = ?", (key,))]
            else:
                found = [r[0] for r in self._conn.execute(
                    "SELECT time FROM snapshot WHERE time >= ? AND time < ? ORDER BY time",
                    (key, key + "\x7f"))]
        if len(found) == 1:
            return found[0]
        if not found:
            available = self.times()
            shown = ", ".join(available[:12]) + (" ..." if len(available) > 12 else "")
            raise TimeSelectionError(f"no snapshot at {time!r} in {self.path} "
                                     f"(available: {shown or 'none'})")
        raise TimeSelectionError(f"{time!r} matches {len(found)} snapshots: "
                                 f"{', '.join(found)}; give the full timestamp")

    @_sql_errors("find the snapshots around an instant")
    def bracket(self, instant: str) -> tuple[tuple[str, float], tuple[str, float]]:
        """The snapshots just before/at and just after ``instant`` (ISO): for time interpolation."""
        e = epoch_seconds(instant)
        with self._lock:
            lo = self._conn.execute("SELECT time, epoch FROM snapshot WHERE epoch <= ? "
                                    "ORDER BY epoch DESC LIMIT 1", (e,)).fetchone()
            hi = self._conn.execute("SELECT time, epoch FROM snapshot WHERE epoch >= ? "
                                    "ORDER BY epoch LIMIT 1", (e,)).fetchone()
        if lo is None or hi is None:
            first, last = self.time_range()
            raise TimeSelectionError(f"time {instant} is outside the snapshots of {self.path} "
                                     f"({first} .. {last}); nothing is extrapolated in time")
        return (lo[0], lo[1]), (hi[0], hi[1])

    @_sql_errors("read the time range")
    def time_range(self) -> tuple[str | None, str | None]:
        with self._lock:
            row = self._conn.execute("SELECT min(time), max(time) FROM snapshot").fetchone()
        return row[0], row[1]

    @_sql_errors("load the snapshot")
    def snapshot(self, time: str | None = None) -> Snapshot:
        """The snapshot that ``time`` names, as arrays (cached; reloaded if replaced)."""
        key = self.resolve_time(time)
        with self._lock:
            check = ", s.checksum" if self.schema_version >= 2 else ", NULL"
            row = self._conn.execute(
                "SELECT s.id, s.n_depth, s.n_lat, s.n_lon, s.value_dtype, s.lon, s.lat, "
                "s.depth, s.u, s.v, f.name, s.codec" + check + " FROM snapshot s JOIN "
                "source_file f ON f.id = s.source_id WHERE s.time = ?", (key,)).fetchone()
            if row is None:  # replaced or removed between the two statements
                raise TimeSelectionError(f"snapshot {key} vanished from {self.path}; try again")
            cached = self._cache.get(key)
            if cached is not None and cached.snapshot_id == row[0]:
                return cached
            sid, nz, ny, nx, dtype = row[:5]
            blobs, source, codec, stored = row[5:10], row[10], row[11], row[12]
            damaged = (f"{self.path}: snapshot {key} is damaged ({{}}); re-ingest it from "
                       f"{source} with --replace")
            if stored is not None:
                found = checksum(blobs)
                if found != stored:
                    bad = [n for n, a, b in zip(BLOB_NAMES, found[6:].split(","),
                                                stored[6:].split(",")) if a != b]
                    raise DatabaseError(damaged.format(
                        f"the checksum of its {'/'.join(bad) or 'data'} does not match"))
            shapes = ((nx,), (ny,), (nz,), (nz, ny, nx), (nz, ny, nx))
            arrays = []
            for name, blob, shape in zip(BLOB_NAMES, blobs, shapes):
                packed = name in ("u", "v")
                try:
                    if packed and codec == "zlib":
                        blob = zlib.decompress(blob)
                    a = np.frombuffer(blob, dtype=np.dtype(dtype if packed else "<f8"))
                    a = a.astype(np.float64).reshape(shape)
                except (zlib.error, ValueError) as exc:
                    raise DatabaseError(damaged.format(f"{name}: {exc}")) from None
                a.flags.writeable = False
                arrays.append(a)
            snap = Snapshot(time=key, lon=arrays[0], lat=arrays[1], depth=arrays[2],
                            u=arrays[3], v=arrays[4], source=source, snapshot_id=sid)
            self._cache[key] = snap
            return snap

    @_sql_errors("find the snapshot")
    def snapshot_id(self, time: str) -> int | None:
        """The current row id of snapshot ``time`` (changes when it is replaced)."""
        with self._lock:
            row = self._conn.execute("SELECT id FROM snapshot WHERE time = ?", (time,)).fetchone()
        return row[0] if row else None

    def field(self, time: str | None = None, *, time_interpolation: str = "none"):
        """The :class:`~ocean_current_core.field.CurrentField` at ``time``.

        ``time_interpolation="none"``: ``time`` names one snapshot, as in :meth:`snapshot`.
        ``"linear"``: ``time`` is any instant between the first and last snapshots, and the
        field blends the two snapshots around it linearly in time.
        """
        from .field import field_at
        return field_at(self, time, time_interpolation)
