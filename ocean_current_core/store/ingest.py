"""Ingest: every file validated first, then each written in one transaction of its own (the
catalog row, the snapshot blobs with their checksum, and the paper's row table)."""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputFileError, SnapshotExistsError
from ..readers.options import ReaderOptions
from ..times import epoch_seconds
from .blobs import checksum, encode
from .grids import HeldGrid, check_ingest, file_grids, s_coordinate_of, sqlite_grids
from .schema import now, rollback

if TYPE_CHECKING:
    from ..readers import CurrentFile


@dataclass(frozen=True)
class IngestResult:
    """What one ingested file added."""

    file: str
    times: list[str]
    rows: int
    replaced: list[str]


def open_all(conn: sqlite3.Connection, db_path: str, paths: Sequence[str], replace: bool,
             options: ReaderOptions) -> list[CurrentFile]:
    """Open and validate every file (variables, units, axes, times, duplicates, snapshots
    already there) before anything is written; on any error every file is closed again."""
    from ..readers import open_current_files  # here: the readers load netCDF4, reading needs not
    files = open_current_files(paths, options)
    try:
        if not replace:
            for f in files:
                found = existing(conn, f.times)
                if found:
                    raise SnapshotExistsError(
                        f"{f.path}: snapshot {found[0]} is already in {db_path} "
                        f"(from {source_of(conn, found[0])}); use --replace to replace it")
    except BaseException:
        for f in files:
            f.close()
        raise
    return files


def existing(conn: sqlite3.Connection, times: Iterable[str]) -> list[str]:
    """Which of ``times`` the database holds."""
    times = list(times)
    out = []
    for i in range(0, len(times), 500):
        chunk = times[i:i + 500]
        q = f"SELECT time FROM snapshot WHERE time IN ({','.join('?' * len(chunk))})"
        out += [r[0] for r in conn.execute(q, chunk)]
    return sorted(out)


def source_of(conn: sqlite3.Connection, time: str) -> str:
    """The name of the file snapshot ``time`` came from."""
    row = conn.execute("SELECT f.name FROM snapshot s JOIN source_file f "
                       "ON f.id = s.source_id WHERE s.time = ?", (time,)).fetchone()
    return row[0] if row else "?"


def _rows(sid: int, lon: np.ndarray, lat: np.ndarray, depth: np.ndarray, u: np.ndarray,
          v: np.ndarray, valid: np.ndarray) -> Iterable[tuple]:
    """The paper's rows of one snapshot, in primary-key order where the axes are regular
    (lon, lat, depth: the B-tree is appended to); every cell its own position and depth."""
    ut, vt = u.transpose(2, 1, 0), v.transpose(2, 1, 0)
    mask = valid.transpose(2, 1, 0)
    i, j, k = np.nonzero(mask)
    if lon.ndim == 2:
        lons, lats = lon[j, i], lat[j, i]
    else:
        lons, lats = lon[i], lat[j]
    depths = depth[k, j, i] if depth.ndim == 3 else depth[k]
    n = i.size
    return zip([sid] * n, lons.tolist(), lats.tolist(), depths.tolist(), ut[mask].tolist(),
               vt[mask].tolist())


def grids_of(files: Sequence[CurrentFile]) -> list[HeldGrid]:
    """The grid each file brings, with its times (for :func:`~.grids.check_ingest`)."""
    return file_grids(files)


def check_grids(conn: sqlite3.Connection, db_path: str, incoming: Sequence[HeldGrid],
                replace: bool) -> bool:
    """The one rule of both stores (``grids``) against what the database holds now; whether
    the ingest changes the database's grid (it then replaces every snapshot)."""
    return check_ingest(incoming, sqlite_grids(conn), db_path, replace)


def write_file(conn: sqlite3.Connection, db_path: str, f: CurrentFile, replace: bool,
               progress: Callable[[str], None] | None,
               grid: HeldGrid | None = None) -> IngestResult:
    """One validated file in one transaction: whole or not at all. ``grid`` (the file's) is
    checked against the database's inside the transaction, so that no other writer's file
    can slip in between the check and the write."""
    return write_files(conn, db_path, [f], replace, progress,
                       None if grid is None else [grid])[0]


def write_files(conn: sqlite3.Connection, db_path: str, files: Sequence[CurrentFile],
                replace: bool, progress: Callable[[str], None] | None,
                grids: Sequence[HeldGrid] | None = None) -> list[IngestResult]:
    """Validated files in ONE transaction (an ingest that changes the database's grid: the
    database holds the old grid or the new one, never both)."""
    c = conn
    c.execute("BEGIN IMMEDIATE")
    try:
        if grids is not None:
            check_grids(c, db_path, grids, replace)
        results = [_write_one(c, db_path, f, replace, progress) for f in files]
        c.execute("COMMIT")
    except BaseException:
        rollback(c)
        raise
    return results


def _write_one(c: sqlite3.Connection, db_path: str, f: CurrentFile, replace: bool,
               progress: Callable[[str], None] | None) -> IngestResult:
    """One file's rows, inside the caller's transaction."""
    digest = f.sha256()
    rows_total = 0
    replaced: list[str] = []
    grid = dict(f.grid_description())
    s_coordinate = s_coordinate_of(f)
    if s_coordinate is not None:
        grid["s_coordinate"] = s_coordinate
    cur = c.execute(
        "INSERT INTO source_file (name, path, sha256, size_bytes, ingested_at, "
        "u_variable, v_variable, u_units, v_units, grid, attributes, synthetic) "
        "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        (f.name, f.path, digest, f.size_bytes, now(), f.u_name, f.v_name,
         f.u_units, f.v_units, json.dumps(grid),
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
                raise SnapshotExistsError(f"{f.path}: snapshot {time} is already in "
                                          f"{db_path}; use --replace to replace it")
            c.execute("DELETE FROM current WHERE snapshot_id = ?", (old[0],))
            c.execute("DELETE FROM snapshot WHERE id = ?", (old[0],))
            replaced.append(time)
        depth = f.step_depth(step)
        blobs, dtype = encode(f.lon, f.lat, depth, u, v)
        layout = "curvilinear" if f.lon.ndim == 2 else "regular"
        levels = "columns" if depth.ndim == 3 else "shared"
        cur = c.execute(
            "INSERT INTO snapshot (time, epoch, source_id, step_index, n_depth, "
            "n_lat, n_lon, valid_cells, value_dtype, codec, lon, lat, depth, u, v, "
            "checksum, layout, levels, held_above) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (time, epoch_seconds(time), source_id, step, *u.shape, n_valid, dtype,
             "zlib", *blobs, checksum(blobs), layout, levels,
             int(getattr(f, "held_above", True))))
        sid = cur.lastrowid
        c.executemany(
            "INSERT INTO current (snapshot_id, lon, lat, depth, u, v) "
            "VALUES (?, ?, ?, ?, ?, ?)", _rows(int(sid or 0), f.lon, f.lat, depth, u, v, valid))
        rows_total += n_valid
        if progress:
            progress(f"{f.name}: {time} ({n_valid} cells)")
    # The catalog says exactly what the database holds: a source whose snapshots have
    # all been replaced goes.
    c.execute("DELETE FROM source_file WHERE id NOT IN "
              "(SELECT DISTINCT source_id FROM snapshot)")
    return IngestResult(f.path, list(f.times), rows_total, replaced)
