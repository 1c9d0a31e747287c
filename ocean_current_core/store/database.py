"""The current database: one SQLite file, the paper's "lightweight database", as a source.

Two representations of each snapshot are written in the same transaction:

* ``current``: the paper's current data list, one row per valid cell
  ``(snapshot_id, lon, lat, depth, u, v)``, so that the paper's retrievals (by date, by depth
  layer, by a longitude/latitude range) are plain SQL (the view ``current_data`` adds the time);
* ``snapshot``: the grid axes and the u/v arrays as binary blobs with their checksum, the fast
  path that :meth:`CurrentDatabase.snapshot` loads in milliseconds.

:class:`CurrentDatabase` satisfies the source protocol (``ocean_current_core.source``): times,
the bracket around an instant, a change token (the snapshot's row id, new on replacement), the
grid's axes, and a region of a snapshot (cut from the decoded whole, which is kept in the memory
budget). The pieces it is made of: ``schema`` (the file: opening, upgrading), ``ingest``
(validate all, then write), ``catalog`` (what it holds), ``blobs`` (encoding, checksums,
decoding).
"""

from __future__ import annotations

import functools
import os
import sqlite3
import threading
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from ..errors import DatabaseError, TimeSelectionError
from ..memory import MemoryBudget, default_budget
from ..notes import say_once
from ..readers import ReaderOptions
from ..snapshot import Region, Snapshot
from ..source import GridAxes
from .. import times as _times
from . import catalog, ingest as _ingest, maintenance, schema
from .blobs import decode
from .ingest import IngestResult
from .schema import APPLICATION_ID, SCHEMA_VERSION

T = TypeVar("T")


def _sql_errors(what: str) -> Callable[[Callable[..., T]], Callable[..., T]]:
    """Turn SQLite's own errors into a DatabaseError naming the file (a damaged file, a lock
    held too long, a read-only file...), so that no ``sqlite3`` traceback reaches a user."""
    def wrap(method: Callable[..., T]) -> Callable[..., T]:
        @functools.wraps(method)
        def inner(self: CurrentDatabase, *args: Any, **kwargs: Any) -> T:
            try:
                with self._lock:
                    return method(self, *args, **kwargs)
            except sqlite3.Error as exc:
                raise DatabaseError(f"{self.path}: cannot {what}: {exc} "
                                    f"({schema.diagnosis(self._conn)})") from None
        return inner
    return wrap


