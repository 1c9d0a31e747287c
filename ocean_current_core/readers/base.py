"""What every reader shares: the opened file (:class:`OpenFile`), opening a NetCDF file
after the checks every reader makes first (:func:`open_netcdf`), the names and units of the
components and axes, velocity units to m/s, the digest, and the CF rules for axes and times
(:func:`classify`, :func:`decode_times`, :func:`snapshot_times`).

Each format (``regular``, ``cf_grids``, ``roms``) builds on this module and on no other
format's; :class:`Format` is how a format tells the dispatcher (``dispatch``) whether an
opened file is its own. Nothing here knows about the database.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import cftime
import netCDF4
import numpy as np

from ..errors import InputFileError, TimeSelectionError
from ..times import iso, parse_iso
from .classic import check_length
from .options import ReaderOptions

EAST_STANDARD_NAMES = ("eastward_sea_water_velocity",)
NORTH_STANDARD_NAMES = ("northward_sea_water_velocity",)
X_STANDARD_NAMES = ("x_sea_water_velocity", "sea_water_x_velocity")
Y_STANDARD_NAMES = ("y_sea_water_velocity", "sea_water_y_velocity")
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


def attr(var: netCDF4.Variable, name: str, default: str = "") -> str:
    """A variable's (or dataset's) attribute ``name`` as text, ``default`` where it has none."""
    try:
        value = var.getncattr(name)
    except AttributeError:
        return default
    return str(value)


def classify(ds: netCDF4.Dataset, name: str) -> str | None:
    """Which axis a coordinate variable claims to be, from its standard_name, axis, units,
    positive and name. Claiming is not being: a horizontal axis is then checked to be in
    degrees (:func:`_check_degrees`)."""
    var = ds.variables[name]
    std = attr(var, "standard_name").lower()
    axis = attr(var, "axis").upper()
    units = attr(var, "units").strip().lower()
    if std in ("longitude", "grid_longitude", "projection_x_coordinate") or axis == "X" \
            or units in LON_UNITS:
        return "lon"
    if std in ("latitude", "grid_latitude", "projection_y_coordinate") or axis == "Y" \
            or units in LAT_UNITS:
        return "lat"
    if std == "time" or axis == "T" or " since " in units:
        return "time"
    if std in ("depth", "depth_below_geoid") or axis == "Z" or attr(var, "positive"):
        return "depth"
    for role, names in (("lon", LON_NAMES), ("lat", LAT_NAMES), ("depth", DEPTH_NAMES),
                        ("time", TIME_NAMES)):
        if name in names:
            return role
    return None


def decode_times(var: netCDF4.Variable, values: np.ndarray, path: str) -> list[str]:
    """The ISO instants (UTC, to the second) of a CF time variable's ``values``, by its
    ``units`` ("<unit> since <date>") and ``calendar``; refused in one line naming the variable
    when a value is missing or a date has no Gregorian equivalent."""
    units = attr(var, "units")
    calendar = attr(var, "calendar", "standard")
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


def _option_time(path: str, time: str) -> str:
    try:
        return iso(parse_iso(time))
    except TimeSelectionError as exc:
        raise InputFileError(f"{path}: --time: {exc}") from None


def snapshot_times(ds: netCDF4.Dataset, path: str, roles: dict[str, tuple[str, str]],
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
        own = decode_times(tvar, values, path)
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


def open_netcdf(path: str) -> netCDF4.Dataset:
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


@dataclass(frozen=True)
class Format:
    """One format of current file, as the dispatcher sees it. ``claims(ds, options)``: whether
    an opened dataset is this format's ("mine / not mine", no exception as the answer);
    ``open(ds, path, size, options)``: the validated file (the caller closes ``ds`` when it
    raises). ``refuse_unclaimed(path, options)``, where given, refuses the options only this
    format takes for a file it does not claim. ``unpaired`` (where given) says why this
    format's components cannot come from two files."""

    name: str
    claims: Callable[[Any, ReaderOptions], bool]
    open: Callable[[Any, str, int, ReaderOptions], Any]
    refuse_unclaimed: Callable[[str, ReaderOptions], None] | None = None
    unpaired: str | None = None
