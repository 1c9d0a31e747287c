"""``ocean-current export-gz``: the current on a grid around a deployment point, written as the
CSV that gz-sim's EnvironmentPreload system loads, with the SDF it needs beside it.

gz-sim is not installable here and a file it reads wrongly fails silently there (holes and
unparsable numbers become 0), so the file follows the loader as its sources say (the gz-common,
gz-math and gz-sim files read for this, and what each rule comes from):

* gz-common ``io/src/CSVStreams.cc``: the Unix dialect (``,`` between fields, ``\\n`` at the end
  of a row, no space trimmed, ``\\r`` kept as text), so the header holds the names exactly,
  there is no blank line and every row ends in LF. ``io/include/gz/common/DataFrame.hh``: the
  first row is the header, the time and space columns are found by exact name
  (``std::find``), every other column is a data field named by its header text (what the
  Hydrodynamics plugin's ``lookup_current_x/y/z`` name). ``IOBase.hh``: a value is read by
  ``std::istream >> double``: ``nan`` and ``inf`` are not numbers there (read as 0).
* gz-math ``detail/AxisIndex.hh``: each axis is a ``std::map`` keyed by the exact double read,
  so an axis value is written with one text (the ``repr`` of one double, computed once per
  axis); ``VolumetricGridLookupField.hh``: the grid of one time is the tensor product of the
  axes, a missing node is a hole, read as the default 0, and a point outside any axis has no
  value. So every node is written, invalid ones with a stated value (``--fill``) and counted.
* gz-math ``TimeVaryingVolumetricGridLookupField.hh``: ``StepTo`` gives nothing when there is
  no next time slice, so one time is written once with ``<ignore_time>true</ignore_time>``
  (a range: slices at ``t`` = 0, step, ..., the last at the range's end; past it gz has no
  value). ``t`` is in simulation seconds from 0.
* gz-sim ``EnvironmentPreload.cc``: ``<dimensions>`` (``<time>``, ``<ignore_time>``, ``<space
  reference=... units=...>`` with ``<x>/<y>/<z>`` naming the columns); without
  ``units="degrees"`` a spherical file is read in radians; a relative ``<data>`` path is taken
  from the world file's folder. ``Util.cc`` ``getGridFieldCoordinates``: a spherical reference
  needs the world's ``<spherical_coordinates>`` (else "World has no spherical coordinates");
  positions go from the world frame (``LOCAL2``: the tangent plane turned by the heading, 0
  here) to the reference (``GLOBAL``: east, north, up; ``SPHERICAL``: latitude, longitude,
  altitude on WGS84). ``Hydrodynamics.cc``: ``lookup_current_x/y/z`` name the data columns of
  the world-frame current (m/s, ENU with heading 0).
"""

from __future__ import annotations

import argparse
import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from ..errors import InvalidQueryError

if TYPE_CHECKING:
    from ..source import CurrentSource

REFERENCES = ("global", "spherical")
FILLS = ("zero", "nearest")
DEFAULT_MAX_ROWS = 1_000_000  # gz-sim holds the whole file in memory (EnvironmentPreload)
TIME_COLUMN = "t"
SPACE_COLUMNS = {"global": ("x", "y", "z"), "spherical": ("latitude", "longitude", "altitude")}
CURRENT_COLUMNS = ("current_east", "current_north", "current_up")
M_PER_DEG = math.pi * 6371393.0 / 180.0  # the paper's sphere (geodesy.R_PAPER), metres a degree


def parse_reference(text: str) -> str:
    """A ``--reference`` name, refused in one line naming the known ones."""
    if text not in REFERENCES:
        raise InvalidQueryError(f"--reference {text!r} is not known: give "
                                f"{' or '.join(REFERENCES)} (EnvironmentPreload's <space "
                                "reference>; ecef is not written)")
    return text


def parse_fill(text: str) -> str:
    """A ``--fill`` name, refused in one line naming the known ones."""
    if text not in FILLS:
        raise InvalidQueryError(f"--fill {text!r} is not known: give {' or '.join(FILLS)}")
    return text


def positive(value: float | None, option: str, unit: str) -> float:
    """A step: finite and above 0 (a step of 0 makes no grid)."""
    if value is None or not (math.isfinite(value) and value > 0):
        raise InvalidQueryError(f"{option} must be a positive number of {unit} (got {value})")
    return float(value)


