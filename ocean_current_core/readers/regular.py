"""The regular reader: CF files on a regular longitude/latitude grid with eastward/northward
components (CORA, HYCOM, CMEMS/GLORYS, GFDL ...), the fallback format of the dispatcher.

A file is opened once, its layout is worked out and validated (variables, units, axes, times)
before any data is read, and then each time step is read on demand as ``(u, v)`` arrays of shape
``(depth, lat, lon)`` in m/s, ascending axes, NaN where a cell is invalid (fill value, NaN,
land, below the seabed). Nothing here knows about the database.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Any

import netCDF4
import numpy as np

from ..errors import InputFileError
from .base import (EAST_NAMES, EAST_STANDARD_NAMES, LAT_UNITS, LON_UNITS, MAX_SPEED_M_S,
                   NORTH_NAMES, NORTH_STANDARD_NAMES, AxisInfo, Format, OpenFile, attr, classify,
                   snapshot_times, velocity_factor)
from .options import ReaderOptions
# Components along a model grid's own axes (CF x_/y_ names, and the ROMS/CROCO conventions
# "sea_water_x_velocity_at_u_location"): they are not east/north until rotated, which this
# reader does not do, so they are refused by name.
GRID_RELATIVE_PREFIXES = ("x_sea_water_velocity", "y_sea_water_velocity", "sea_water_x_velocity",
                          "sea_water_y_velocity")
PROJECTED_STANDARD_NAMES = ("projection_x_coordinate", "projection_y_coordinate",
                            "projection_x_angular_coordinate", "projection_y_angular_coordinate")
ROTATED_STANDARD_NAMES = ("grid_longitude", "grid_latitude")
SUPPORTED = "only regular longitude/latitude grids with eastward/northward components are " \
    "supported"
DEPTH_UNITS = {"m", "meter", "meters", "metre", "metres"}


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


def _find_velocity(ds: netCDF4.Dataset, path: str, explicit: str | None,
                   std_names: tuple[str, ...], names: tuple[str, ...], what: str,
                   option: str) -> str:
    if explicit:
        if explicit not in ds.variables:
            raise InputFileError(f"{path}: {option} {explicit!r}: no such variable "
                                 f"(variables: {', '.join(ds.variables)})")
        return explicit
    for std in std_names:
        found = [n for n, v in ds.variables.items() if attr(v, "standard_name") == std]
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
        std = attr(var, "standard_name").strip().lower()
        if std in other:
            raise InputFileError(f"{path}: {option} {name!r} has standard_name {std!r}, the "
                                 "other component; are --u-var and --v-var swapped?")
        if std.startswith(GRID_RELATIVE_PREFIXES):
            raise InputFileError(f"{path}: {name!r} has standard_name {std!r}: a component "
                                 "along the model grid's axes (grid-relative), not "
                                 f"eastward/northward; {SUPPORTED}")
        mapping = attr(var, "grid_mapping").strip()
        if mapping:
            key = mapping.split(":")[0].split()[0]
            gm = ds.variables.get(key)
            kind = attr(gm, "grid_mapping_name").strip().lower() if gm is not None else ""
            if gm is None:
                raise InputFileError(f"{path}: {name!r} names grid_mapping {mapping!r}, but the "
                                     "file has no such variable")
            if kind == "rotated_latitude_longitude":
                raise InputFileError(f"{path}: {name!r} is on a rotated-pole grid (grid_mapping "
                                     f"{key!r}: rotated_latitude_longitude); {SUPPORTED}")
            if kind != "latitude_longitude":
                raise InputFileError(f"{path}: {name!r} is on a projected grid (grid_mapping "
                                     f"{key!r}: {kind or 'no grid_mapping_name'}); {SUPPORTED}")


def _check_degrees(ds: netCDF4.Dataset, path: str, name: str, role: str) -> None:
    """A longitude/latitude axis must say it is in degrees: CF's units, or no units and the
    standard_name ``longitude``/``latitude``. Projected and rotated-pole axes are refused."""
    var = ds.variables[name]
    std = attr(var, "standard_name").strip().lower()
    units = attr(var, "units").strip()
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
        claimed = classify(ds, name)
        if role in ("lon", "lat") and claimed in ("lon", "lat") and claimed != role:
            raise InputFileError(f"{path}: {option} {name!r} is a "
                                 f"{'longitude' if claimed == 'lon' else 'latitude'} "
                                 f"(units {attr(var, 'units')!r}), not a "
                                 f"{'longitude' if role == 'lon' else 'latitude'}")
        shared = [d for d in var.dimensions if d in dims]
        if role == "time" and var.ndim == 0:
            if any(classify(ds, d) == "time" for d in dims if d in ds.variables):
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
            role = classify(ds, dim)
            if role:
                chosen = (role, dim)
        if chosen is None:
            # A dimension without a coordinate variable: find a 1-D or regular 2-D coordinate.
            for name, var in ds.variables.items():
                if dim in var.dimensions and name not in (u_name, v_name) and var.ndim <= 2:
                    role = classify(ds, name)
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
    names = attr(ds.variables[u_name], "coordinates").split()
    for name in names:
        var = ds.variables.get(name)
        if var is None or var.ndim != 2 or name in (a.variable for a in axes.values()):
            continue
        role = classify(ds, name)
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
        units = attr(var, "units")
        if role in ("lon", "lat"):
            _check_degrees(ds, path, name, role)
        if role == "lon":
            raw = _normalise_lon(raw)
        elif role == "lat" and (raw.min() < -90 or raw.max() > 90):
            raise InputFileError(f"{path}: latitude {name!r} leaves -90..90 "
                                 f"({raw.min():g}..{raw.max():g})")
        elif role == "depth":
            std = attr(var, "standard_name").lower()
            if std.startswith(("ocean_s_coordinate", "ocean_sigma", "ocean_double_sigma")):
                raise InputFileError(f"{path}: depth axis {name!r} is terrain-following "
                                     f"({std}); only depths in metres are supported")
            if units and units.strip().lower() not in DEPTH_UNITS:
                raise InputFileError(f"{path}: depth {name!r} has units {units!r}; expected metres")
            positive = attr(var, "positive").lower()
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

    times = snapshot_times(ds, path, roles, time_var, time)
    if "time" in roles:
        axes["time"] = AxisInfo("time", roles["time"][0], roles["time"][1],
                                np.arange(len(times), dtype=float))
    if len(set(times)) != len(times):
        raise InputFileError(f"{path}: repeated time steps ({', '.join(times)})")

    factors = []
    unit_names = []
    for name in (u_name, v_name):
        unit = units_override or attr(ds.variables[name], "units")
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


def open_regular_file(ds: netCDF4.Dataset, path: str, size: int,
                      options: ReaderOptions) -> CurrentFile:
    """Validate an open dataset as a regular longitude/latitude grid (the module docstring);
    the caller closes ``ds`` when this raises."""
    o = options
    return _describe(ds, path, size, o.u_var, o.v_var, o.lon_var, o.lat_var, o.depth_var,
                     o.time_var, o.time, o.units)


def _claims(ds: Any, options: ReaderOptions) -> bool:
    return True  # the fallback: a file no other format claims is read (or refused) here


FORMAT = Format("regular", _claims, open_regular_file)
