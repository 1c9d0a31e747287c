"""NetCDF readers: gridded u/v files as users download them, turned into plain arrays.

A file is opened once, its layout is worked out and validated (variables, units, axes, times)
before any data is read, and then each time step is read on demand as ``(u, v)`` arrays of shape
``(depth, lat, lon)`` in m/s, ascending axes, NaN where a cell is invalid (fill value, NaN,
land, below the seabed). Nothing here knows about the database.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
from collections.abc import Sequence
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, field
from typing import Any

import cftime
import netCDF4
import numpy as np

from ..errors import InputFileError, TimeSelectionError
from ..times import iso, parse_iso
from .classic import check_length

EAST_STANDARD_NAMES = ("eastward_sea_water_velocity",)
NORTH_STANDARD_NAMES = ("northward_sea_water_velocity",)
# Components along a model grid's own axes (CF x_/y_ names, and the ROMS/CROCO conventions
# "sea_water_x_velocity_at_u_location"): they are not east/north until rotated, which this
# reader does not do, so they are refused by name.
GRID_RELATIVE_PREFIXES = ("x_sea_water_velocity", "y_sea_water_velocity", "sea_water_x_velocity",
                          "sea_water_y_velocity")
# Product names: CORA (NMDC) u/v, HYCOM water_u/water_v (older files: u/v), CMEMS/GLORYS uo/vo.
EAST_NAMES = ("u", "water_u", "uo", "U", "UO")
NORTH_NAMES = ("v", "water_v", "vo", "V", "VO")

LON_NAMES = ("lon", "longitude", "Longitude", "LONGITUDE", "nav_lon", "x_lon")
LAT_NAMES = ("lat", "latitude", "Latitude", "LATITUDE", "nav_lat", "y_lat")
DEPTH_NAMES = ("depth", "Depth", "DEPTH", "lev", "level", "deptht", "depthu", "z", "Z")
TIME_NAMES = ("time", "Time", "TIME", "MT", "t", "time_counter")

# CF's spellings of degrees east/north (CF 1.11, sections 4.1 and 4.2), compared as written
# except for case. Nothing else makes an axis a longitude or latitude in degrees.
LON_UNITS = {"degrees_east", "degree_east", "degree_e", "degrees_e", "degreee", "degreese"}
LAT_UNITS = {"degrees_north", "degree_north", "degree_n", "degrees_n", "degreen", "degreesn"}
PROJECTED_STANDARD_NAMES = ("projection_x_coordinate", "projection_y_coordinate",
                            "projection_x_angular_coordinate", "projection_y_angular_coordinate")
ROTATED_STANDARD_NAMES = ("grid_longitude", "grid_latitude")
SUPPORTED = "only regular longitude/latitude grids with eastward/northward components are " \
    "supported"
DEPTH_UNITS = {"m", "meter", "meters", "metre", "metres"}

# Velocity units accepted, to the factor that turns them into m/s. Anything else is refused.
VELOCITY_UNITS = {
    "m s-1": 1.0, "m/s": 1.0, "m.s-1": 1.0, "m s^-1": 1.0, "m s**-1": 1.0, "ms-1": 1.0,
    "m sec-1": 1.0, "m/sec": 1.0, "meter/second": 1.0, "meters/second": 1.0,
    "metre/second": 1.0, "metres/second": 1.0, "meter second-1": 1.0,
    "meters per second": 1.0, "metres per second": 1.0,
    "cm s-1": 0.01, "cm/s": 0.01, "cm.s-1": 0.01, "cm s^-1": 0.01, "cm s**-1": 0.01,
    "cm sec-1": 0.01, "cm/sec": 0.01, "centimeter/second": 0.01, "centimeters/second": 0.01,
    "centimetre/second": 0.01, "centimetres/second": 0.01, "centimeters per second": 0.01,
    "mm s-1": 0.001, "mm/s": 0.001, "mm/sec": 0.001,
}


# A value above this (m/s) is not an ocean current (the fastest tidal races run at ~ 10 m/s):
# a file holding one is refused, not served (an undeclared fill value, or wrong units).
MAX_SPEED_M_S = 100.0


def velocity_factor(units: str, where: str) -> float:
    """The factor that turns ``units`` into m/s; an unknown unit is an error, never a guess."""
    key = " ".join(units.strip().lower().split())
    if key not in VELOCITY_UNITS:
        raise InputFileError(f"{where}: unknown velocity unit {units!r} (known, case and "
                             f"spacing aside: {known_velocity_units()}; or give --units)")
    return VELOCITY_UNITS[key]


def known_velocity_units() -> str:
    """Every spelling :data:`VELOCITY_UNITS` accepts, grouped by its factor to m/s."""
    groups: dict[float, list[str]] = {}
    for name, factor in VELOCITY_UNITS.items():
        groups.setdefault(factor, []).append(name)
    return "; ".join(f"{', '.join(names)} (x {factor:g} to m/s)"
                     for factor, names in sorted(groups.items(), reverse=True))


def sha256_of(path: str) -> str:
    """Hex SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


@dataclass
class AxisInfo:
    """One axis of the velocity variables: its source variable and how it maps to the output."""

    role: str  # "lon", "lat", "depth", "time"
    dim: str
    variable: str | None
    values: np.ndarray  # ascending, in output units (degrees, metres, ...)
    flip: bool = False
    units: str = ""