@dataclass(frozen=True)
class Box:
    """The export box: metres east and north of the origin, metres of depth (positive down)."""

    east0: float
    east1: float
    north0: float
    north1: float
    depth0: float
    depth1: float


def parse_box(text: str) -> Box:
    """``E0,E1,N0,N1,D0,D1`` (metres; each pair ascending, depths 0 or more)."""
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        values = []
    if len(values) != 6 or not all(math.isfinite(v) for v in values):
        raise InvalidQueryError(f"--box {text!r}: give six numbers E0,E1,N0,N1,D0,D1 (metres "
                                "east and north of the origin, metres of depth)")
    box = Box(*values)
    for name, lo, hi in (("E0 < E1", box.east0, box.east1), ("N0 < N1", box.north0, box.north1),
                         ("D0 < D1", box.depth0, box.depth1)):
        if not lo < hi:
            raise InvalidQueryError(f"--box {text}: {name} is needed (got {lo:g} and {hi:g})")
    if box.depth0 < 0:
        raise InvalidQueryError(f"--box {text}: depths are metres below the surface, 0 or more "
                                f"(got D0 = {box.depth0:g})")
    return box


def nodes(start: float, end: float, step: float) -> int:
    """How many nodes :func:`axis` puts from ``start`` to ``end``."""
    return max(int(math.ceil((end - start) / step - 1e-9)), 1) + 1


def axis(start: float, end: float, step: float) -> np.ndarray:
    """Nodes from ``start`` to ``end`` inclusive, as few as keep the spacing at most ``step``
    (evenly spaced: the box's ends are nodes)."""
    n = nodes(start, end, step)
    return np.array([start + k * (end - start) / (n - 1) for k in range(n)])


def check_rows(n_times: int, shape: tuple[int, int, int], max_rows: int) -> int:
    """The rows of an export, refused beyond ``max_rows`` before anything is made."""
    rows = n_times * shape[0] * shape[1] * shape[2]
    if rows > max_rows:
        nz, ny, nx = shape
        raise InvalidQueryError(
            f"the export would be {rows} rows ({n_times} time(s) x {nz} x {ny} x {nx} nodes), "
            f"over --max-rows {max_rows} (gz-sim holds the whole file in memory): a larger "
            "--step-m/--step-z-m, a smaller --box or fewer times")
    return rows


def texts(values: np.ndarray) -> list[str]:
    """Each axis value's one text: the shortest that reads back as the same double."""
    return [repr(float(v)) for v in values]


@dataclass
class Grid:
    """The nodes written: the axes of the CSV's space columns (in their order) and where each
    node is, as (levels, rows, columns) = (z, north, east) arrays for the field's query."""

    reference: str
    columns: tuple[np.ndarray, np.ndarray, np.ndarray]  # the x, y, z columns' axes
    lat: np.ndarray  # (north, east) degrees
    lon: np.ndarray
    depth: np.ndarray  # (levels,) metres, positive down
    spacing_m: tuple[float, float, float]  # (z, north, east) node spacing, metres

    @property
    def shape(self) -> tuple[int, int, int]:
        """(levels, north, east)."""
        return self.depth.size, self.lat.shape[0], self.lat.shape[1]