class CurrentDatabase:
    """An ocean current database in one SQLite file (longer than 200 lines: reading, ingest,
    delete and compact of one file under one connection and its transactions).

    ``CurrentDatabase(path)`` opens an existing database (read-only until it is written to);
    ``create=True`` makes a new one when the file does not exist (or is empty) and opens it
    for writing. A file that is not ours, or that has a newer schema version, is refused before
    anything is written. Decoded snapshots are kept in ``budget`` (the process's default
    budget unless one is given).
    """

    #: Served whole (the source protocol's ``tile``): a snapshot is one blob, read at once.
    tile: tuple[int, ...] | None = None

    def __init__(self, path: str | os.PathLike[str], *, create: bool = False,
                 budget: MemoryBudget | None = None) -> None:
        self.path = os.fspath(path)
        schema.check_database_path(self.path)
        self.budget = budget or default_budget()
        self._lock = threading.RLock()
        self._writable = False
        self.immutable = False
        exists = os.path.exists(self.path) and os.path.getsize(self.path) > 0
        if not exists and not create:
            raise DatabaseError(f"{self.path}: no such database (create one with "
                                f"'ocean-current ingest --db {self.path} FILE')")
        if exists:
            schema.check_header(self.path)
        if create:
            self._conn = schema.open_for_writing(self.path)
            self._writable = True
        else:
            self._conn, self.immutable = schema.open_for_reading(self.path)
        self.schema_version = self._identify(create)

    def _identify(self, create: bool) -> int:
        try:
            c = self._conn
            app_id = c.execute("PRAGMA application_id").fetchone()[0]
            version = c.execute("PRAGMA user_version").fetchone()[0]
            tables = c.execute("SELECT count(*) FROM sqlite_master WHERE type = 'table'"
                               ).fetchone()[0]
        except sqlite3.DatabaseError as exc:
            self._conn.close()
            raise DatabaseError(f"{self.path}: not a usable SQLite database ({exc})") from None
        problem = None
        if app_id == 0 and tables == 0 and version == 0:
            if create:
                schema.initialise(self._conn)
                return SCHEMA_VERSION
            problem = "an empty SQLite file, not an ocean current database"
        elif app_id != APPLICATION_ID:
            problem = (f"not an ocean current database (SQLite application_id {app_id:#x}, "
                       f"expected {APPLICATION_ID:#x})")
        elif version > SCHEMA_VERSION:
            problem = (f"schema version {version} is newer than this software's "
                       f"{SCHEMA_VERSION}; upgrade ocean_current to read it")
        elif version < 1:
            problem = f"schema version {version} is not valid"
        if problem:
            self._conn.close()
            raise DatabaseError(f"{self.path}: {problem}")
        if version < SCHEMA_VERSION:
            say_once(f"v{version}:{os.path.abspath(self.path)}",
                     f"{self.path}: schema version {version}, read as regular grids"
                     f"{' without blob checksums' if version < 2 else ''}; it is upgraded "
                     f"to version {SCHEMA_VERSION} on its next write")
        return version

    @property
    def name(self) -> str:
        """The database's path (the source's name in messages)."""
        return self.path

    @property
    def connection(self) -> sqlite3.Connection:
        """The SQLite connection, for plain SQL retrievals (read only, please)."""
        return self._conn

    def close(self) -> None:
        """Close the connection (the WAL is checkpointed when the last writer closes)."""
        with self._lock:
            self._conn.close()

    def __enter__(self) -> CurrentDatabase:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ ingest
    def _writer(self) -> sqlite3.Connection:
        """The connection, reopened for writing (and the schema upgraded) on the first write."""
        if not self._writable:
            conn = schema.open_for_writing(self.path)
            self._conn.close()
            self._conn, self._writable = conn, True
        if self.schema_version < SCHEMA_VERSION:
            schema.upgrade(self._conn, self.path, self.schema_version)
            self.schema_version = SCHEMA_VERSION
        return self._conn

    @_sql_errors("ingest into the database")
    def ingest(self, paths: Sequence[str], *, replace: bool = False,
               progress: Callable[[str], None] | None = None,
               options: ReaderOptions | None = None) -> list[IngestResult]:
        """Ingest NetCDF files, one transaction per file.

        Every file is opened and validated (variables, units, axes, times, duplicates, the
        database's one grid: ``store.grids``) before any is written. An existing snapshot is
        refused unless ``replace`` is true; then it is replaced atomically; a file on another
        grid is refused unless the files replace every snapshot (then in one transaction).
        ``options`` (:class:`~ocean_current_core.readers.ReaderOptions`) go to the readers.
        """
        files = _ingest.open_all(self._conn, self.path, paths, replace,
                                 options or ReaderOptions())
        try:
            # One grid per database (``grids``): checked before anything is written, and
            # again inside each write transaction.
            grids = _ingest.grids_of(files)
            regrid = _ingest.check_grids(self._conn, self.path, grids, replace)
            conn = self._writer()
            if regrid:  # every snapshot replaced by another grid's: all files at once
                return _ingest.write_files(conn, self.path, files, replace, progress, grids)
            return [_ingest.write_file(conn, self.path, f, replace, progress, g)
                    for f, g in zip(files, grids)]
        finally:
            for f in files:
                f.close()

    @_sql_errors("delete the snapshot")
    def delete(self, time: str) -> str:
        """Remove snapshot ``time`` in one transaction (see :func:`maintenance.delete_snapshot`);
        a time not there is refused, naming what is, before anything is opened for writing."""
        _times.resolve_to_remove(self.times(), time, self.path)
        return maintenance.delete_snapshot(self._writer(), self.path, time)

    @_sql_errors("compact the database")
    def compact(self) -> dict[str, int]:
        """Give back the space of deleted and replaced snapshots (``VACUUM``)."""
        return maintenance.vacuum(self._writer(), self.path)

    # ------------------------------------------------------------------ catalog
    @_sql_errors("list the snapshots")
    def times(self) -> list[str]:
        """Every snapshot time, ascending."""
        return [t for t, _ in catalog.times(self._conn)]

    @_sql_errors("list the snapshots")
    def months(self) -> list[dict]:
        """One entry per snapshot: time, source file, grid shape (depth, lat, lon), cells."""
        return catalog.months(self._conn)

    @_sql_errors("read the catalog")
    def catalog_sources(self) -> list[dict]:
        """The source files: name, global attributes (JSON text), synthetic flag."""
        rows = self._conn.execute("SELECT name, attributes, synthetic FROM source_file")
        return [{"name": n, "attributes": a, "synthetic": bool(s)} for n, a, s in rows]

    @_sql_errors("read the catalog")
    def info(self) -> dict:
        """Sources, grid, depth range and row counts."""
        return catalog.info(self._conn, self.path)

    @_sql_errors("find the snapshot")
    def resolve_time(self, time: str | None) -> str:
        """The one snapshot time that ``time`` names (full timestamp, YYYY-MM-DD or YYYY-MM);
        ``None`` is the first snapshot."""
        return _times.resolve_snapshot(self.times(), time, self.path)

    @_sql_errors("find the snapshots around an instant")
    def bracket(self, instant: str) -> tuple[tuple[str, float], tuple[str, float]]:
        """The snapshots just before/at and just after ``instant`` (ISO), with their epochs."""
        rows = catalog.times(self._conn)
        return _times.bracket([t for t, _ in rows], [e for _, e in rows], instant, self.path)

    @_sql_errors("read the time range")
    def time_range(self) -> tuple[str | None, str | None]:
        """The first and last snapshot times (None, None when empty)."""
        found = self.times()
        return (found[0], found[-1]) if found else (None, None)

    @_sql_errors("find the snapshot")
    def snapshot_id(self, time: str) -> int | None:
        """The current row id of snapshot ``time`` (changes when it is replaced)."""
        return catalog.snapshot_id(self._conn, time)

    @_sql_errors("read the snapshot table")
    def change_token(self, time: str) -> tuple[int, str | None] | None:
        """The source protocol's change token: the snapshot's row id and checksum (so that a
        replaced snapshot, or another database copied over this one, is never served from
        what was cached of the old)."""
        return catalog.snapshot_token(self._conn, time, self.schema_version >= 2)

    # ------------------------------------------------------------------ retrieval
    @_sql_errors("read the grid")
    def grid(self, time: str) -> GridAxes:
        """The axes of snapshot ``time`` (no data decoded)."""
        found = catalog.grid(self._conn, time, self.schema_version >= 3)
        if found is None:
            raise TimeSelectionError(f"no snapshot {time} in {self.path}")
        return found

    def read_region(self, time: str, region: Region) -> Snapshot:
        """The columns of ``region`` of snapshot ``time`` (cut from the decoded whole)."""
        whole = self.snapshot(time)
        if region == Region.whole(*whole.u.shape[1:]):
            return whole
        return whole.cut(region)

    @_sql_errors("load the snapshot")
    def snapshot(self, time: str | None = None) -> Snapshot:
        """The snapshot that ``time`` names, as arrays (kept in the memory budget; reloaded
        when it has been replaced)."""
        key = self.resolve_time(time)
        token = catalog.snapshot_token(self._conn, key, self.schema_version >= 2)
        if token is None:  # replaced or removed between the two statements
            raise TimeSelectionError(f"snapshot {key} vanished from {self.path}; try again")
        sid = token[0]
        cache_key = ("snapshot", os.path.abspath(self.path), key, token)
        return self.budget.get_or_make(cache_key, lambda: self._decode(key, sid))

    def _decode(self, key: str, sid: int) -> tuple[Snapshot, int]:
        check = ", s.checksum" if self.schema_version >= 2 else ", NULL"
        layout = ", s.layout, s.levels, s.held_above" if self.schema_version >= 3 else \
            ", 'regular', 'shared', 1"
        row = self._conn.execute(
            "SELECT s.n_depth, s.n_lat, s.n_lon, s.value_dtype, s.codec, s.lon, s.lat, "
            "s.depth, s.u, s.v, f.name" + check + layout + " FROM snapshot s JOIN source_file "
            "f ON f.id = s.source_id WHERE s.id = ?", (sid,)).fetchone()
        if row is None:
            raise TimeSelectionError(f"snapshot {key} vanished from {self.path}; try again")
        snap = decode(self.path, key, sid, tuple(row[0:3]), row[3], row[4], row[5:10],
                      row[10], row[11], layout=(row[12], row[13], bool(row[14])))
        return snap, snap.nbytes