@dataclass
class OpenFile:
    """What every validated file shares: its name, components, horizontal positions, times and
    attributes, synthetic flag and digest, and closing it (the subclasses' fields follow)."""

    path: str
    u_name: str
    v_name: str
    u_units: str
    v_units: str
    lon: np.ndarray
    lat: np.ndarray
    times: list[str]
    attributes: dict[str, str]
    size_bytes: int
    _ds: netCDF4.Dataset = field(repr=False)

    @property
    def name(self) -> str:
        """The file's base name."""
        return os.path.basename(self.path)

    @property
    def synthetic(self) -> bool:
        """Whether the file says (global attribute ``synthetic``) that its data are synthetic."""
        return str(self.attributes.get("synthetic", "")).lower() in ("true", "1", "yes")

    def sha256(self) -> str:
        """Hex SHA-256 of the file's bytes."""
        return sha256_of(self.path)

    def close(self) -> None:
        """Close the NetCDF file (errors on close are ignored: it was only read)."""
        try:
            self._ds.close()
        except (RuntimeError, OSError):
            pass

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass
class CurrentFile(OpenFile):
    """A validated gridded current file; ``read_step(i)`` gives the data of time step ``i``."""

    depth: np.ndarray
    axes: dict[str, AxisInfo]
    _u_factor: float = 1.0
    _v_factor: float = 1.0
    _dims: tuple[str, ...] = ()

    def grid_description(self) -> dict:
        """JSON-able summary of the grid axes, for the catalog."""
        def ax(a: np.ndarray) -> dict:
            return {"n": int(a.size), "min": float(a.min()), "max": float(a.max())}
        return {
            "lon": ax(self.lon), "lat": ax(self.lat), "depth": ax(self.depth),
            "depth_levels": [float(x) for x in self.depth],
            "axis_variables": {k: v.variable for k, v in self.axes.items()},
        }

    def step_depth(self, index: int) -> np.ndarray:
        """The depth levels (shared by every column and time step)."""
        return self.depth

    def read_step(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Velocities of step ``index``: ``(u, v)``, shape (depth, lat, lon), m/s, NaN invalid."""
        try:
            u = self._read_var(self.u_name, index) * self._u_factor
            v = self._read_var(self.v_name, index) * self._v_factor
        except InputFileError:
            raise
        except (OSError, RuntimeError, ValueError, IndexError) as exc:
            raise InputFileError(f"{self.path}: cannot read the velocity data ({exc})") from None
        invalid = ~(np.isfinite(u) & np.isfinite(v))
        u[invalid] = np.nan
        v[invalid] = np.nan
        for name, a in ((self.u_name, u), (self.v_name, v)):
            fast = np.abs(a) > MAX_SPEED_M_S
            if fast.any():
                raise InputFileError(
                    f"{self.path}: {int(fast.sum())} value(s) of {name!r} in time step {index} "
                    f"exceed {MAX_SPEED_M_S:g} m/s (up to {float(np.nanmax(np.abs(a))):.6g} "
                    "m/s): not a current; an undeclared fill value? (declare it as "
                    "_FillValue or missing_value)")
        return u, v

    def _read_var(self, name: str, index: int) -> np.ndarray:
        var = self._ds.variables[name]
        var.set_auto_maskandscale(True)
        sel: list[object] = []
        for dim in self._dims:
            role = next((r for r, a in self.axes.items() if a.dim == dim), None)
            sel.append(index if role == "time" else (slice(None) if role else 0))
        raw = var[tuple(sel)]
        data = np.ma.filled(np.ma.asarray(raw).astype(np.float64), np.nan)
        kept = [d for d in self._dims
                if any(a.dim == d for r, a in self.axes.items() if r != "time")]
        order = [kept.index(self.axes[r].dim) for r in ("depth", "lat", "lon")]
        data = np.transpose(data, order)
        for i, role in enumerate(("depth", "lat", "lon")):
            if self.axes[role].flip:
                data = np.flip(data, axis=i)
        return np.ascontiguousarray(data)


def _attr(var: netCDF4.Variable, name: str, default: str = "") -> str:
    try:
        value = var.getncattr(name)
    except AttributeError:
        return default
    return str(value)


def _find_velocity(ds: netCDF4.Dataset, path: str, explicit: str | None,
                   std_names: tuple[str, ...], names: tuple[str, ...], what: str,
                   option: str) -> str:
    if explicit:
        if explicit not in ds.variables:
            raise InputFileError(f"{path}: {option} {explicit!r}: no such variable "
                                 f"(variables: {', '.join(ds.variables)})")
        return explicit
    for std in std_names:
        found = [n for n, v in ds.variables.items() if _attr(v, "standard_name") == std]
        if len(found) == 1:
            return found[0]
        if len(found) > 1:
            deep = [n for n in found if ds.variables[n].ndim >= 3]
            if len(deep) == 1:
                return deep[0]
            raise InputFileError(f"{path}: several {what} variables with standard_name {std!r}: "
                                 f"{', '.join(found)}; choose one with {option} NAME")
    for n in names:
        if n in ds.variables and ds.variables[n].ndim >= 2:
            return n
    raise InputFileError(
        f"{path}: no {what} velocity component (no variable with standard_name "
        f"{' or '.join(std_names)}, nor one named {'/'.join(names)}); map it with {option} NAME")


C_GRID_DIMS = ("xi_u", "eta_u", "xi_v", "eta_v", "xi_rho", "eta_rho")


def _check_components(ds: netCDF4.Dataset, path: str, u_name: str, v_name: str) -> None:
    """Refuse what would be read as east/north but is not: one variable for both components,
    components swapped against their standard names, grid-relative components, a C-grid, a
    projected or rotated grid mapping."""
    if u_name == v_name:
        raise InputFileError(f"{path}: {u_name!r} is given as both the eastward and the "
                             "northward component; name two different variables")
    for name, other, option in ((u_name, NORTH_STANDARD_NAMES, "--u-var"),
                                (v_name, EAST_STANDARD_NAMES, "--v-var")):
        var = ds.variables[name]
        staggered = [d for d in var.dimensions if d in C_GRID_DIMS]
        if staggered:
            raise InputFileError(f"{path}: {name!r} is on the dimensions {var.dimensions}: a "
                                 "ROMS/CROCO staggered C-grid (curvilinear, grid-relative "
                                 f"components); {SUPPORTED}")
        std = _attr(var, "standard_name").strip().lower()
        if std in other:
            raise InputFileError(f"{path}: {option} {name!r} has standard_name {std!r}, the "
                                 "other component; are --u-var and --v-var swapped?")
        if std.startswith(GRID_RELATIVE_PREFIXES):
            raise InputFileError(f"{path}: {name!r} has standard_name {std!r}: a component "
                                 "along the model grid's axes (grid-relative), not "
                                 f"eastward/northward; {SUPPORTED}")
        mapping = _attr(var, "grid_mapping").strip()
        if mapping:
            key = mapping.split(":")[0].split()[0]
            gm = ds.variables.get(key)
            kind = _attr(gm, "grid_mapping_name").strip().lower() if gm is not None else ""
            if gm is None:
                raise InputFileError(f"{path}: {name!r} names grid_mapping {mapping!r}, but the "
                                     "file has no such variable")
            if kind == "rotated_latitude_longitude":
                raise InputFileError(f"{path}: {name!r} is on a rotated-pole grid (grid_mapping "
                                     f"{key!r}: rotated_latitude_longitude); {SUPPORTED}")
            if kind != "latitude_longitude":
                raise InputFileError(f"{path}: {name!r} is on a projected grid (grid_mapping "
                                     f"{key!r}: {kind or 'no grid_mapping_name'}); {SUPPORTED}")


def _classify(ds: netCDF4.Dataset, name: str) -> str | None:
    """Which axis a coordinate variable claims to be, from its standard_name, axis, units,
    positive and name. Claiming is not being: a horizontal axis is then checked to be in
    degrees (:func:`_check_degrees`)."""
    var = ds.variables[name]
    std = _attr(var, "standard_name").lower()
    axis = _attr(var, "axis").upper()
    units = _attr(var, "units").strip().lower()
    if std in ("longitude", "grid_longitude", "projection_x_coordinate") or axis == "X" \
            or units in LON_UNITS:
        return "lon"
    if std in ("latitude", "grid_latitude", "projection_y_coordinate") or axis == "Y" \
            or units in LAT_UNITS:
        return "lat"
    if std == "time" or axis == "T" or " since " in units:
        return "time"
    if std in ("depth", "depth_below_geoid") or axis == "Z" or _attr(var, "positive"):
        return "depth"
    for role, names in (("lon", LON_NAMES), ("lat", LAT_NAMES), ("depth", DEPTH_NAMES),
                        ("time", TIME_NAMES)):
        if name in names:
            return role
    return None


def _check_degrees(ds: netCDF4.Dataset, path: str, name: str, role: str) -> None:
    """A longitude/latitude axis must say it is in degrees: CF's units, or no units and the
    standard_name ``longitude``/``latitude``. Projected and rotated-pole axes are refused."""
    var = ds.variables[name]
    std = _attr(var, "standard_name").strip().lower()
    units = _attr(var, "units").strip()
    word = "longitude" if role == "lon" else "latitude"
    if std in ROTATED_STANDARD_NAMES:
        raise InputFileError(f"{path}: axis {name!r} has standard_name {std!r}: a rotated-pole "
                             f"grid; {SUPPORTED}")
    if std in PROJECTED_STANDARD_NAMES:
        raise InputFileError(f"{path}: axis {name!r} has standard_name {std!r}: projected "
                             f"coordinates (units {units or 'none'}), not degrees; {SUPPORTED}")
    own, other = (LON_UNITS, LAT_UNITS) if role == "lon" else (LAT_UNITS, LON_UNITS)
    key = units.lower()
    if key in own:
        return
    expected = "degrees_east" if role == "lon" else "degrees_north"
    if key in other:
        raise InputFileError(f"{path}: {name!r} is taken as the {word} axis but its units "
                             f"{units!r} say it is the other horizontal axis")
    if not key:
        if std == word:
            return
        raise InputFileError(f"{path}: {word} axis {name!r} has no units and no standard_name "
                             f"{word!r}: cannot tell it is in degrees (CF: units {expected!r})")
    raise InputFileError(f"{path}: {word} axis {name!r} has units {units!r}, not degrees "
                         f"(CF: {expected!r}); projected or other coordinates: {SUPPORTED}")


def _varies_along(ds: netCDF4.Dataset, path: str, name: str) -> str:
    """The one dimension a 2-D coordinate varies along; both: a curvilinear grid (refused)."""
    var = ds.variables[name]
    a = np.ma.filled(np.ma.asarray(var[:]).astype(np.float64), np.nan)
    along = [var.dimensions[ax] for ax in (0, 1)
             if not np.allclose(a, np.take(a, [0], axis=ax), atol=1e-6)]
    if len(along) != 1:
        raise InputFileError(f"{path}: {name!r} is a 2-D coordinate that varies along "
                             f"{len(along)} dimensions {var.dimensions}: a curvilinear grid; "
                             f"{SUPPORTED}")
    return along[0]


def _monotonic(values: np.ndarray, path: str, name: str) -> bool:
    """Check strict monotonicity; return True when the axis is descending."""
    if values.size == 1:
        return False
    d = np.diff(values)
    if np.all(d > 0):
        return False
    if np.all(d < 0):
        return True
    bad = int(np.argmax(~((d > 0) if d[0] > 0 else (d < 0)))) + 1
    raise InputFileError(f"{path}: axis {name!r} is not strictly monotonic "
                         f"(value {float(values[bad])!r} at index {bad} after "
                         f"{float(values[bad - 1])!r})")


def _decode_times(var: netCDF4.Variable, values: np.ndarray, path: str) -> list[str]:
    units = _attr(var, "units")
    calendar = _attr(var, "calendar", "standard")
    if " since " not in units.lower():
        raise InputFileError(f"{path}: time variable {var.name!r} has units {units!r}, "
                             "expected '<unit> since <date>' (a file with one time step "
                             "takes --time ISO instead)")
    numbers = np.ma.filled(np.ma.asarray(values).astype(np.float64), np.nan)
    bad = ~np.isfinite(numbers)
    if bad.any():
        k = int(np.argmax(bad))
        raise InputFileError(f"{path}: time variable {var.name!r} has a value that is not a "
                             f"time ({numbers[k]} at index {k}: missing, NaN or infinite)")
    try:
        dates = cftime.num2date(numbers, units, calendar, only_use_cftime_datetimes=True)
    except (ValueError, TypeError, OverflowError) as exc:
        raise InputFileError(f"{path}: cannot decode time {var.name!r} "
                             f"(units {units!r}, calendar {calendar!r}): {exc}") from None
    out = []
    for d in np.atleast_1d(dates):
        try:
            real = _dt.datetime(d.year, d.month, d.day, d.hour, d.minute, d.second)
        except ValueError:
            raise InputFileError(
                f"{path}: date {d.year:04d}-{d.month:02d}-{d.day:02d} of calendar {calendar!r} "
                "has no Gregorian equivalent; give the snapshot time with --time") from None
        if d.microsecond >= 500000:
            real += _dt.timedelta(seconds=1)
        out.append(iso(real))
    return out


def _normalise_lon(values: np.ndarray) -> np.ndarray:
    """Unwrap longitudes so that they increase across 180 / 360, the westernmost value (the
    first once the axis is ascending) in [-180, 180).
    An axis that is monotonic as written is kept as written (shifted only): unwrapping it
    would turn a step of more than 180 degrees east into one west, another grid."""
    a = values.astype(np.float64)
    d = np.diff(a)
    monotonic = a.size < 2 or bool(np.all(d > 0) or np.all(d < 0))
    unwrapped = a if monotonic else np.unwrap(a, period=360.0)
    low = float(np.min(unwrapped))  # the first value once ascending (a descending axis flips)
    return unwrapped - low + ((low + 180.0) % 360.0 - 180.0)


def open_current_file(path: str, *, u_var: str | None = None, v_var: str | None = None,
                      lon_var: str | None = None, lat_var: str | None = None,
                      depth_var: str | None = None, time_var: str | None = None,
                      time: str | None = None, units: str | None = None,
                      grid: str | None = None, time_origin: str | None = None,
                      crs: str | None = None, time_source: str | None = None) -> Any:
    """Open and validate a gridded u/v NetCDF file (see the module docstring), or ROMS/CROCO
    native output (:mod:`.roms`: a :class:`~.roms.ModelFile`).

    ``time`` sets the snapshot time of a file with no time coordinate (or overrides the time of
    a single-step file); ``units`` overrides the velocity variables' ``units`` attribute.
    ``grid`` (a model's grid file) and ``time_origin`` (the date a model's time counts from,
    where its units name none) are for ROMS/CROCO files only. ``crs`` (any pyproj input) is the
    CRS of a projected grid, over what the file says. ``time_source`` (``axis`` or ``date``)
    chooses between a time axis and a HYCOM ``Date`` variable that disagree.
    """
    ds = _dataset(path)
    size = os.path.getsize(path)
    try:
        return _dated(_open(ds, path, size, u_var, v_var, lon_var, lat_var, depth_var,
                            time_var, time, units, grid, time_origin, crs=crs), path,
                      time_source)
    except InputFileError:
        ds.close()
        raise
    except (OSError, RuntimeError, ValueError, KeyError, IndexError) as exc:
        ds.close()
        raise InputFileError(f"{path}: cannot read the file's layout ({exc})") from None


def _open(ds: netCDF4.Dataset, path: str, size: int, u_var: str | None, v_var: str | None,
          lon_var: str | None, lat_var: str | None, depth_var: str | None,
          time_var: str | None, time: str | None, units: str | None, grid: str | None,
          time_origin: str | None, *, crs: str | None = None) -> Any:
    """The reader that fits the open dataset: ROMS/CROCO native output, a projected or
    curvilinear CF grid, or a regular one (the module docstring)."""
    from .cf_grids import candidate, is_cf_grid, open_cf_grid_file
    from .roms import is_model_file, open_model_file
    if is_model_file(ds, u_var):
        given = [o for o, x in (("--lon-var", lon_var), ("--lat-var", lat_var),
                                ("--depth-var", depth_var), ("--time-var", time_var),
                                ("--time", time), ("--units", units), ("--crs", crs)) if x]
        if given:
            raise InputFileError(f"{path}: a ROMS/CROCO file: {', '.join(given)} do not apply "
                                 "(its grid, levels and units come from the file; a time "
                                 "without a date takes --time-origin)")
        return open_model_file(ds, path, grid=grid, time_origin=time_origin, u_var=u_var,
                               v_var=v_var)
    if grid is not None or time_origin is not None:
        raise InputFileError(f"{path}: --grid and --time-origin are for ROMS/CROCO model "
                             "files; this is not one")
    name = candidate(ds, u_var)
    if name is not None and not (lon_var or lat_var) and (crs is not None or
                                                          is_cf_grid(ds, name)):
        return open_cf_grid_file(ds, path, u_var=u_var, v_var=v_var, time_var=time_var,
                                 time=time, units=units, crs=crs, size=size)
    if crs is not None:
        raise InputFileError(
            f"{path}: --crs is for projected grids (x/y coordinates in m or km): "
            + ("not with --lon-var/--lat-var, which map a longitude/latitude grid"
               if lon_var or lat_var else "no component with a CF standard name "
               "(eastward_ or x_sea_water_velocity) to read on one; name it with --u-var"))
    return _describe(ds, path, size, u_var, v_var, lon_var, lat_var, depth_var, time_var,
                     time, units)


def _explicit_axes(ds: netCDF4.Dataset, path: str, u_name: str, dims: tuple[str, ...],
                   explicit: dict[str, str | None]) -> dict[str, tuple[str, str]]:
    """The axes the user named: role -> (dimension of the velocity, variable). Every option
    given must name a coordinate of one of the velocity's dimensions, or it is refused."""
    roles: dict[str, tuple[str, str]] = {}
    for role, name in explicit.items():
        if not name:
            continue
        option = f"--{role}-var"
        if name not in ds.variables:
            raise InputFileError(f"{path}: {option} {name!r}: no such variable")
        var = ds.variables[name]
        claimed = _classify(ds, name)
        if role in ("lon", "lat") and claimed in ("lon", "lat") and claimed != role:
            raise InputFileError(f"{path}: {option} {name!r} is a "
                                 f"{'longitude' if claimed == 'lon' else 'latitude'} "
                                 f"(units {_attr(var, 'units')!r}), not a "
                                 f"{'longitude' if role == 'lon' else 'latitude'}")
        shared = [d for d in var.dimensions if d in dims]
        if role == "time" and var.ndim == 0:
            if any(_classify(ds, d) == "time" for d in dims if d in ds.variables):
                raise InputFileError(f"{path}: {option} {name!r} is a scalar, but {u_name!r} "
                                     f"{dims} has a time dimension")
            continue  # a scalar time: the time of the file's one snapshot
        if var.ndim > 2 or not shared or (var.ndim == 2 and role not in ("lon", "lat")):
            raise InputFileError(f"{path}: {option} {name!r} has dimensions {var.dimensions}, "
                                 f"which are not one axis of the velocity {u_name!r} {dims}")
        if var.ndim == 2:
            if len(shared) != 2:
                raise InputFileError(f"{path}: {option} {name!r} has dimensions "
                                     f"{var.dimensions}, not two of the velocity's {dims}")
            dim = _varies_along(ds, path, name)
        else:
            dim = shared[0]
        for other, (odim, oname) in roles.items():
            if odim == dim:
                raise InputFileError(f"{path}: --{other}-var {oname!r} and {option} {name!r} "
                                     f"are both along dimension {dim!r}")
        roles[role] = (dim, name)
    return roles


def _find_axes(ds: netCDF4.Dataset, path: str, u_name: str, v_name: str,
               dims: tuple[str, ...], explicit: dict[str, str | None]
               ) -> dict[str, tuple[str, str]]:
    """role -> (dimension, coordinate variable) for every meaningful dimension of the
    velocity: the user's options first, then coordinate variables and their attributes."""
    roles = _explicit_axes(ds, path, u_name, dims, explicit)
    taken = {d for d, _ in roles.values()}
    missing_options = "/".join(f"--{r}-var" for r in ("lon", "lat", "depth", "time")
                               if not explicit.get(r))
    for dim in dims:
        if dim in taken:
            continue
        chosen = None
        if dim in ds.variables and ds.variables[dim].ndim == 1:
            role = _classify(ds, dim)
            if role:
                chosen = (role, dim)
        if chosen is None:
            # A dimension without a coordinate variable: find a 1-D or regular 2-D coordinate.
            for name, var in ds.variables.items():
                if dim in var.dimensions and name not in (u_name, v_name) and var.ndim <= 2:
                    role = _classify(ds, name)
                    if role not in ("lon", "lat"):
                        continue
                    if var.ndim == 1 or _varies_along(ds, path, name) == dim:
                        chosen = (role, name)
                        break
        if chosen is None:
            if len(ds.dimensions[dim]) == 1:
                continue  # a singleton dimension with no meaning: read index 0
            raise InputFileError(f"{path}: cannot tell which axis dimension {dim!r} of "
                                 f"{u_name!r} is; name it with {missing_options or 'an option'}")
        role, name = chosen
        if role in roles:
            odim, oname = roles[role]
            how = (f"named by --{role}-var" if explicit.get(role) == oname
                   else "by its attributes")
            raise InputFileError(f"{path}: dimensions {odim!r} ({oname!r}, {how}) and {dim!r} "
                                 f"({name!r}, by its attributes) of {u_name!r} both look like "
                                 f"the {role} axis")
        roles[role] = (dim, name)
    return roles


def _check_auxiliary(ds: netCDF4.Dataset, path: str, u_name: str,
                     axes: dict[str, AxisInfo]) -> None:
    """2-D latitude/longitude named in the velocity's ``coordinates`` must agree with the 1-D
    axes (within half a cell): a file that says where its cells are twice must say it once."""
    names = _attr(ds.variables[u_name], "coordinates").split()
    for name in names:
        var = ds.variables.get(name)
        if var is None or var.ndim != 2 or name in (a.variable for a in axes.values()):
            continue
        role = _classify(ds, name)
        if role not in ("lon", "lat"):
            continue
        _check_degrees(ds, path, name, role)
        a = np.ma.filled(np.ma.asarray(var[:]).astype(np.float64), np.nan)
        dlon, dlat = (axes[r].dim for r in ("lon", "lat"))
        if set(var.dimensions) != {dlon, dlat}:
            continue
        grid = axes[role]
        line = grid.values[::-1] if grid.flip else grid.values
        along = var.dimensions.index(grid.dim)
        expected = np.expand_dims(line, 1 - along)
        diff = a - expected
        if role == "lon":
            diff = (diff + 180.0) % 360.0 - 180.0
        cell = float(np.min(np.abs(np.diff(grid.values)))) if grid.values.size > 1 else 1e-6
        worst = float(np.nanmax(np.abs(diff))) if np.isfinite(diff).any() else 0.0
        if worst > 0.5 * cell:
            raise InputFileError(f"{path}: the 1-D axis {grid.variable!r} and the 2-D coordinate "
                                 f"{name!r} disagree by up to {worst:.4g} degrees (more than half "
                                 f"a cell, {0.5 * cell:.4g}); which one is right is not known")


def _describe(ds: netCDF4.Dataset, path: str, size: int, u_var: str | None, v_var: str | None,
              lon_var: str | None, lat_var: str | None, depth_var: str | None,
              time_var: str | None, time: str | None, units_override: str | None) -> CurrentFile:
    u_name = _find_velocity(ds, path, u_var, EAST_STANDARD_NAMES, EAST_NAMES, "eastward",
                            "--u-var")
    v_name = _find_velocity(ds, path, v_var, NORTH_STANDARD_NAMES, NORTH_NAMES, "northward",
                            "--v-var")
    _check_components(ds, path, u_name, v_name)
    uv, vv = ds.variables[u_name], ds.variables[v_name]
    if uv.dimensions != vv.dimensions:
        raise InputFileError(f"{path}: {u_name!r} has dimensions {uv.dimensions} but {v_name!r} "
                             f"has {vv.dimensions}; both components must share one grid")
    dims = uv.dimensions
    empty = [f"{d!r}" for d in dims if len(ds.dimensions[d]) == 0]
    if empty:
        raise InputFileError(f"{path}: {u_name!r} has no data: dimension(s) {', '.join(empty)} "
                             "of length 0")
    explicit = {"lon": lon_var, "lat": lat_var, "depth": depth_var, "time": time_var}
    roles = _find_axes(ds, path, u_name, v_name, dims, explicit)

    for role in ("lon", "lat", "depth"):
        if role not in roles:
            hint = (f"--{role}-var names no axis of it" if explicit.get(role)
                    else f"name its variable with --{role}-var")
            raise InputFileError(f"{path}: {u_name!r} {dims} has no {role} axis ({hint})")

    axes: dict[str, AxisInfo] = {}
    for role in ("lon", "lat", "depth"):
        dim, name = roles[role]
        var = ds.variables[name]
        raw = np.ma.filled(np.ma.asarray(var[:]).astype(np.float64), np.nan)
        if raw.ndim == 2:
            along = var.dimensions.index(dim)
            line = np.take(raw, 0, axis=1 - along)
            if not np.allclose(raw, np.expand_dims(line, 1 - along), atol=1e-6, equal_nan=False):
                raise InputFileError(f"{path}: {name!r} varies in two dimensions: a curvilinear "
                                     f"grid; {SUPPORTED}")
            raw = line
        if not np.all(np.isfinite(raw)):
            raise InputFileError(f"{path}: axis {name!r} has missing values")
        units = _attr(var, "units")
        if role in ("lon", "lat"):
            _check_degrees(ds, path, name, role)
        if role == "lon":
            raw = _normalise_lon(raw)
        elif role == "lat" and (raw.min() < -90 or raw.max() > 90):
            raise InputFileError(f"{path}: latitude {name!r} leaves -90..90 "
                                 f"({raw.min():g}..{raw.max():g})")
        elif role == "depth":
            std = _attr(var, "standard_name").lower()
            if std.startswith(("ocean_s_coordinate", "ocean_sigma", "ocean_double_sigma")):
                raise InputFileError(f"{path}: depth axis {name!r} is terrain-following "
                                     f"({std}); only depths in metres are supported")
            if units and units.strip().lower() not in DEPTH_UNITS:
                raise InputFileError(f"{path}: depth {name!r} has units {units!r}; expected metres")
            positive = _attr(var, "positive").lower()
            if positive == "up" or (not positive and raw.max() <= 0 and raw.min() < 0):
                raw = -raw
            if raw.min() < 0:
                raise InputFileError(f"{path}: depth {name!r} has negative values "
                                     f"({raw.min():g}) with positive={positive or 'down'}")
        flip = _monotonic(raw, path, name)
        values = raw[::-1].copy() if flip else raw
        if role == "lon" and values[-1] - values[0] >= 360.0:
            raise InputFileError(f"{path}: longitude {name!r} spans 360 degrees or more")
        axes[role] = AxisInfo(role, dim, name, values, flip, units)
    _check_auxiliary(ds, path, u_name, axes)

    times = _snapshot_times(ds, path, roles, time_var, time)
    if "time" in roles:
        axes["time"] = AxisInfo("time", roles["time"][0], roles["time"][1],
                                np.arange(len(times), dtype=float))
    if len(set(times)) != len(times):
        raise InputFileError(f"{path}: repeated time steps ({', '.join(times)})")

    factors = []
    unit_names = []
    for name in (u_name, v_name):
        unit = units_override or _attr(ds.variables[name], "units")
        if not unit:
            raise InputFileError(f"{path}: variable {name!r} has no units attribute; "
                                 "give its unit with --units (e.g. 'm s-1' or 'cm/s')")
        factors.append(velocity_factor(unit, f"{path}: variable {name!r}"))
        unit_names.append(unit)

    attributes = {}
    for key in ds.ncattrs():
        value = ds.getncattr(key)
        text = value if isinstance(value, str) else json.dumps(np.asarray(value).tolist())
        attributes[key] = text[:2000]

    return CurrentFile(
        path=os.path.abspath(path), u_name=u_name, v_name=v_name,
        u_units=unit_names[0], v_units=unit_names[1],
        lon=axes["lon"].values, lat=axes["lat"].values, depth=axes["depth"].values,
        times=times, axes=axes, attributes=attributes, size_bytes=size, _ds=ds,
        _u_factor=factors[0], _v_factor=factors[1], _dims=dims)


def _option_time(path: str, time: str) -> str:
    try:
        return iso(parse_iso(time))
    except TimeSelectionError as exc:
        raise InputFileError(f"{path}: --time: {exc}") from None


def _snapshot_times(ds: netCDF4.Dataset, path: str, roles: dict[str, tuple[str, str]],
                    time_var: str | None, time: str | None) -> list[str]:
    """The snapshot times: the file's own time coordinate, or ``--time`` where it has none
    that can be used (none at all, or one that does not decode to a real date). ``--time`` on
    a file with a usable time coordinate is refused: it would silently override it."""
    if "time" in roles:
        dim, name = roles["time"]
        tvar = ds.variables[name]
        steps = len(ds.dimensions[dim])
        values = tvar[:]
    else:
        scalar = time_var or next((n for n in TIME_NAMES if n in ds.variables
                                   and ds.variables[n].ndim == 0), None)
        if scalar is None:
            if time is None:
                raise InputFileError(f"{path}: no time coordinate; give the snapshot time with "
                                     "--time YYYY-MM-DD")
            return [_option_time(path, time)]
        name = scalar
        tvar = ds.variables[name]
        steps = 1
        values = np.atleast_1d(tvar[...])
    try:
        own = _decode_times(tvar, values, path)
    except InputFileError:
        if time is None:
            raise
        if steps != 1:
            raise InputFileError(f"{path}: --time gives one time but the file has {steps} time "
                                 "steps") from None
        return [_option_time(path, time)]
    if time is not None:
        raise InputFileError(f"{path}: --time {time!r} given, but the file has its own time "
                             f"coordinate {name!r} ({', '.join(own[:3])}"
                             f"{' ...' if len(own) > 3 else ''}); --time is only for files "
                             "without a usable one")
    return own


# -- HYCOM's Date variable beside the time axis --------------------------------------------
# HYCOM archive files (archv2ncdf2d/3z) carry ``Date`` (units "day as %Y%m%d.%f": YYYYMMDD and
# the fraction of the day) beside their ``MT`` axis. The two say the same thing twice: they
# must agree within DATE_TOLERANCE_S, or the user chooses one (``time_source``).
TIME_SOURCES = ("axis", "date")
DATE_TOLERANCE_S = 1.0


def _time_dim(f: Any) -> str | None:
    """The time dimension of an opened file, whichever reader opened it."""
    axes = getattr(f, "axes", None)
    if isinstance(axes, dict):
        return axes["time"].dim if "time" in axes else None
    dims = getattr(f, "_dims", None)
    if isinstance(dims, dict):
        return dims.get("time")
    return getattr(f, "time_dim", None)


def _date_variable(ds: Any, tdim: str | None, steps: int) -> Any:
    """The file's ``Date`` (by name or by its units) along the time dimension, or None."""
    for name, var in ds.variables.items():
        units = " ".join(_attr(var, "units").lower().split())
        if name == tdim or (name != "Date" and not units.startswith("day as %y%m%d")):
            continue
        if (tdim is not None and var.dimensions == (tdim,)) or (var.ndim == 0 and steps == 1):
            return var
    return None


def _decode_date(var: Any, path: str) -> tuple[np.ndarray, list[float]]:
    """A ``Date`` variable's values and their instants (seconds since 1970)."""
    values = np.ma.filled(np.ma.asarray(var[...]).astype(np.float64), np.nan).ravel()
    out = []
    for k, x in enumerate(values):
        try:
            if not np.isfinite(x):
                raise ValueError(x)
            day = int(np.floor(x))
            start = _dt.datetime(day // 10000, day // 100 % 100, day % 100,
                                 tzinfo=_dt.timezone.utc)
        except (ValueError, OverflowError):
            raise InputFileError(f"{path}: {var.name!r} value {x!r} at index {k} is not a date "
                                 "YYYYMMDD.f (day and fraction of the day)") from None
        out.append(float(start.timestamp() + (x - day) * 86400.0))
    return values, out


def _dated(f: Any, path: str, time_source: str | None) -> Any:
    """Check a file's times against its HYCOM ``Date`` variable, or take the one the user
    chose (``time_source``: ``axis`` or ``date``); refused when they disagree and none is
    chosen, naming both values."""
    from ..times import epoch_seconds, iso_from_epoch
    if time_source is not None and time_source not in TIME_SOURCES:
        raise InputFileError(f"{path}: --time-source {time_source!r}: expected one of "
                             f"{', '.join(TIME_SOURCES)}")
    tdim = _time_dim(f)
    var = _date_variable(f._ds, tdim, len(f.times))
    if var is None:
        if time_source is not None:
            raise InputFileError(f"{path}: --time-source {time_source}: the file has no Date "
                                 "variable (YYYYMMDD.f, as HYCOM writes beside its time axis) "
                                 "to choose between")
        return f
    raw, dates = _decode_date(var, path)
    if len(dates) != len(f.times):
        raise InputFileError(f"{path}: {var.name!r} has {len(dates)} values for "
                             f"{len(f.times)} time steps")
    axis = np.array([epoch_seconds(t) for t in f.times])
    if var.dtype.kind in "iu":  # whole days (YYYYMMDD): the day is what is said twice
        axis = np.floor(axis / 86400.0) * 86400.0
    off = np.abs(axis - np.array(dates))
    k = int(np.argmax(off))
    if time_source is None and off[k] > DATE_TOLERANCE_S:
        tvar = f._ds.variables.get(getattr(getattr(f, "axes", {}).get("time"), "variable", None)
                                   or tdim or "")
        said = f" ({float(np.ravel(tvar[...])[k]):.10g} {_attr(tvar, 'units')})" \
            if tvar is not None else ""
        raise InputFileError(
            f"{path}: the time axis {tvar.name if tvar is not None else 'time'!r} says "
            f"{f.times[k]}{said} but {var.name!r} says {iso_from_epoch(round(dates[k]))} "
            f"({raw[k]:.6f}) at step {k}, {off[k]:.6g} s apart; choose one with "
            "--time-source axis or --time-source date")
    if time_source == "date":
        times = [iso_from_epoch(round(x)) for x in dates]
        if len(set(times)) != len(times):
            raise InputFileError(f"{path}: {var.name!r} repeats time steps "
                                 f"({', '.join(times)})")
        f.times = times
    return f


# -- components from two files -------------------------------------------------------------
# HYCOM (water_u/water_v downloads, archv _3zu/_3zv files) and per-variable CMEMS downloads
# (uo, vo) hold one component a file. Two such files are one snapshot source when they share
# their grid, levels and times exactly (checked, not assumed).
ROLE_WORDS = {"time": "times", "depth": "depth levels", "lon": "longitudes",
              "lat": "latitudes"}


def _components(ds: netCDF4.Dataset, u_var: str | None, v_var: str | None
                ) -> tuple[str | None, str | None]:
    """The eastward (or grid-x) and northward (or grid-y) components a file holds, by the
    readers' rules: the names given, then standard names, then product names."""
    from .cf_grids import X_STANDARD_NAMES, Y_STANDARD_NAMES

    def find(explicit: str | None, stds: tuple[str, ...], names: tuple[str, ...]) -> str | None:
        if explicit:
            return explicit if explicit in ds.variables else None
        for std in stds:
            for n, v in ds.variables.items():
                if _attr(v, "standard_name").strip().lower() == std and v.ndim >= 2:
                    return n
        return next((n for n in names if n in ds.variables and ds.variables[n].ndim >= 2),
                    None)
    return (find(u_var, EAST_STANDARD_NAMES + X_STANDARD_NAMES, EAST_NAMES),
            find(v_var, NORTH_STANDARD_NAMES + Y_STANDARD_NAMES, NORTH_NAMES))


def _dataset(path: str) -> netCDF4.Dataset:
    """Open a file read-only after the checks every reader makes first (there, a regular
    file, not shorter than its header requires), with their one-line messages."""
    if not os.path.exists(path):
        raise InputFileError(f"{path}: no such file")
    if not os.path.isfile(path):
        raise InputFileError(f"{path}: not a regular file")
    short = check_length(path)  # netCDF-C reads a cut NetCDF-3 file's missing values as zeros
    if short is not None:
        raise InputFileError(short)
    try:
        return netCDF4.Dataset(path, "r")
    except (OSError, RuntimeError, ValueError) as exc:
        raise InputFileError(f"{path}: not a readable NetCDF file ({exc})") from None


def _values(var: Any) -> np.ndarray:
    a = np.ma.asarray(var[...])
    return np.ma.filled(a.astype(np.float64), np.nan) if a.dtype.kind in "fiu" else \
        np.asarray(np.ma.filled(a))


def _shown(var: Any, values: np.ndarray, k: int, path: str) -> str:
    """Value ``k`` of a coordinate for a message: a time decoded, else the number."""
    x = values.ravel()[k]
    text = f"{x:.10g}" if values.dtype.kind == "f" else repr(x)
    if " since " in _attr(var, "units"):
        try:
            return f"{_decode_times(var, np.array([x]), path)[0]} ({text})"
        except InputFileError:
            pass
    return text


def _pair_difference(u_path: str, u_ds: netCDF4.Dataset, east: str, v_path: str,
                     v_ds: netCDF4.Dataset, north: str) -> str | None:
    """What keeps two one-component files from being one source (their dimensions, grid,
    levels, times, grid mapping), or None when they share them exactly."""
    uvar, vvar = u_ds.variables[east], v_ds.variables[north]
    un, vn = os.path.basename(u_path), os.path.basename(v_path)
    if uvar.dimensions != vvar.dimensions:
        return f"they are on different dimensions ({uvar.dimensions} and {vvar.dimensions})"
    dims = uvar.dimensions
    for d in dims:
        nu, nv = len(u_ds.dimensions[d]), len(v_ds.dimensions[d])
        if nu != nv:
            role = _classify(u_ds, d) if d in u_ds.variables else None
            return (f"their {ROLE_WORDS.get(role or '', 'dimension')} {d!r} differ in "
                    f"number: {nu} in {un}, {nv} in {vn}")
    names = set(dims)
    mappings: set[str] = set()
    for var in (uvar, vvar):
        names |= set(_attr(var, "coordinates").split())
        mappings |= set(_attr(var, "grid_mapping").split(":")[0].split()[:1])
    names |= mappings
    for ds in (u_ds, v_ds):
        names |= {n for n, v in ds.variables.items() if v.ndim == 0 and n in TIME_NAMES}
        # coordinates by their attributes (HYCOM's Latitude(Y), Longitude(X)), and Date
        names |= {n for n, v in ds.variables.items() if n not in (east, north) and
                  0 < v.ndim <= 2 and set(v.dimensions) <= set(dims) and
                  _classify(ds, n) is not None}
        tdims = [d for d in dims if d in ds.variables and _classify(ds, d) == "time"]
        names |= {n for n, v in ds.variables.items() if n == "Date" and
                  (v.ndim == 0 or v.dimensions == tuple(tdims[:1]))}
    for n in [d for d in dims if d in names] + sorted(names - set(dims)):
        a, b = u_ds.variables.get(n), v_ds.variables.get(n)
        if a is None and b is None:
            continue
        if a is None or b is None:
            return f"{n!r} is in {un if b is None else vn} only"
        role = _classify(u_ds, n)
        what = f"their {ROLE_WORDS[role]} {n!r}" if role in ROLE_WORDS else \
            f"their {n!r} {'attributes' if n in mappings else 'values'}"
        if a.dimensions != b.dimensions:
            return f"{what} are on {a.dimensions} in {un} and {b.dimensions} in {vn}"
        for key in sorted(set(a.ncattrs()) | set(b.ncattrs())):
            if key in ("units", "calendar", "positive") or n in mappings:
                x, y = _attr(a, key), _attr(b, key)
                if x != y:
                    return f"{what} differ: {key} {x!r} in {un}, {y!r} in {vn}"
        va, vb = _values(a), _values(b)
        if va.shape != vb.shape:
            return f"{what} differ: shape {va.shape} in {un}, {vb.shape} in {vn}"
        same = va == vb if va.dtype.kind != "f" else (va == vb) | (np.isnan(va) & np.isnan(vb))
        if not np.all(same):
            k = int(np.argmin(np.ravel(same)))
            return (f"{what} differ: at index {k} {_shown(a, va, k, u_path)} in {un}, "
                    f"{_shown(b, vb, k, v_path)} in {vn}")
    return None


class _PairedDataset:
    """What a reader sees of two files holding one component each: the first file's dataset
    (its coordinates, attributes, the eastward component) with the second file's component
    added, read from the second file when it is read."""

    def __init__(self, first: netCDF4.Dataset, second: netCDF4.Dataset, name: str) -> None:
        self._first, self._second = first, second
        self.variables = {**first.variables, name: second.variables[name]}
        self.dimensions = first.dimensions

    def ncattrs(self) -> list[str]:
        return list(self._first.ncattrs())

    def getncattr(self, key: str) -> Any:
        return self._first.getncattr(key)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._first, name)

    def close(self) -> None:
        for ds in (self._first, self._second):
            try:
                ds.close()
            except (RuntimeError, OSError):
                pass