def plan_grid(box: Box, origin: tuple[float, float], step_m: float, step_z_m: float,
              reference: str, geodesy: str, n_times: int = 1,
              max_rows: int = DEFAULT_MAX_ROWS) -> Grid:
    """The export's nodes: ``global`` on east/north metres from the origin (each node placed by
    ``geodesy``, as the node places a vehicle's offset); ``spherical`` on latitude/longitude
    degrees spanning the box (the steps converted at the origin's latitude). Refused, before
    any array is made, when ``n_times`` slices of it would be over ``max_rows``."""
    from ..geodesy import offset_to_geographic

    lat0, lon0 = origin
    nz = nodes(-box.depth1, -box.depth0, step_z_m)
    if reference == "global":
        check_rows(n_times, (nz, nodes(box.north0, box.north1, step_m),
                             nodes(box.east0, box.east1, step_m)), max_rows)
    altitude = axis(-box.depth1, -box.depth0, step_z_m)  # z up: negative under water
    depth = -altitude
    if reference == "global":
        east = axis(box.east0, box.east1, step_m)
        north = axis(box.north0, box.north1, step_m)
        e, n = np.meshgrid(east, north)
        lat, lon = offset_to_geographic(lat0, lon0, e, n, geodesy)
        spacing = (_step(altitude), _step(north), _step(east))
        return Grid(reference, (east, north, altitude), np.asarray(lat), np.asarray(lon),
                    depth, spacing)
    corners_e = np.array([box.east0, box.east1, box.east0, box.east1])
    corners_n = np.array([box.north0, box.north0, box.north1, box.north1])
    clat, clon = offset_to_geographic(lat0, lon0, corners_e, corners_n, geodesy)
    clon = lon0 + (np.asarray(clon) - lon0 + 180.0) % 360.0 - 180.0  # unwrapped about lon0
    dlat = step_m / M_PER_DEG
    dlon = step_m / (M_PER_DEG * math.cos(math.radians(lat0)))
    check_rows(n_times, (nz, nodes(float(np.min(clat)), float(np.max(clat)), dlat),
                         nodes(float(np.min(clon)), float(np.max(clon)), dlon)), max_rows)
    lats = axis(float(np.min(clat)), float(np.max(clat)), dlat)
    lons = axis(float(np.min(clon)), float(np.max(clon)), dlon)
    if lons[0] < -180.0 or lons[-1] >= 180.0:
        raise InvalidQueryError(f"--box crosses the antimeridian (longitudes {lons[0]:.6g} .. "
                                f"{lons[-1]:.6g}): a spherical export's longitude axis must "
                                "ascend within -180 .. 180; use --reference global")
    lat, lon = np.meshgrid(lats, lons, indexing="ij")
    spacing = (_step(altitude), _step(lats) * M_PER_DEG,
               _step(lons) * M_PER_DEG * math.cos(math.radians(lat0)))
    return Grid(reference, (lats, lons, altitude), lat, lon, depth, spacing)


def _step(values: np.ndarray) -> float:
    return float(values[1] - values[0]) if values.size > 1 else 0.0


def slice_times(source: CurrentSource, time: str | None, end: str | None, step_s: float | None,
                time_interpolation: str | None, max_rows: int = DEFAULT_MAX_ROWS
                ) -> tuple[list[float], list[str], str]:
    """The slices' ``t`` (seconds from 0), the instants they read and the time interpolation:
    one time (``--time``), or ``--time`` .. ``--end`` every ``--time-step-s`` (linear); the
    instants inside the snapshots' times."""
    from ..times import epoch_seconds, iso_from_epoch, resolve_instant

    if (end is None) != (step_s is None):
        raise InvalidQueryError("a time range needs both --end and --time-step-s (one time: "
                                "leave both out)")
    times = source.times()
    if end is None:
        mode = time_interpolation or "none"
        instant = source.resolve_time(time) if mode == "none" else \
            resolve_instant(times, time)
        return [0.0], [instant], mode
    if time_interpolation == "none":
        raise InvalidQueryError("a time range blends the snapshots around each instant: "
                                "--time-interpolation linear (or leave it out)")
    step = positive(step_s, "--time-step-s", "seconds")
    if step != int(step):
        raise InvalidQueryError(f"--time-step-s must be a whole number of seconds (got {step_s})")
    start = epoch_seconds(resolve_instant(times, time))
    stop = epoch_seconds(resolve_instant(times, end))
    if not stop > start:
        raise InvalidQueryError(f"--end {end} must be after --time ({iso_from_epoch(start)})")
    last = epoch_seconds(times[-1])
    if stop > last:
        raise InvalidQueryError(f"--end {end} is after the last snapshot ({times[-1]}) of "
                                f"{source.name}: give an end within the data")
    span = stop - start
    n = int(math.floor(span / step + 1e-9)) + 1
    if n > max_rows:
        raise InvalidQueryError(f"the export would be over --max-rows {max_rows}: {n} time "
                                "slices alone (a larger --time-step-s)")
    ts = [k * step for k in range(n)]
    if ts[-1] < span:
        ts.append(span)  # the last slice at the range's end (a shorter last step)
    return ts, [iso_from_epoch(start + t) for t in ts], "linear"


