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
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import sqlite3
import threading
import zlib
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from .errors import DatabaseError, InputFileError, SnapshotExistsError, TimeSelectionError
from .readers import CurrentFile, open_current_file
from .snapshot import Snapshot
from .timeutil import classify, epoch_seconds, iso

APPLICATION_ID = 0x4F43464C  # "OCFL": ocean current field
SCHEMA_VERSION = 1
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
    v           BLOB    NOT NULL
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


class CurrentDatabase:
    """An ocean current database in one SQLite file.

    ``CurrentDatabase(path)`` opens an existing database; ``create=True`` makes a new one when
    the file does not exist (or is empty). A file that is not ours, or that has a newer schema
    version, is refused before anything is written.
    """

    def __init__(self, path: str | os.PathLike[str], *, create: bool = False) -> None:
        self.path = os.fspath(path)
        self._lock = threading.RLock()
        self._cache: dict[str, Snapshot] = {}
        exists = os.path.exists(self.path) and os.path.getsize(self.path) > 0
        if not exists and not create:
            raise DatabaseError(f"{self.path}: no such database (create one with "
                                f"'ocean-current ingest --db {self.path} FILE')")
        if exists:
            self._check_header()
        try:
            self._conn = sqlite3.connect(self.path, timeout=30.0, isolation_level=None,
                                         check_same_thread=False)
            self._conn.execute("PRAGMA busy_timeout = 30000")
            # WAL + NORMAL: a crash or kill never leaves a partial transaction; only a power
            # loss may forget the very last commit.
            self._conn.execute("PRAGMA synchronous = NORMAL")
            app_id = self._conn.execute("PRAGMA application_id").fetchone()[0]
            version = self._conn.execute("PRAGMA user_version").fetchone()[0]
            tables = self._conn.execute(
                "SELECT count(*) FROM sqlite_master WHERE type = 'table'").fetchone()[0]
        except sqlite3.DatabaseError as exc:
            raise DatabaseError(f"{self.path}: not a usable SQLite database ({exc})") from None
        if app_id == 0 and tables == 0 and version == 0:
            if not create:
                self._conn.close()
                raise DatabaseError(f"{self.path}: an empty SQLite file, not an ocean current "
                                    "database")
            self._initialise()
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
                    cur = c.execute(
                        "INSERT INTO snapshot (time, epoch, source_id, step_index, n_depth, "
                        "n_lat, n_lon, valid_cells, value_dtype, codec, lon, lat, depth, u, v) "
                        "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                        (time, epoch_seconds(time), source_id, step, *u.shape, n_valid, dtype,
                         "zlib", _pack(f.lon, "<f8"), _pack(f.lat, "<f8"),
                         _pack(f.depth, "<f8"), zlib.compress(_pack(u, dtype), 1),
                         zlib.compress(_pack(v, dtype), 1)))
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
                c.execute("COMMIT")
            except BaseException:
                c.execute("ROLLBACK")
                raise
        return IngestResult(f.path, list(f.times), rows_total, replaced)

    # ------------------------------------------------------------------ catalog
    def times(self) -> list[str]:
        """Every snapshot time, ascending."""
        with self._lock:
            return [r[0] for r in self._conn.execute("SELECT time FROM snapshot ORDER BY time")]

    def months(self) -> list[dict]:
        """One entry per snapshot: time, source file, grid shape, valid cells."""
        q = ("SELECT s.time, f.name, s.n_depth, s.n_lat, s.n_lon, s.valid_cells, f.synthetic "
             "FROM snapshot s JOIN source_file f ON f.id = s.source_id ORDER BY s.time")
        with self._lock:
            return [{"time": t, "source": n, "shape": [a, b, c], "valid_cells": vc,
                     "synthetic": bool(sy)}
                    for t, n, a, b, c, vc, sy in self._conn.execute(q)]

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
            rows = c.execute("SELECT count(*) FROM current").fetchone()[0]
            depth = c.execute("SELECT min(depth), max(depth) FROM current").fetchone()
            lon = c.execute("SELECT min(lon), max(lon) FROM current").fetchone()
            lat = c.execute("SELECT min(lat), max(lat) FROM current").fetchone()
            version = c.execute("SELECT max(version) FROM schema_version").fetchone()[0]
        return {
            "database": self.path, "schema_version": version,
            "size_bytes": os.path.getsize(self.path),
            "snapshots": snap[0], "first": snap[1], "last": snap[2],
            "rows": rows, "valid_cells": snap[3] or 0,
            "depth_range_m": list(depth), "lon_range": list(lon), "lat_range": list(lat),
            "sources": sources,
        }

    # ------------------------------------------------------------------ retrieval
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

    def time_range(self) -> tuple[str | None, str | None]:
        with self._lock:
            row = self._conn.execute("SELECT min(time), max(time) FROM snapshot").fetchone()
        return row[0], row[1]

    def snapshot(self, time: str | None = None) -> Snapshot:
        """The snapshot that ``time`` names, as arrays (cached; reloaded if replaced)."""
        key = self.resolve_time(time)
        with self._lock:
            row = self._conn.execute(
                "SELECT s.id, s.n_depth, s.n_lat, s.n_lon, s.value_dtype, s.lon, s.lat, "
                "s.depth, s.u, s.v, f.name, s.codec FROM snapshot s JOIN source_file f "
                "ON f.id = s.source_id WHERE s.time = ?", (key,)).fetchone()
            if row is None:  # replaced or removed between the two statements
                raise TimeSelectionError(f"snapshot {key} vanished from {self.path}; try again")
            cached = self._cache.get(key)
            if cached is not None and cached.snapshot_id == row[0]:
                return cached
            sid, nz, ny, nx, dtype = row[:5]
            shape = (nz, ny, nx)
            codec = row[11]

            def arr(blob: bytes, dt: str, shp, packed: bool = False) -> np.ndarray:
                if packed and codec == "zlib":
                    blob = zlib.decompress(blob)
                a = np.frombuffer(blob, dtype=np.dtype(dt)).astype(np.float64)
                a = a.reshape(shp)
                a.flags.writeable = False
                return a

            snap = Snapshot(time=key, lon=arr(row[5], "<f8", (nx,)),
                            lat=arr(row[6], "<f8", (ny,)), depth=arr(row[7], "<f8", (nz,)),
                            u=arr(row[8], dtype, shape, True), v=arr(row[9], dtype, shape, True),
                            source=row[10], snapshot_id=sid)
            self._cache[key] = snap
            return snap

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