class PairedFile:
    """A validated source whose eastward component is in one file and northward in another:
    to the stores an ordinary file (its snapshots ordinary snapshots); its catalog entry names
    both files (``name``, ``path``, ``sha256`` joined with "+", ``component_files``)."""

    def __init__(self, inner: Any, u_path: str, v_path: str) -> None:
        self._inner = inner
        self.u_path, self.v_path = os.path.abspath(u_path), os.path.abspath(v_path)
        inner.path = f"{self.u_path} + {self.v_path}"
        self.size_bytes = os.path.getsize(self.u_path) + os.path.getsize(self.v_path)
        self._digests: tuple[str, str] | None = None

    @property
    def inner(self) -> Any:
        """The reader's own validated file (a CurrentFile or GridFile) the pair reads through."""
        return self._inner

    @property
    def name(self) -> str:
        """Both files' base names."""
        return f"{os.path.basename(self.u_path)} + {os.path.basename(self.v_path)}"

    def _sha(self) -> tuple[str, str]:
        if self._digests is None:
            self._digests = (sha256_of(self.u_path), sha256_of(self.v_path))
        return self._digests

    def sha256(self) -> str:
        """Both files' SHA-256, joined with "+"."""
        return "+".join(self._sha())

    def grid_description(self) -> dict:
        """The reader's grid description, with the two files and their digests."""
        su, sv = self._sha()
        return {**self._inner.grid_description(), "component_files": {
            "u": {"path": self.u_path, "variable": self._inner.u_name, "sha256": su},
            "v": {"path": self.v_path, "variable": self._inner.v_name, "sha256": sv}}}

    def __getattr__(self, name: str) -> Any:
        return getattr(self._inner, name)

    def close(self) -> None:
        """Close both files."""
        self._inner.close()

    def __enter__(self) -> PairedFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_paired_files(u_path: str, v_path: str, *, u_var: str | None = None,
                      v_var: str | None = None, lon_var: str | None = None,
                      lat_var: str | None = None, depth_var: str | None = None,
                      time_var: str | None = None, time: str | None = None,
                      units: str | None = None, grid: str | None = None,
                      time_origin: str | None = None, crs: str | None = None,
                      time_source: str | None = None) -> PairedFile:
    """Open the eastward component from ``u_path`` and the northward from ``v_path`` as one
    source: each file must hold that one component only, and both must share dimensions,
    grid, levels, times (and HYCOM ``Date``) exactly; refused naming what differs. The other
    options are :func:`open_current_file`'s."""
    from .roms import is_model_file
    label = f"{u_path} + {v_path}"
    u_ds = _dataset(u_path)
    try:
        v_ds = _dataset(v_path)
    except InputFileError:
        u_ds.close()
        raise
    try:
        east, u_north = _components(u_ds, u_var, v_var)
        v_east, north = _components(v_ds, u_var, v_var)
        for path, have, lack, what in ((u_path, east, u_north, "eastward"),
                                       (v_path, north, v_east, "northward")):
            if have is None:
                raise InputFileError(f"{path}: no {what} velocity component to pair (no "
                                     f"standard_name or product name for it"
                                     f"{', nor --u-var/--v-var' if u_var or v_var else ''})")
            if lack is not None:
                raise InputFileError(f"{path}: holds both components ({have!r} and {lack!r}); "
                                     "only files holding one component each are paired: give "
                                     "it as an ordinary FILE")
        assert east is not None and north is not None
        if north in u_ds.variables:
            raise InputFileError(f"{label}: both files have a variable {north!r}; cannot add "
                                 f"{v_path}'s to {u_path}")
        differs = _pair_difference(u_path, u_ds, east, v_path, v_ds, north)
        if differs is not None:
            raise InputFileError(f"{label}: cannot pair {east!r} with {north!r}: {differs}")
        view: Any = _PairedDataset(u_ds, v_ds, north)  # a Dataset to the readers
        if is_model_file(view, east):
            raise InputFileError(f"{label}: ROMS/CROCO components from two files are not "
                                 "supported (their history file holds both)")
        size = os.path.getsize(u_path) + os.path.getsize(v_path)
        inner = _dated(_open(view, label, size, east, north, lon_var, lat_var, depth_var,
                             time_var, time, units, grid, time_origin, crs=crs), label,
                       time_source)
        return PairedFile(inner, u_path, v_path)
    except BaseException as exc:
        for ds in (u_ds, v_ds):
            try:
                ds.close()
            except (RuntimeError, OSError):
                pass
        if isinstance(exc, (OSError, RuntimeError, ValueError, KeyError, IndexError)):
            raise InputFileError(f"{label}: cannot read the files' layout ({exc})") from None
        raise