def check_inside(grid: Grid, source: CurrentSource, time: str, what: str) -> None:
    """Refuse, in one line, a box that reaches beyond the data's grid (horizontally, or below
    its deepest level)."""
    from .positions import labelled

    axes = source.grid(time)
    south, north, west, east = axes.bounds
    lat, lon = grid.lat, grid.lon
    span = east - west
    inside_lon = np.ones(lon.shape, bool) if span >= 359.0 else \
        ((lon - west) % 360.0) <= span + 1e-9
    deepest = float(np.nanmax(axes.depth))
    problems = []
    if lat.min() < south - 1e-9 or lat.max() > north + 1e-9:
        problems.append(f"latitudes {labelled(f'{lat.min():.6g}', 'lat')} .. "
                        f"{labelled(f'{lat.max():.6g}', 'lat')}")
    if not inside_lon.all():
        problems.append(f"longitudes {labelled(f'{lon.min():.6g}', 'lon')} .. "
                        f"{labelled(f'{lon.max():.6g}', 'lon')}")
    if grid.depth.max() > deepest + 1e-9:
        problems.append(f"depth {grid.depth.max():g} m")
    if problems:
        raise InvalidQueryError(
            f"--box reaches {' and '.join(problems)}, outside the data of {what} "
            f"({labelled(f'{south:g}', 'lat')} .. {labelled(f'{north:g}', 'lat')}, "
            f"{labelled(f'{west:g}', 'lon')} .. {labelled(f'{east:g}', 'lon')}, 0 .. "
            f"{deepest:g} m): give a box inside it")


def fill_nearest(u: np.ndarray, v: np.ndarray, invalid: np.ndarray,
                 spacing_m: tuple[float, float, float]) -> None:
    """Invalid nodes of one slice (levels, north, east) take the values of the nearest valid
    node of the grid, by distance in metres (in place)."""
    from scipy.ndimage import distance_transform_edt

    sampling = [s if s > 0 else 1.0 for s in spacing_m]
    index = distance_transform_edt(invalid, sampling=sampling, return_distances=False,
                                   return_indices=True)
    u[invalid] = u[tuple(i[invalid] for i in index)]
    v[invalid] = v[tuple(i[invalid] for i in index)]


@dataclass
class Export:
    """What was written and counted."""

    grid: Grid
    ts: list[float]
    instants: list[str]
    rows: int
    invalid: int
    csv_bytes: int
    fill: str


def current_values(db: CurrentSource, grid: Grid, instants: list[str], mode: str, method: str,
                   fill: str) -> tuple[np.ndarray, np.ndarray, int]:
    """(u, v) at every node of every slice, shaped (times, levels, north, east), with invalid
    nodes filled, and how many there were: one batch query a slice."""
    from ..entry import open_field

    nz, ny, nx = grid.shape
    lat = np.broadcast_to(grid.lat, (nz, ny, nx)).ravel()
    lon = np.broadcast_to(grid.lon, (nz, ny, nx)).ravel()
    depth = np.broadcast_to(grid.depth[:, None, None], (nz, ny, nx)).ravel()
    us = np.empty((len(instants), nz, ny, nx))
    vs = np.empty_like(us)
    invalid = 0
    for k, instant in enumerate(instants):
        with open_field(db, instant, time_interpolation=mode, method=method) as field:
            u, v = field.velocity(lat, lon, depth)
        u = np.asarray(u, dtype=np.float64).reshape(nz, ny, nx)
        v = np.asarray(v, dtype=np.float64).reshape(nz, ny, nx)
        bad = ~(np.isfinite(u) & np.isfinite(v))
        count = int(bad.sum())
        if count == bad.size:
            raise InvalidQueryError(f"every node of the box is invalid at {instant} (land or "
                                    "below the seabed): there is no current to export there")
        if count:
            if fill == "zero":
                u[bad] = 0.0
                v[bad] = 0.0
            else:
                fill_nearest(u, v, bad, grid.spacing_m)
        invalid += count
        us[k], vs[k] = u, v
    return us, vs, invalid


