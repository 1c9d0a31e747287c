"""One rule for both stores (the SQLite database and the Zarr archive): a store holds ONE
horizontal grid and ONE depth convention.

Two grids are **the same** when (:func:`differences` is empty):

* the positions have the same layout (``regular``: 1-D longitude and latitude axes;
  ``curvilinear``: 2-D positions) and the same shape (columns x rows);
* every longitude and latitude agrees within a thousandth of the grid's smallest spacing
  between neighbouring nodes (at least 2e-5 degrees: a float32 longitude's rounding), compared
  as stored (a grid in 0..360 is not the same as that grid in -180..180: its columns are in
  another order);
* the levels have the same kind (``shared`` z-levels, or ``columns``: terrain-following
  s-levels, each column its own depths) and count, and the same top-level rule
  (``held_above``: the shallowest value held up to the surface or not);
* z-levels: every level depth agrees within 1 mm (plus 1e-6 of the depth);
* s-levels: the same s-coordinate description where both sides have it (stores written before
  it was recorded lack it): ``Vtransform``, ``hc``, ``s_rho`` and ``Cs_r`` (within 1e-6), and the
  bathymetry ``h`` by its minimum, maximum, mean and standard deviation (within 1 cm).

A file on another grid than the store's is refused naming both grids (:func:`check_ingest`),
unless the ingest replaces **every** snapshot the store holds (``--replace`` with files whose
times include all of the store's): the store then holds the new grid only. The files of one
ingest are on one grid too. Nothing is written when a file is refused.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import GridMismatchError

POSITION_FRACTION = 1e-3   # of the smallest spacing between neighbouring nodes
POSITION_FLOOR_DEG = 2e-5  # a float32 longitude's rounding
DEPTH_TOLERANCE_M = 1e-3
S_TOLERANCE = 1e-6
H_TOLERANCE_M = 1e-2


@dataclass(frozen=True)
class GridSignature:
    """What makes a store's grid: positions (1-D axes or 2-D), the level kind, count and
    depths (z-levels), the top-level rule, and the s-coordinate description (s-levels; None
    where unknown)."""

    lon: np.ndarray
    lat: np.ndarray
    levels: str                        # 'shared' (z-levels) or 'columns' (s-levels)
    n_levels: int
    depth: np.ndarray | None           # the z-levels' depths, m (None for s-levels)
    held_above: bool = True
    s_coordinate: dict | None = None   # Vtransform, hc, s_rho, Cs_r, h statistics

    @property
    def layout(self) -> str:
        """'regular' (1-D axes) or 'curvilinear' (2-D positions)."""
        return "curvilinear" if self.lon.ndim == 2 else "regular"

    @property
    def columns_rows(self) -> tuple[int, int]:
        """(columns, rows) of the horizontal grid."""
        if self.lon.ndim == 2:
            return int(self.lon.shape[1]), int(self.lon.shape[0])
        return int(self.lon.size), int(self.lat.size)

    def describe(self) -> str:
        """One phrase: layout, size, bounds, levels."""
        nx, ny = self.columns_rows
        where = (f"{self.layout} {nx} x {ny} (lon {_g(np.min(self.lon))}..{_g(np.max(self.lon))}"
                 f", lat {_g(np.min(self.lat))}..{_g(np.max(self.lat))})")
        if self.levels == "shared":
            d = self.depth if self.depth is not None else np.zeros(0)
            span = f" {_g(d.min())}..{_g(d.max())} m" if d.size else ""
            return f"{where}, {self.n_levels} z-level(s){span}"
        s = self.s_coordinate or {}
        extra = f" (Vtransform {s['Vtransform']}, hc {_g(s['hc'])} m)" if s else ""
        return f"{where}, {self.n_levels} s-level(s){extra}"


def _g(x: Any) -> str:
    return f"{float(x):.6g}"


def s_coordinate_of(f: Any) -> dict | None:
    """The s-coordinate description of a ROMS/CROCO file (None for a file on z-levels)."""
    if not hasattr(f, "vtransform"):
        return None
    h = np.asarray(f.h, dtype=np.float64)
    return {"Vtransform": int(f.vtransform), "hc": float(f.hc),
            "s_rho": [float(x) for x in np.asarray(f.s_rho).ravel()],
            "Cs_r": [float(x) for x in np.asarray(f.cs_r).ravel()],
            "h": {"min": float(np.nanmin(h)), "max": float(np.nanmax(h)),
                  "mean": float(np.nanmean(h)), "std": float(np.nanstd(h))}}


def file_signature(f: Any) -> GridSignature:
    """The grid of a validated file (a reader's CurrentFile, GridFile or ModelFile)."""
    depth = np.asarray(f.step_depth(0), dtype=np.float64)
    columns = depth.ndim == 3
    return GridSignature(lon=np.asarray(f.lon, dtype=np.float64),
                         lat=np.asarray(f.lat, dtype=np.float64),
                         levels="columns" if columns else "shared",
                         n_levels=int(depth.shape[0]), depth=None if columns else depth,
                         held_above=bool(getattr(f, "held_above", True)),
                         s_coordinate=s_coordinate_of(f))


def _spacing(lon: np.ndarray, lat: np.ndarray) -> float:
    """The smallest distance (degrees) between neighbouring nodes; 0 for one node."""
    steps = []
    if lon.ndim == 1:
        for a in (lon, lat):
            if a.size > 1:
                steps.append(np.abs(np.diff(a)))
    else:
        for axis in (0, 1):
            if lon.shape[axis] > 1:
                dlon = (np.diff(lon, axis=axis) + 180.0) % 360.0 - 180.0
                steps.append(np.hypot(dlon, np.diff(lat, axis=axis)).ravel())
    found = np.concatenate(steps) if steps else np.zeros(0)
    found = found[found > 0]
    return float(found.min()) if found.size else 0.0


def differences(a: GridSignature, b: GridSignature) -> list[str]:
    """What differs between two grids (empty when they are the same: module docstring)."""
    out: list[str] = []
    if a.layout != b.layout:
        out.append(f"{a.layout} against {b.layout} positions")
    elif a.columns_rows != b.columns_rows:
        out.append("{} x {} against {} x {} columns x rows".format(*a.columns_rows,
                                                                     *b.columns_rows))
    else:
        tol = max(POSITION_FRACTION * _spacing(b.lon, b.lat), POSITION_FLOOR_DEG)
        for name, x, y in (("longitudes", a.lon, b.lon), ("latitudes", a.lat, b.lat)):
            gap = float(np.max(np.abs(x - y))) if x.size else 0.0
            if not gap <= tol:
                out.append(f"{name} differ by up to {_g(gap)} deg (tolerance {_g(tol)})")
    if a.levels != b.levels:
        kind = {"shared": "z-levels", "columns": "s-levels"}
        out.append(f"{kind.get(a.levels, a.levels)} against {kind.get(b.levels, b.levels)}")
        return out
    if a.n_levels != b.n_levels:
        out.append(f"{a.n_levels} against {b.n_levels} levels")
    elif a.depth is not None and b.depth is not None:
        gap = float(np.max(np.abs(a.depth - b.depth))) if a.depth.size else 0.0
        if not gap <= DEPTH_TOLERANCE_M + 1e-6 * float(np.max(np.abs(b.depth))):
            out.append(f"level depths differ by up to {_g(gap)} m")
    if a.held_above != b.held_above:
        out.append("another top-level rule (held_above)")
    if a.s_coordinate and b.s_coordinate:
        out += _s_differences(a.s_coordinate, b.s_coordinate)
    return out


def _s_differences(a: dict, b: dict) -> list[str]:
    out = []
    if a["Vtransform"] != b["Vtransform"]:
        out.append(f"Vtransform {a['Vtransform']} against {b['Vtransform']}")
    if not abs(a["hc"] - b["hc"]) <= S_TOLERANCE * max(1.0, abs(b["hc"])):
        out.append(f"hc {_g(a['hc'])} against {_g(b['hc'])} m")
    for key in ("s_rho", "Cs_r"):
        x, y = np.asarray(a[key]), np.asarray(b[key])
        if x.shape != y.shape or not np.all(np.abs(x - y) <= S_TOLERANCE):
            out.append(f"another {key}")
    for stat in ("min", "max", "mean", "std"):
        x, y = a["h"][stat], b["h"][stat]
        if not abs(x - y) <= H_TOLERANCE_M + 1e-6 * abs(y):
            out.append(f"another bathymetry h (its {stat} {_g(x)} against {_g(y)} m)")
            break
    return out


def file_grids(files: Sequence[Any]) -> list[HeldGrid]:
    """The grid each validated file brings, with its times (for :func:`check_ingest`)."""
    return [HeldGrid(f.path, file_signature(f), tuple(f.times)) for f in files]


@dataclass(frozen=True)
class HeldGrid:
    """A grid a store holds (or a file brings): whose it is, the grid, and its times."""

    name: str
    grid: GridSignature
    times: tuple[str, ...]


def check_ingest(incoming: Sequence[HeldGrid], held: Sequence[HeldGrid], store: str,
                 replace: bool) -> bool:
    """Refuse (:class:`GridMismatchError`, naming both grids and what differs) a file on
    another grid than the other files of the ingest, or than the store's, unless the ingest
    replaces every snapshot the store holds. Returns whether the ingest changes the store's
    grid (every snapshot replaced by ones on another grid): then it must be written whole or
    not at all."""
    if not incoming:
        return False
    first = incoming[0]
    for f in incoming[1:]:
        found = differences(f.grid, first.grid)
        if found:
            raise GridMismatchError(
                f"{f.name}: not on the grid of {first.name}, given in the same ingest "
                f"({'; '.join(found)}): {f.name} is {f.grid.describe()}; {first.name} is "
                f"{first.grid.describe()}; one store holds one grid: ingest them into two "
                "stores and query both with --db A --db B")
    if not held:
        return False
    times = {t for f in incoming for t in f.times}
    held_times = {t for h in held for t in h.times}
    if replace and held_times <= times:
        return any(differences(first.grid, h.grid) for h in held)
    for h in held:
        found = differences(first.grid, h.grid)
        if found:
            raise GridMismatchError(
                f"{first.name}: not on the grid of {store} ({'; '.join(found)}): the file is "
                f"{first.grid.describe()}; {store} holds {h.grid.describe()} (from {h.name}, "
                f"{len(h.times)} snapshot(s)); one store holds one grid: ingest the file into "
                "another store and query both with --db A --db B, or replace every one of the "
                f"{len(held_times)} snapshot(s) of {store} (--replace with files holding all "
                "their times)")
    return False


def sqlite_grids(conn: sqlite3.Connection) -> list[HeldGrid]:
    """The grids an SQLite store holds: one per source file (the axes of its first snapshot;
    the s-coordinate description from the catalog where it was recorded). A database of
    schema 1 or 2 is read as regular z-levels, as the store reads it."""
    cols = {r[1] for r in conn.execute("PRAGMA table_info(snapshot)")}
    layout = "s.layout, s.levels, s.held_above" if "layout" in cols else \
        "'regular', 'shared', 1"
    # The depth blob only for z-levels: an s-level snapshot's is levels x rows x columns.
    rows = conn.execute(
        f"SELECT f.id, f.name, f.grid, s.n_depth, s.n_lat, s.n_lon, s.lon, s.lat, {layout}, "
        "(SELECT group_concat(time, ' ') FROM snapshot t WHERE t.source_id = f.id) "
        "FROM source_file f JOIN snapshot s ON s.id = "
        "(SELECT min(id) FROM snapshot WHERE source_id = f.id) ORDER BY f.id").fetchall()
    out = []
    for sid, name, grid_json, nz, ny, nx, lon_b, lat_b, positions, levels, held, times in rows:
        lon = np.frombuffer(lon_b, dtype="<f8").astype(np.float64)
        lat = np.frombuffer(lat_b, dtype="<f8").astype(np.float64)
        if positions == "curvilinear":
            lon, lat = lon.reshape(ny, nx), lat.reshape(ny, nx)
        depth = None
        if levels == "shared":
            blob = conn.execute("SELECT s.depth FROM snapshot s WHERE s.id = (SELECT min(id) "
                                "FROM snapshot WHERE source_id = ?)", (sid,)).fetchone()[0]
            depth = np.frombuffer(blob, dtype="<f8").astype(np.float64)
        try:
            s_coord = json.loads(grid_json).get("s_coordinate")
        except (TypeError, ValueError):
            s_coord = None
        out.append(HeldGrid(name, GridSignature(lon, lat, levels, int(nz), depth, bool(held),
                                                s_coord), tuple((times or "").split())))
    return out


def distinct(grids: Iterable[HeldGrid]) -> list[HeldGrid]:
    """The grids that differ from each other (the first of each kind)."""
    out: list[HeldGrid] = []
    for g in grids:
        if not any(not differences(g.grid, o.grid) for o in out):
            out.append(g)
    return out
