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
from dataclasses import dataclass, field

import cftime
import netCDF4
import numpy as np

from .errors import InputFileError
from .timeutil import iso, parse_iso

EAST_STANDARD_NAMES = ("eastward_sea_water_velocity", "sea_water_x_velocity")
NORTH_STANDARD_NAMES = ("northward_sea_water_velocity", "sea_water_y_velocity")
# Product names: CORA (NMDC) u/v, HYCOM water_u/water_v (older files: u/v), CMEMS/GLORYS uo/vo.
EAST_NAMES = ("u", "water_u", "uo", "U", "UO")
NORTH_NAMES = ("v", "water_v", "vo", "V", "VO")

LON_NAMES = ("lon", "longitude", "Longitude", "LONGITUDE", "nav_lon", "x_lon")
LAT_NAMES = ("lat", "latitude", "Latitude", "LATITUDE", "nav_lat", "y_lat")
DEPTH_NAMES = ("depth", "Depth", "DEPTH", "lev", "level", "deptht", "depthu", "z", "Z")
TIME_NAMES = ("time", "Time", "TIME", "MT", "t", "time_counter")

LON_UNITS = {"degrees_east", "degree_east", "degrees_e", "degree_e", "degreese", "degreee"}
LAT_UNITS = {"degrees_north", "degree_north", "degrees_n", "degree_n", "degreesn", "degreen"}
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


def velocity_factor(units: str, where: str) -> float:
    """The factor that turns ``units`` into m/s; an unknown unit is an error, never a guess."""
    key = " ".join(units.strip().lower().split())
    if key not in VELOCITY_UNITS:
        known = "m s-1, m/s, cm/s, cm/sec, mm/s"
        raise InputFileError(f"{where}: unknown velocity unit {units!r} (known: {known})")
    return VELOCITY_UNITS[key]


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
class CurrentFile:
    """A validated gridded current file; ``read_step(i)`` gives the data of time step ``i``."""

    path: str
    u_name: str
    v_name: str
    u_units: str
    v_units: str
    lon: np.ndarray
    lat: np.ndarray
    depth: np.ndarray
    times: list[str]
    axes: dict[str, AxisInfo]
    attributes: dict[str, str]
    size_bytes: int
    _ds: netCDF4.Dataset = field(repr=False)
    _u_factor: float = 1.0
    _v_factor: float = 1.0
    _dims: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        return os.path.basename(self.path)

    @property
    def synthetic(self) -> bool:
        return str(self.attributes.get("synthetic", "")).lower() in ("true", "1", "yes")

    def sha256(self) -> str:
        return sha256_of(self.path)

    def grid_description(self) -> dict:
        """JSON-able summary of the grid axes, for the catalog."""
        def ax(a: np.ndarray) -> dict:
            return {"n": int(a.size), "min": float(a.min()), "max": float(a.max())}
        return {
            "lon": ax(self.lon), "lat": ax(self.lat), "depth": ax(self.depth),
            "depth_levels": [float(x) for x in self.depth],
            "axis_variables": {k: v.variable for k, v in self.axes.items()},
        }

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

    def close(self) -> None:
        try:
            self._ds.close()
        except (RuntimeError, OSError):
            pass

    def __enter__(self) -> CurrentFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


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


def _classify(ds: netCDF4.Dataset, name: str) -> str | None:
    """Which axis a coordinate variable is, from its standard_name, axis, units, positive, name."""
    var = ds.variables[name]
    std = _attr(var, "standard_name").lower()
    axis = _attr(var, "axis").upper()
    units = _attr(var, "units").strip().lower()
    if std == "longitude" or axis == "X" or units in LON_UNITS:
        return "lon"
    if std == "latitude" or axis == "Y" or units in LAT_UNITS:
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


def _varies_along(ds: netCDF4.Dataset, path: str, name: str) -> str:
    """The one dimension a 2-D coordinate varies along; both: a curvilinear grid (refused)."""
    var = ds.variables[name]
    a = np.ma.filled(np.ma.asarray(var[:]).astype(np.float64), np.nan)
    along = [var.dimensions[ax] for ax in (0, 1)
             if not np.allclose(a, np.take(a, [0], axis=ax), atol=1e-6)]
    if len(along) != 1:
        raise InputFileError(f"{path}: {name!r} varies in {len(along)} dimensions: a curvilinear "
                             "grid; only regular longitude/latitude grids are supported")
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
                         f"(value {values[bad]!r} at index {bad} after {values[bad - 1]!r})")


def _decode_times(var: netCDF4.Variable | None, values: np.ndarray, path: str) -> list[str]:
    units = _attr(var, "units") if var is not None else ""
    calendar = _attr(var, "calendar", "standard") if var is not None else "standard"
    if " since " not in units.lower():
        raise InputFileError(f"{path}: time variable {var.name!r} has units {units!r}, "
                             "expected '<unit> since <date>'")
    try:
        dates = cftime.num2date(np.asarray(values, dtype=np.float64), units, calendar,
                                only_use_cftime_datetimes=True)
    except (ValueError, TypeError) as exc:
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
    """Unwrap longitudes so that they increase across 180 / 360, first value in [-180, 180)."""
    unwrapped = np.unwrap(values.astype(np.float64), period=360.0)
    first = (unwrapped[0] + 180.0) % 360.0 - 180.0
    return unwrapped - unwrapped[0] + first