def write_csv(path: str, grid: Grid, ts: list[float], u: np.ndarray, v: np.ndarray) -> int:
    """The CSV (header, then one row a node: t, the space columns, the current; LF ends)."""
    nz, ny, nx = grid.shape
    x_col, y_col, z_col = (texts(a) for a in grid.columns)
    if grid.reference == "global":  # x east, y north
        space = [[f"{x_col[i]},{y_col[j]},{z_col[k]}" for j in range(ny) for i in range(nx)]
                 for k in range(nz)]
    else:  # x latitude (north), y longitude (east)
        space = [[f"{x_col[j]},{y_col[i]},{z_col[k]}" for j in range(ny) for i in range(nx)]
                 for k in range(nz)]
    header = ",".join((TIME_COLUMN, *SPACE_COLUMNS[grid.reference], *CURRENT_COLUMNS))
    with open(path, "w", encoding="ascii", newline="\n") as f:
        f.write(header + "\n")
        for n, t in enumerate(ts):
            t_text = repr(float(t))
            for k in range(nz):
                us = map(repr, u[n, k].ravel().tolist())
                vs = map(repr, v[n, k].ravel().tolist())
                f.write("".join(f"{t_text},{s},{a},{b},0.0\n"
                                for s, a, b in zip(space[k], us, vs)))
    return os.path.getsize(path)


def sdf_text(csv_name: str, grid: Grid, origin: tuple[float, float], one_time: bool) -> str:
    """The SDF beside the CSV: the world's ``<spherical_coordinates>`` at the origin, the
    EnvironmentPreload plugin reading the CSV, and a vehicle's Hydrodynamics plugin looking the
    current up in it."""
    x, y, z = SPACE_COLUMNS[grid.reference]
    units = ' units="degrees"' if grid.reference == "spherical" else ""
    ignore = "\n        <ignore_time>true</ignore_time>" if one_time else ""
    cx, cy, cz = CURRENT_COLUMNS
    return f"""<?xml version="1.0" ?>
<!-- Written by ocean-current export-gz beside {escape(csv_name)}. Merge into your world:
     <spherical_coordinates> and the EnvironmentPreload plugin into <world> (a relative <data>
     is read from the world file's folder), the Hydrodynamics plugin into each vehicle's
     <model> (its <link_name> is your vehicle's). -->
<sdf version="1.9">
  <world name="ocean_current">
    <spherical_coordinates>
      <surface_model>EARTH_WGS84</surface_model>
      <world_frame_orientation>ENU</world_frame_orientation>
      <latitude_deg>{origin[0]!r}</latitude_deg>
      <longitude_deg>{origin[1]!r}</longitude_deg>
      <elevation>0</elevation>
      <heading_deg>0</heading_deg>
    </spherical_coordinates>
    <plugin filename="gz-sim-environment-preload-system"
            name="gz::sim::systems::EnvironmentPreload">
      <data>{escape(csv_name)}</data>
      <dimensions>{ignore}
        <time>{TIME_COLUMN}</time>
        <space reference={quoteattr(grid.reference)}{units}>
          <x>{x}</x>
          <y>{y}</y>
          <z>{z}</z>
        </space>
      </dimensions>
    </plugin>
    <model name="vehicle">
      <link name="base_link"/>
      <plugin filename="gz-sim-hydrodynamics-system"
              name="gz::sim::systems::Hydrodynamics">
        <link_name>base_link</link_name>
        <lookup_current_x>{cx}</lookup_current_x>
        <lookup_current_y>{cy}</lookup_current_y>
        <lookup_current_z>{cz}</lookup_current_z>
      </plugin>
    </model>
  </world>
</sdf>
"""


def sdf_path(csv_path: str) -> str:
    """The SDF's file name: the CSV's with ``.sdf`` for ``.csv``."""
    base, ext = os.path.splitext(csv_path)
    return (base if ext.lower() == ".csv" else csv_path) + ".sdf"