def _one_component(path: str, u_var: str | None, v_var: str | None
                   ) -> tuple[str, str] | None:
    """("u" or "v", the variable) for a file holding exactly one component; None otherwise
    (both, none, or not readable: the single-file reader says why)."""
    try:
        with netCDF4.Dataset(path, "r") as ds:
            east, north = _components(ds, u_var, v_var)
    except (OSError, RuntimeError, ValueError):
        return None
    if (east is None) == (north is None):
        return None
    return ("u", str(east)) if east is not None else ("v", str(north))


def _pair_by_content(paths: Sequence[str], u_var: str | None, v_var: str | None
                     ) -> tuple[list[tuple[str, ...]], set[str]]:
    """The sources the files make: each file alone, and each file holding only the eastward
    component with the one file holding only the northward that shares its grid, levels
    and times (refused when that is not one file). Also the one-component files left alone
    (no file of the other kind was given)."""
    kinds = {p: k for p in paths if (k := _one_component(p, u_var, v_var)) is not None}
    east = [p for p in paths if p in kinds and kinds[p][0] == "u"]
    north = [p for p in paths if p in kinds and kinds[p][0] == "v"]
    if not east or not north:
        return [(p,) for p in paths], set(kinds)
    var = {p: kinds[p][1] for p in kinds}
    opened: dict[str, netCDF4.Dataset] = {}
    fits: dict[str, list[str]] = {e: [] for e in east}
    differences: dict[tuple[str, str], str] = {}
    try:
        for p in east + north:
            opened[p] = netCDF4.Dataset(p, "r")
        for e in east:
            for n in north:
                d = _pair_difference(e, opened[e], var[e], n, opened[n], var[n])
                if d is None:
                    fits[e].append(n)
                else:
                    differences[(e, n)] = d
    finally:
        for ds in opened.values():
            ds.close()
    by_hand = "name the pairs with --u-file F --v-file G"
    partner: dict[str, str] = {}
    for e in east:
        if len(fits[e]) > 1:
            raise InputFileError(f"{e}: holds only the eastward component and could pair with "
                                 f"{', '.join(fits[e])} (same grid, levels and times); "
                                 f"{by_hand}")
        if not fits[e] and len(north) == 1:
            n = north[0]
            raise InputFileError(f"{e} + {n}: cannot pair {var[e]!r} with {var[n]!r}: "
                                 f"{differences[(e, n)]}")
        if not fits[e]:
            raise InputFileError(
                f"{e}: holds only the eastward component {var[e]!r} and none of the files "
                "holding a northward one shares its grid, levels and times ("
                + "; ".join(f"{os.path.basename(n)}: {differences[(e, n)]}" for n in north)
                + f"); {by_hand}")
        partner[e] = fits[e][0]
    for n in north:
        takers = [e for e in east if partner.get(e) == n]
        if len(takers) > 1:
            raise InputFileError(f"{n}: holds only the northward component and could pair with "
                                 f"{', '.join(takers)} (same grid, levels and times); "
                                 f"{by_hand}")
        if not takers:
            raise InputFileError(f"{n}: holds only the northward component {var[n]!r} and no "
                                 "file holding an eastward one is left that shares its grid, "
                                 f"levels and times; {by_hand}")
    groups: list[tuple[str, ...]] = [(p, partner[p]) if p in partner else (p,) for p in paths
                                     if p not in north]
    return groups, set()