def open_current_file(path: str, *, u_var: str | None = None, v_var: str | None = None,
                      lon_var: str | None = None, lat_var: str | None = None,
                      depth_var: str | None = None, time_var: str | None = None,
                      time: str | None = None, units: str | None = None) -> CurrentFile:
    """Open and validate a gridded u/v NetCDF file (see the module docstring).

    ``time`` sets the snapshot time of a file with no time coordinate (or overrides the time of
    a single-step file); ``units`` overrides the velocity variables' ``units`` attribute.
    """
    if not os.path.exists(path):
        raise InputFileError(f"{path}: no such file")
    if not os.path.isfile(path):
        raise InputFileError(f"{path}: not a regular file")
    size = os.path.getsize(path)
    try:
        ds = netCDF4.Dataset(path, "r")
    except (OSError, RuntimeError, ValueError) as exc:
        raise InputFileError(f"{path}: not a readable NetCDF file ({exc})") from None
    try:
        return _describe(ds, path, size, u_var, v_var, lon_var, lat_var, depth_var, time_var,
                         time, units)
    except InputFileError:
        ds.close()
        raise
    except (OSError, RuntimeError, ValueError, KeyError, IndexError) as exc:
        ds.close()
        raise InputFileError(f"{path}: cannot read the file's layout ({exc})") from None


def _describe(ds, path, size, u_var, v_var, lon_var, lat_var, depth_var, time_var, time,
              units_override) -> CurrentFile:
    u_name = _find_velocity(ds, path, u_var, EAST_STANDARD_NAMES, EAST_NAMES, "eastward",
                            "--u-var")
    v_name = _find_velocity(ds, path, v_var, NORTH_STANDARD_NAMES, NORTH_NAMES, "northward",
                            "--v-var")
    uv, vv = ds.variables[u_name], ds.variables[v_name]
    if uv.dimensions != vv.dimensions:
        raise InputFileError(f"{path}: {u_name!r} has dimensions {uv.dimensions} but {v_name!r} "
                             f"has {vv.dimensions}; both components must share one grid")
    dims = uv.dimensions

    explicit = {"lon": lon_var, "lat": lat_var, "depth": depth_var, "time": time_var}
    for role, name in explicit.items():
        if name and name not in ds.variables:
            raise InputFileError(f"{path}: --{role}-var {name!r}: no such variable")

    roles: dict[str, tuple[str, str | None]] = {}  # role -> (dim, coordinate variable)
    for dim in dims:
        chosen = None
        for role, name in explicit.items():
            if name and ds.variables[name].dimensions and dim in ds.variables[name].dimensions \
                    and ds.variables[name].ndim == 1:
                chosen = (role, name)
        if chosen is None and dim in ds.variables and ds.variables[dim].ndim == 1:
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
                                 f"{u_name!r} is; "
                                 "name it with --lon-var/--lat-var/--depth-var/--time-var")
        role, name = chosen
        if role in roles:
            raise InputFileError(f"{path}: two dimensions of {u_name!r} look like the {role} axis "
                                 f"({roles[role][0]!r} and {dim!r}); name it with --{role}-var")
        roles[role] = (dim, name)

    for role in ("lon", "lat", "depth"):
        if role not in roles:
            raise InputFileError(f"{path}: {u_name!r} {dims} has no {role} axis "
                                 f"(name its variable with --{role}-var)")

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
                                     "grid; only regular longitude/latitude grids are supported")
            raw = line
        if not np.all(np.isfinite(raw)):
            raise InputFileError(f"{path}: axis {name!r} has missing values")
        units = _attr(var, "units")
        if role == "lon":
            raw = _normalise_lon(raw)
        elif role == "lat" and (raw.min() < -90 or raw.max() > 90):
            raise InputFileError(f"{path}: latitude {name!r} leaves -90..90 "
                                 f"({raw.min()}..{raw.max()})")
        elif role == "depth":
            if units and units.strip().lower() not in DEPTH_UNITS:
                raise InputFileError(f"{path}: depth {name!r} has units {units!r}; expected metres")
            positive = _attr(var, "positive").lower()
            if positive == "up" or (not positive and raw.max() <= 0 and raw.min() < 0):
                raw = -raw
            if raw.min() < 0:
                raise InputFileError(f"{path}: depth {name!r} has negative values "
                                     f"({raw.min()}) with positive={positive or 'down'}")
        flip = _monotonic(raw, path, name)
        values = raw[::-1].copy() if flip else raw
        if role == "lon" and values[-1] - values[0] >= 360.0:
            raise InputFileError(f"{path}: longitude {name!r} spans 360 degrees or more")
        axes[role] = AxisInfo(role, dim, name, values, flip, units)

    if "time" in roles:
        dim, name = roles["time"]
        tvar = ds.variables[name]
        times = (_decode_times(tvar, tvar[:], path) if time is None
                 else [iso(parse_iso(time))])
        if time is not None and len(ds.dimensions[dim]) != 1:
            raise InputFileError(f"{path}: --time given but the file has "
                                 f"{len(ds.dimensions[dim])} time steps")
        axes["time"] = AxisInfo("time", dim, name, np.arange(len(times), dtype=float))
    else:
        scalar = time_var or next((n for n in TIME_NAMES if n in ds.variables
                                   and ds.variables[n].ndim == 0), None)
        if time is not None:
            times = [iso(parse_iso(time))]
        elif scalar is not None:
            tvar = ds.variables[scalar]
            times = _decode_times(tvar, np.atleast_1d(tvar[...]), path)
        else:
            raise InputFileError(f"{path}: no time coordinate; give the snapshot time with "
                                 "--time YYYY-MM-DD")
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
