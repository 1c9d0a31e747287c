"""The catalog: what the database holds (snapshots, their sources, ranges), read with SQL on
the small tables only; the row table (one row per valid cell) is never scanned here."""

from __future__ import annotations

import json
import math
import os
import sqlite3

import numpy as np

from ..source import GridAxes


def times(conn: sqlite3.Connection) -> list[tuple[str, float]]:
    """Every snapshot's (time, epoch), ascending."""
    return [(t, e) for t, e in conn.execute("SELECT time, epoch FROM snapshot ORDER BY time")]


def months(conn: sqlite3.Connection) -> list[dict]:
    """One entry per snapshot: time, source file, grid shape (depth, lat, lon), valid cells."""
    q = ("SELECT s.time, f.name, s.n_depth, s.n_lat, s.n_lon, s.valid_cells, f.synthetic "
         "FROM snapshot s JOIN source_file f ON f.id = s.source_id ORDER BY s.time")
    return [{"time": t, "source": n, "shape": [a, b, c], "valid_cells": vc,
             "synthetic": bool(sy)} for t, n, a, b, c, vc, sy in conn.execute(q)]


def info(conn: sqlite3.Connection, path: str) -> dict:
    """Sources, grid, ranges and row counts: ``depth_range_m`` the depths that hold valid
    data, ``level_range_m`` the grid's levels (deeper where the bottom levels are masked)."""
    c = conn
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
            "grid": {k: grid[k] for k in ("lon", "lat", "depth", "layout", "vertical",
                                          "crs_source", "crs_given", "component_files")
                     if k in grid},
        })
    snap = c.execute("SELECT count(*), min(time), max(time), sum(valid_cells) "
                     "FROM snapshot").fetchone()
    # Ranges from the snapshots' own axes (a few kB each), not from a scan of the row table
    # (one row per valid cell: 0.24 s at 725k rows, about a minute at the paper's 1.9e8).
    ranges: dict[str, list[float]] = {}
    for axes in c.execute("SELECT lon, lat, depth FROM snapshot"):
        for name, blob in zip(("lon", "lat", "depth"), axes):
            a = np.frombuffer(blob, dtype="<f8")
            lo, hi = ranges.get(name, [math.inf, -math.inf])
            ranges[name] = [min(lo, float(a.min())), max(hi, float(a.max()))]
    # The depths of the valid cells (the deepest level of a profile whose bottom levels are
    # masked is not a depth with data): two seeks per snapshot on the (snapshot_id, depth)
    # index, no scan.
    valid = c.execute("SELECT min((SELECT min(depth) FROM current WHERE snapshot_id = s.id)), "
                      "max((SELECT max(depth) FROM current WHERE snapshot_id = s.id)) "
                      "FROM snapshot s").fetchone()
    version = c.execute("SELECT max(version) FROM schema_version").fetchone()[0]
    empty = [None, None]
    return {
        "database": path, "schema_version": version, "size_bytes": os.path.getsize(path),
        "snapshots": snap[0], "first": snap[1], "last": snap[2],
        "rows": snap[3] or 0, "valid_cells": snap[3] or 0,
        "depth_range_m": list(valid) if valid[0] is not None else empty,
        "depth_range_of": "valid cells",
        "level_range_m": ranges.get("depth", empty), "lon_range": ranges.get("lon", empty),
        "lat_range": ranges.get("lat", empty), "sources": sources,
    }


def snapshot_id(conn: sqlite3.Connection, time: str) -> int | None:
    """The current row id of snapshot ``time`` (a new one when it is replaced)."""
    row = conn.execute("SELECT id FROM snapshot WHERE time = ?", (time,)).fetchone()
    return row[0] if row else None


def snapshot_token(conn: sqlite3.Connection, time: str, checksums: bool
                   ) -> tuple[int, str | None] | None:
    """Snapshot ``time``'s row id and its blobs' checksum (schema 2 on): what changes when it
    is replaced, and what differs when another database is put at the same path."""
    sql = "SELECT id, checksum FROM snapshot WHERE time = ?" if checksums else \
        "SELECT id, NULL FROM snapshot WHERE time = ?"
    row = conn.execute(sql, (time,)).fetchone()
    return (row[0], row[1]) if row else None


def grid(conn: sqlite3.Connection, time: str, layouts: bool = True) -> GridAxes | None:
    """The axes of snapshot ``time`` (uncompressed blobs: no u/v decoded); 2-D positions and
    per-column level depths in their shapes (``layouts``: schema 3 on)."""
    extra = ", layout, levels" if layouts else ", 'regular', 'shared'"
    row = conn.execute("SELECT lon, lat, depth, n_depth, n_lat, n_lon" + extra +
                       " FROM snapshot WHERE time = ?", (time,)).fetchone()
    if row is None:
        return None
    lon, lat, depth = (np.frombuffer(b, dtype="<f8").copy() for b in row[:3])
    nz, ny, nx = row[3:6]
    if row[6] == "curvilinear":
        lon, lat = lon.reshape(ny, nx), lat.reshape(ny, nx)
    if row[7] == "columns":
        depth = depth.reshape(nz, ny, nx)
    return GridAxes(lon=lon, lat=lat, depth=depth)