def run(a: argparse.Namespace) -> Export:
    """Check everything, compute every value, then write the CSV and the SDF (each written
    aside and renamed: a refusal or an error leaves ``--out`` as it was)."""
    from ..interpolation import parse_method
    from ..sources import open_source
    from .outputs import staged_file

    if not a.out.lower().endswith(".csv"):
        raise InvalidQueryError(f"--out {a.out!r}: give a .csv file name (the .sdf is written "
                                "beside it)")
    if a.origin_lat is None or a.origin_lon is None:
        raise InvalidQueryError("give --origin-lat and --origin-lon (the world's origin)")
    box = parse_box(a.box)
    step_m = positive(a.step_m, "--step-m", "metres")
    step_z = positive(a.step_z_m if a.step_z_m is not None else a.step_m, "--step-z-m",
                      "metres")
    max_rows = a.max_rows
    if max_rows < 1:
        raise InvalidQueryError(f"--max-rows must be at least 1 (got {max_rows})")
    method = parse_method(a.method)
    with open_source(a.db) as db:
        ts, instants, mode = slice_times(db, a.time, a.end, a.time_step_s,
                                         a.time_interpolation, max_rows)
        grid = plan_grid(box, (a.origin_lat, a.origin_lon), step_m, step_z, a.reference,
                         a.geodesy, len(ts), max_rows)
        rows = check_rows(len(ts), grid.shape, max_rows)
        check_inside(grid, db, db.resolve_time(None), a.db)  # one grid a store
        u, v, invalid = current_values(db, grid, instants, mode, method, a.fill)
    folder = os.path.dirname(os.path.abspath(a.out))
    try:  # made only now, once everything is known: a refusal leaves nothing behind
        os.makedirs(folder, exist_ok=True)
    except OSError as exc:
        raise InvalidQueryError(f"--out {a.out}: cannot make {folder} ({exc.strerror})") \
            from None
    with staged_file(a.out, "--out") as csv_tmp, \
            staged_file(sdf_path(a.out), "--out") as sdf_tmp:
        size = write_csv(csv_tmp, grid, ts, u, v)
        with open(sdf_tmp, "w", encoding="utf-8", newline="\n") as f:
            f.write(sdf_text(os.path.basename(a.out), grid, (a.origin_lat, a.origin_lon),
                             len(ts) == 1))
    return Export(grid, ts, instants, rows, invalid, size, a.fill)


def _axis_line(name: str, values: np.ndarray, unit: str) -> str:
    step = f" step {_step(values):.6g} {unit}" if values.size > 1 else ""
    return f"{name} {values[0]:.9g} .. {values[-1]:.9g} {unit}{step} ({values.size})"


def cmd_export_gz(a: argparse.Namespace) -> int:
    """The command: run, then say what was written."""
    e = run(a)
    g = e.grid
    nz, ny, nx = g.shape
    x, y, z = SPACE_COLUMNS[g.reference]
    units = ("m", "m", "m") if g.reference == "global" else ("deg", "deg", "m")
    times = f"{len(e.ts)} time{'s' if len(e.ts) > 1 else ''}"
    print(f"wrote {a.out}: {e.rows} rows ({times} x {nz} {z} x {g.columns[1].size} {y} x "
          f"{g.columns[0].size} {x}), {e.csv_bytes} bytes")
    print("axes: " + "; ".join(_axis_line(n, c, unit) for n, c, unit in
                               zip((x, y, z), g.columns, units)))
    if len(e.ts) == 1:
        print(f"time: {e.instants[0]} as t = 0 s, held (<ignore_time>true</ignore_time>)")
    else:
        print(f"time: {e.instants[0]} .. {e.instants[-1]} as t = 0 .. {e.ts[-1]:.10g} s, "
              f"{len(e.ts)} slices")
    how = "0 (--fill zero)" if e.fill == "zero" else "the nearest water value (--fill nearest)"
    print(f"invalid nodes (land or below the seabed): {e.invalid} of {e.rows}, written as {how}")
    print(f"wrote {sdf_path(a.out)}: <spherical_coordinates> at {a.origin_lat!r}, "
          f"{a.origin_lon!r}; EnvironmentPreload <space reference=\"{g.reference}\">; "
          f"Hydrodynamics lookup_current_x/y/z = {', '.join(CURRENT_COLUMNS)}")
    return 0


__all__ = ["CURRENT_COLUMNS", "DEFAULT_MAX_ROWS", "FILLS", "REFERENCES", "SPACE_COLUMNS",
           "Box", "Export", "Grid", "check_rows", "cmd_export_gz", "parse_box", "parse_fill",
           "parse_reference", "plan_grid", "run", "sdf_path", "sdf_text", "slice_times",
           "write_csv"]