def plan_sources(paths: Sequence[str], u_var: str | None = None, v_var: str | None = None,
                 u_file: Sequence[str] | None = None, v_file: Sequence[str] | None = None
                 ) -> tuple[list[tuple[str, ...]], set[str]]:
    """The sources ingest makes of ``paths`` and the explicit pairs ``u_file``/``v_file``
    (equal lists, none of them also in ``paths``), in that order: a 1-tuple for a file read
    alone, ``(eastward file, northward file)`` for a pair (files holding one component each
    are paired when they share grid, levels and times exactly; refused when that is not one
    file). Also the one-component files left alone (no file of the other kind was given).
    Only the files' headers are read; nothing is validated beyond what pairing needs."""
    u_files, v_files = list(u_file or []), list(v_file or [])
    if len(u_files) != len(v_files):
        raise InputFileError(f"--u-file given {len(u_files)} time(s) but --v-file "
                             f"{len(v_files)}: give them in pairs (--u-file F --v-file G)")
    twice = [p for p in u_files + v_files if p in paths]
    if twice:
        raise InputFileError(f"{twice[0]}: given both as a FILE and with --u-file/--v-file")
    for path in [*paths, *u_files, *v_files]:  # a cut file is named as cut, not as unpaired
        short = check_length(path) if os.path.isfile(path) else None
        if short is not None:
            raise InputFileError(short)
    groups, alone = _pair_by_content(paths, u_var, v_var)
    return groups + list(zip(u_files, v_files)), alone


def open_source_files(group: Sequence[str], alone: AbstractSet[str] = frozenset(),
                      **options: Any) -> Any:
    """Open and validate one source of :func:`plan_sources`: a file alone
    (:func:`open_current_file`) or a pair (:func:`open_paired_files`). A file in ``alone``
    refused for lacking a component is told that its partner could be given with it."""
    try:
        return open_current_file(group[0], **options) if len(group) == 1 else \
            open_paired_files(group[0], group[1], **options)
    except InputFileError as exc:
        if group[0] in alone and "velocity component" in str(exc):
            raise InputFileError(f"{exc}; or give the file holding the other component "
                                 "with it (or as --u-file F --v-file G)") from None
        raise


def open_current_files(paths: Sequence[str], **options: Any) -> list[CurrentFile]:
    """Open and validate every file (see :func:`open_current_file`), refusing a snapshot time
    that two of them hold. Files that hold one velocity component each are paired
    (:func:`open_paired_files`) when they share grid, levels and times; ``u_file`` and
    ``v_file`` (equal lists) name pairs explicitly. On any error every file opened so far is
    closed again."""
    groups, alone = plan_sources(paths, options.get("u_var"), options.get("v_var"),
                                 options.pop("u_file", None), options.pop("v_file", None))
    files: list[Any] = []  # CurrentFile, GridFile, ModelFile, PairedFile: one interface
    try:
        seen: dict[str, str] = {}
        for group in groups:
            f = open_source_files(group, alone, **options)
            files.append(f)
            label = " + ".join(group)
            for t in f.times:
                if t in seen:
                    raise InputFileError(f"{label}: snapshot {t} is also in {seen[t]}")
                seen[t] = label
    except BaseException:
        for f in files:
            f.close()
        raise
    return files
