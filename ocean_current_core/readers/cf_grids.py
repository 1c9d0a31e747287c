"""CF files on grids that are not regular in longitude/latitude: projected grids with a
``grid_mapping`` (polar stereographic, Lambert conformal, Mercator, rotated pole, ... as pyproj
reads CF), and curvilinear grids with 2-D latitude/longitude (NEMO's ``nav_lat``/``nav_lon``).

* **Positions** come from the file's 2-D latitude/longitude where it has them; on a projected
  grid they are checked against pyproj's projection of x/y and must agree within a cell (the
  file is refused naming the point and both positions otherwise); without them the projection
  gives them.
* **Components.** Eastward/northward components are taken as they are. Components along the
  grid's axes (CF ``x_sea_water_velocity``/``y_sea_water_velocity``, also spelled
  ``sea_water_x_velocity``) are turned to east/north with the local directions of the grid's
  x and y axes: from the projection (the azimuths, on the projection's ellipsoid, of the
  images of small steps along x and along y: right for projections that are not conformal
  too), or, without one, from the positions of the neighbouring points along x and along y.
* An unknown ``grid_mapping`` (a name pyproj cannot turn into a CRS) is refused in one line.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

import netCDF4
import numpy as np

from ..errors import InputFileError
from .base import (EAST_STANDARD_NAMES, LAT_UNITS, LON_UNITS, MAX_SPEED_M_S,
                   NORTH_STANDARD_NAMES, X_STANDARD_NAMES, Y_STANDARD_NAMES, Format, OpenFile,
                   classify, snapshot_times, velocity_factor)
from .options import ReaderOptions
PROJECTED_AXES = ("projection_x_coordinate", "projection_y_coordinate", "grid_longitude",
                  "grid_latitude")
LENGTH_UNITS = {"m": 1.0, "meter": 1.0, "meters": 1.0, "metre": 1.0, "metres": 1.0,
                "km": 1000.0, "kilometer": 1000.0, "kilometers": 1000.0, "kilometre": 1000.0,
                "kilometres": 1000.0}
EARTH_RADIUS_M = 6371008.8


def _attr(var: Any, name: str) -> str:
    return str(getattr(var, name, "")).strip()


def _std(var: Any) -> str:
    return _attr(var, "standard_name").lower()


def _mapping(ds: netCDF4.Dataset, var: netCDF4.Variable) -> netCDF4.Variable | None:
    key = _attr(var, "grid_mapping").split(":")[0].split()
    if not key:
        return None
    gm = ds.variables.get(key[0])
    if gm is None:
        return None
    return None if _attr(gm, "grid_mapping_name").lower() == "latitude_longitude" else gm


def _latlon_2d(ds: netCDF4.Dataset, var: netCDF4.Variable) -> tuple[str, str] | None:
    """The 2-D latitude/longitude of a variable (``coordinates``, then usual names)."""
    names = _attr(var, "coordinates").split() + ["lat", "lon", "latitude", "longitude",
                                                  "nav_lat", "nav_lon"]
    dims = var.dimensions[-2:]
    lat = lon = None
    for n in names:
        v = ds.variables.get(n)
        if v is None or v.ndim != 2 or tuple(v.dimensions) != tuple(dims):
            continue
        units, std = _attr(v, "units").strip().lower(), _std(v)
        if lat is None and (std == "latitude" or units in LAT_UNITS):
            lat = n
        elif lon is None and (std == "longitude" or units in LON_UNITS):
            lon = n
    return (lat, lon) if lat and lon else None


def _degrees(var: Any) -> bool:
    """Whether a coordinate says it is a longitude or latitude in degrees (the regular
    reader's rule: CF's spellings of the units, or the standard name)."""
    return _std(var) in ("longitude", "latitude") or \
        _attr(var, "units").strip().lower() in LON_UNITS | LAT_UNITS


def is_cf_grid(ds: netCDF4.Dataset, u_name: str) -> bool:
    """Whether the velocity is on a projected grid or has 2-D positions varying along both of
    its horizontal dimensions (a curvilinear CF grid)."""
    var = ds.variables.get(u_name)
    if var is None or var.ndim < 2:
        return False
    if _mapping(ds, var) is not None:
        return True
    if any(_std(ds.variables[d]) in PROJECTED_AXES for d in var.dimensions[-2:]
           if d in ds.variables):
        return True
    if any(_degrees(ds.variables[d]) for d in var.dimensions[-2:] if d in ds.variables):
        return False  # 1-D longitude/latitude axes: the regular reader (which checks 2-D
        # coordinates against them)
    found = _latlon_2d(ds, var)
    if found is None:
        return False
    a = np.ma.filled(np.ma.asarray(ds.variables[found[0]][:]).astype(np.float64), np.nan)
    return bool(np.nanstd(np.diff(a, axis=1)) > 1e-6 or np.nanmax(np.abs(np.diff(a, axis=1)))
                > 1e-6)


def _pick(ds: netCDF4.Dataset, path: str, explicit: str | None, std_names: tuple[str, ...],
          what: str, option: str) -> str | None:
    if explicit:
        if explicit not in ds.variables:
            raise InputFileError(f"{path}: {option} {explicit!r}: no such variable")
        return explicit
    found = [n for n, v in ds.variables.items() if _std(v) in std_names and v.ndim >= 2]
    if len(found) > 1:
        raise InputFileError(f"{path}: several {what} variables ({', '.join(found)}); choose "
                             f"one with {option} NAME")
    return found[0] if found else None


def haversine_m(lat1: np.ndarray, lon1: np.ndarray, lat2: np.ndarray, lon2: np.ndarray
                ) -> np.ndarray:
    """Great-circle distance in metres (spherical Earth)."""
    p1, p2 = np.radians(lat1), np.radians(lat2)
    h = np.sin((p2 - p1) / 2) ** 2 + np.cos(p1) * np.cos(p2) * \
        np.sin(np.radians(lon2 - lon1) / 2) ** 2
    return 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(np.clip(h, 0.0, 1.0)))


def _directions(lat: np.ndarray, lon0: np.ndarray, lat0: np.ndarray, lon1: np.ndarray,
                lat1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit (east, north) of the step from (lat0, lon0) to (lat1, lon1)."""
    de = ((lon1 - lon0 + 180.0) % 360.0 - 180.0) * np.cos(np.radians(lat))
    dn = lat1 - lat0
    n = np.hypot(de, dn)
    with np.errstate(invalid="ignore", divide="ignore"):
        return de / n, dn / n


@dataclass
class GridFile(OpenFile):
    """A validated CF file on a projected or curvilinear grid (a CurrentFile's interface)."""

    depth: np.ndarray
    mapping: str
    grid_relative: bool
    axes_en: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]  # x east/north, y east/north
    _dims: dict[str, str | None] = field(default_factory=dict)
    _flip: bool = False
    _factors: tuple[float, float] = (1.0, 1.0)
    held_above: bool = True
    crs_record: dict[str, str] = field(default_factory=dict)  # crs (WKT), crs_source, crs_given

    def grid_description(self) -> dict:
        """JSON-able summary of the grid, for the catalog (with the CRS as WKT, where it came
        from, and the ``--crs`` given, on a projected grid)."""
        return {"layout": "curvilinear", "mapping": self.mapping, **self.crs_record,
                "grid_relative_components": self.grid_relative,
                "lon": {"n": int(self.lon.shape[1]), "min": float(self.lon.min()),
                        "max": float(self.lon.max())},
                "lat": {"n": int(self.lon.shape[0]), "min": float(self.lat.min()),
                        "max": float(self.lat.max())},
                "depth": {"n": int(self.depth.size), "min": float(self.depth.min()),
                          "max": float(self.depth.max())},
                "depth_levels": [float(x) for x in self.depth]}

    def step_depth(self, index: int) -> np.ndarray:
        """The depth levels (shared by every column)."""
        return self.depth

    def _read(self, name: str, index: int) -> np.ndarray:
        var = self._ds.variables[name]
        var.set_auto_maskandscale(True)
        sel: list[Any] = []
        for d in var.dimensions:
            if d == self._dims.get("time"):
                sel.append(index)
            elif d in (self._dims.get("depth"), self._dims["y"], self._dims["x"]):
                sel.append(slice(None))
            else:
                sel.append(0)
        a = np.ma.filled(np.ma.asarray(var[tuple(sel)]).astype(np.float64), np.nan)
        kept = [d for d in var.dimensions if d in (self._dims.get("depth"), self._dims["y"],
                                                    self._dims["x"])]
        if self._dims.get("depth") is None:
            a = a[None]
            kept = ["_"] + kept
        order = (self._dims.get("depth") or "_", str(self._dims["y"]), str(self._dims["x"]))
        a = np.transpose(a, [kept.index(d) for d in order])
        return np.ascontiguousarray(a[::-1] if self._flip else a)

    def read_step(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """East and north (m/s), (depth, y, x), NaN invalid."""
        try:
            u = self._read(self.u_name, index) * self._factors[0]
            v = self._read(self.v_name, index) * self._factors[1]
        except (OSError, RuntimeError, ValueError, IndexError) as exc:
            raise InputFileError(f"{self.path}: cannot read the velocity data ({exc})") from None
        for name, a in ((self.u_name, u), (self.v_name, v)):
            if np.nanmax(np.abs(a), initial=0.0) > MAX_SPEED_M_S:
                raise InputFileError(f"{self.path}: values of {name!r} in time step {index} "
                                     f"exceed {MAX_SPEED_M_S:g} m/s: not a current; an "
                                     "undeclared fill value?")
        if self.grid_relative:
            xe, xn, ye, yn = self.axes_en
            u, v = u * xe + v * ye, u * xn + v * yn
        bad = ~(np.isfinite(u) & np.isfinite(v))
        u[bad] = np.nan
        v[bad] = np.nan
        return u, v


def candidate(ds: netCDF4.Dataset, u_var: str | None) -> str | None:
    """The variable that would be the eastward (or grid-x) component."""
    if u_var:
        return u_var if u_var in ds.variables else None
    for names in (EAST_STANDARD_NAMES, X_STANDARD_NAMES):
        for n, v in ds.variables.items():
            if _std(v) in names and v.ndim >= 2:
                return n
    return None


# Where a file can say its CRS besides the CF grid-mapping attributes: WKT (CF 1.7 ``crs_wkt``,
# GDAL's ``spatial_ref``) on the grid-mapping variable, a PROJ string on the grid-mapping
# variable, the data variable or the file (MET Norway, ROMS tools).
WKT_ATTRS = ("crs_wkt", "spatial_ref")
PROJ4_ATTRS = ("proj4", "proj4_string", "proj4text")
# CF attributes that give the earth figure; without any, pyproj takes WGS84.
FIGURE_ATTRS = ("earth_radius", "semi_major_axis", "semi_minor_axis", "inverse_flattening",
                "reference_ellipsoid_name", "horizontal_datum_name")
# Two statements of the grid's projection agree when they put every grid point within this
# fraction of a cell of each other (equivalent definitions agree to well under a metre).
CRS_AGREEMENT_CELLS = 0.01


@dataclass
class _Said:
    """One statement of the grid's CRS: where the file (or the user) says it, and what."""

    where: str
    text: str
    crs: Any


def _cf_attrs(gm: netCDF4.Variable) -> dict[str, Any]:
    attrs = {k: gm.getncattr(k) for k in gm.ncattrs()}
    return {k: (v.item() if hasattr(v, "item") and np.size(v) == 1 else
                (list(np.ravel(v)) if hasattr(v, "shape") else v)) for k, v in attrs.items()}


def _has_figure(attrs: dict[str, Any]) -> bool:
    named = str(attrs.get("geographic_crs_name", "")).strip().lower()
    return any(k in attrs for k in FIGURE_ATTRS) or named not in ("", "unknown", "undefined")


def _first_line(exc: Exception) -> str:
    return (str(exc).splitlines() or [type(exc).__name__])[0]


def _proj_text(crs: Any) -> str:
    """A CRS as a PROJ string, for messages (WKT would not fit on one line)."""
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return " ".join(x for x in str(crs.to_proj4()).split() if x not in
                            ("+no_defs", "+type=crs"))
        except Exception:  # a CRS with no PROJ string form
            return str(crs.name)


def _parse_crs(path: str, where: str, text: str) -> Any:
    """A CRS from any pyproj input (EPSG code, PROJ string, WKT); a bound CRS (``+towgs84``)
    is taken as the CRS it is bound from (positions are on its own datum)."""
    import pyproj
    try:
        crs = pyproj.CRS.from_user_input(text)
    except Exception as exc:  # pyproj raises several kinds for what it cannot read
        raise InputFileError(f"{path}: {where} {text[:120]!r} is not a CRS pyproj reads "
                             f"({_first_line(exc)})") from None
    if crs.is_bound and crs.source_crs is not None:
        crs = crs.source_crs
    if not (crs.is_projected or crs.is_geographic):
        raise InputFileError(f"{path}: {where} {text[:120]!r} is a {crs.type_name}, not a "
                             "projected or geographic CRS")
    return crs


def _other_statements(ds: netCDF4.Dataset, path: str, var: netCDF4.Variable,
                      gm: netCDF4.Variable | None) -> list[_Said]:
    """The CRS as the file says it besides the CF attributes: WKT on the grid-mapping
    variable, PROJ strings on it, on the data variable or global."""
    found: list[_Said] = []
    places: list[tuple[str, Any, tuple[str, ...]]] = []
    if gm is not None:
        places.append((f"of {gm.name!r}", gm, WKT_ATTRS + PROJ4_ATTRS))
    places += [(f"of {var.name!r}", var, PROJ4_ATTRS), ("(global)", ds, PROJ4_ATTRS)]
    for label, holder, keys in places:
        for key in keys:
            text = _attr(holder, key)
            if text:
                where = f"{key} {label}"
                crs = _parse_crs(path, where, text)
                found.append(_Said(where, text if key in PROJ4_ATTRS else _proj_text(crs), crs))
    return found


def _cf_statement(ds: netCDF4.Dataset, path: str, gm: netCDF4.Variable,
                  others: list[_Said]) -> tuple[_Said | None, str]:
    """The CRS from the CF attributes, its earth figure completed from the first other
    statement where they give none; and how the figure was taken. None (with the reason)
    when the attributes are no CRS pyproj knows."""
    import pyproj
    attrs = {k: v for k, v in _cf_attrs(gm).items() if k not in WKT_ATTRS + PROJ4_ATTRS}
    name = _attr(gm, "grid_mapping_name") or "no grid_mapping_name"
    figure = "given"
    if not _has_figure(attrs):
        source = next((o for o in others if o.crs.ellipsoid is not None), None)
        if source is not None:
            e = source.crs.ellipsoid
            attrs["semi_major_axis"] = float(e.semi_major_metre)
            attrs["semi_minor_axis"] = float(e.semi_minor_metre)
            figure = f"from {source.where}"
        else:
            figure = "not given: WGS84 taken"
    try:
        crs = pyproj.CRS.from_cf(attrs)
    except Exception as exc:  # pyproj raises several kinds for an unknown or incomplete one
        return None, (f"grid_mapping {gm.name!r} ({name}) is not a projection pyproj knows "
                      f"({_first_line(exc)})")
    return _Said(f"the grid_mapping {gm.name!r} attributes", _proj_text(crs), crs), figure


def _grid_crs(ds: netCDF4.Dataset, path: str, var: netCDF4.Variable,
              gm: netCDF4.Variable | None, option: str | None, projected: bool
              ) -> tuple[_Said, list[_Said], str] | None:
    """The grid's CRS, the other statements of it that must agree with it, and where its earth
    figure came from: ``--crs`` over everything; else the CF grid-mapping attributes (their
    figure completed from a WKT or PROJ statement where they give none); else (no CF mapping
    pyproj knows) the file's WKT or PROJ statement. None: the file states no projection (and
    ``projected``, its axes being projection coordinates, does not let a PROJ string on the
    variable or the file stand for one)."""
    if option is not None:
        crs = _parse_crs(path, "--crs", option)
        return _Said("--crs", option, crs), [], "from --crs"
    if gm is None and not projected:
        return None
    others = _other_statements(ds, path, var, gm)
    cf, how = _cf_statement(ds, path, gm, others) if gm is not None else (None, "")
    if cf is not None:
        return cf, others, how
    if others:
        return others[0], others[1:], f"from {others[0].where}"
    if gm is not None:
        raise InputFileError(f"{path}: {how}; give the projection with --crs")
    return None


def _geodetic(crs: Any) -> Any:
    """The longitude/latitude a CRS's coordinates are of: for a rotated pole (a derived
    geographic CRS, its own geodetic CRS) the unrotated one it derives from."""
    return crs.source_crs if crs.is_derived and crs.source_crs is not None else \
        crs.geodetic_crs


def _lonlat(crs: Any, X: np.ndarray, Y: np.ndarray, angular: bool) -> tuple[np.ndarray,
                                                                            np.ndarray]:
    """Positions (degrees) of grid coordinates X/Y (metres; degrees when angular) by ``crs``
    (whose axes may be in another length unit: km, feet)."""
    import pyproj
    scale = 1.0 if angular else float(crs.axis_info[0].unit_conversion_factor or 1.0)
    t = pyproj.Transformer.from_crs(crs, _geodetic(crs), always_xy=True)
    return t.transform(X / scale, Y / scale)


def _check_agreement(path: str, a: _Said, b: _Said, X: np.ndarray, Y: np.ndarray,
                     angular: bool, cell_m: float) -> None:
    """Two statements of the CRS must put the grid's points at the same places (within
    CRS_AGREEMENT_CELLS of a cell), else the file is refused naming both."""
    step = (max(1, X.shape[0] // 8), max(1, X.shape[1] // 8))
    xs = np.concatenate([X[::step[0], ::step[1]].ravel(), X[[0, 0, -1, -1], [0, -1, 0, -1]]])
    ys = np.concatenate([Y[::step[0], ::step[1]].ravel(), Y[[0, 0, -1, -1], [0, -1, 0, -1]]])
    with np.errstate(invalid="ignore"):
        lon1, lat1 = _lonlat(a.crs, xs, ys, angular)
        lon2, lat2 = _lonlat(b.crs, xs, ys, angular)
    off = haversine_m(np.asarray(lat1), np.asarray(lon1), np.asarray(lat2), np.asarray(lon2))
    tol = CRS_AGREEMENT_CELLS * cell_m
    if not np.all(np.isfinite(off)) or float(np.max(off)) > tol:
        k = int(np.argmax(np.where(np.isfinite(off), off, np.inf)))
        apart = "cannot be compared (a point outside one of them)" if not np.isfinite(off[k]) \
            else f"put grid point x={xs[k]:.6g}, y={ys[k]:.6g} {off[k] / 1000:.3g} km apart"
        raise InputFileError(
            f"{path}: {a.where} ({a.text}) and {b.where} ({b.text}) disagree: they {apart} "
            f"(more than {tol:.3g} m); correct the file or choose the projection with --crs")


def _axis_values(ds: netCDF4.Dataset, path: str, dim: str, angular: bool) -> np.ndarray:
    v = ds.variables.get(dim)
    if v is None:
        raise InputFileError(f"{path}: dimension {dim!r} has no coordinate variable (the "
                             "projection's x/y)")
    a = np.ma.filled(np.ma.asarray(v[:]).astype(np.float64), np.nan)
    if not np.all(np.isfinite(a)):
        raise InputFileError(f"{path}: coordinate {dim!r} has values that are not finite")
    if angular:
        return a
    units = _attr(v, "units").lower()
    if units not in LENGTH_UNITS:
        raise InputFileError(f"{path}: projection coordinate {dim!r} has units "
                             f"{_attr(v, 'units')!r}; expected m or km")
    return a * LENGTH_UNITS[units]


def open_cf_grid_file(ds: netCDF4.Dataset, path: str, *, u_var: str | None = None,
                      v_var: str | None = None, time_var: str | None = None,
                      time: str | None = None, units: str | None = None,
                      crs: str | None = None, size: int | None = None) -> GridFile:
    """Validate an open CF dataset on a projected or curvilinear grid (module docstring).
    ``crs`` (any pyproj input) is the grid's CRS whatever the file says; ``size`` the file's
    length in bytes (default: that of ``path``)."""
    from ..curvilinear import CurvilinearGrid
    from ..errors import GridError
    u_name = _pick(ds, path, u_var, EAST_STANDARD_NAMES, "eastward", "--u-var")
    v_name = _pick(ds, path, v_var, NORTH_STANDARD_NAMES, "northward", "--v-var")
    if u_name is None and v_name is None:
        u_name = _pick(ds, path, None, X_STANDARD_NAMES, "grid-x", "--u-var")
        v_name = _pick(ds, path, None, Y_STANDARD_NAMES, "grid-y", "--v-var")
    if u_name is None or v_name is None:
        raise InputFileError(f"{path}: no pair of velocity components (eastward/northward or "
                             "x_/y_sea_water_velocity); map them with --u-var/--v-var")
    uvar, vvar = ds.variables[u_name], ds.variables[v_name]
    rel = [_std(x) in X_STANDARD_NAMES + Y_STANDARD_NAMES for x in (uvar, vvar)]
    if rel[0] != rel[1]:
        raise InputFileError(f"{path}: {u_name!r} and {v_name!r}: one is grid-relative, the "
                             "other eastward/northward")
    if uvar.dimensions != vvar.dimensions:
        raise InputFileError(f"{path}: {u_name!r} and {v_name!r} are on different dimensions "
                             f"({uvar.dimensions} and {vvar.dimensions})")
    y_dim, x_dim = uvar.dimensions[-2:]
    dims: dict[str, str | None] = {"x": x_dim, "y": y_dim, "time": None, "depth": None}
    for d in uvar.dimensions[:-2]:
        role = classify(ds, d) if d in ds.variables else None  # the regular reader's rule
        role = role if role in ("time", "depth") else None
        if role is None or dims[role] is not None:
            if len(ds.dimensions[d]) != 1:
                raise InputFileError(f"{path}: dimension {d!r} of {u_name!r} is neither time "
                                     "nor depth")
            continue
        dims[role] = d
    gm = _mapping(ds, uvar)
    pos = _latlon_2d(ds, uvar)
    file_lat = file_lon = None
    if pos is not None:
        file_lat = np.ma.filled(np.ma.asarray(ds.variables[pos[0]][:]).astype(float), np.nan)
        file_lon = np.ma.filled(np.ma.asarray(ds.variables[pos[1]][:]).astype(float), np.nan)
    projected_axes = any(_std(ds.variables[d]) in PROJECTED_AXES for d in (x_dim, y_dim)
                         if d in ds.variables)
    stated = _grid_crs(ds, path, uvar, gm, crs, projected_axes or crs is not None)
    if stated is None and projected_axes:
        raise InputFileError(f"{path}: {x_dim!r}/{y_dim!r} are projection coordinates but "
                             f"{u_name!r} names no grid_mapping saying which projection; give "
                             "it with --crs (an EPSG code, PROJ string or WKT)")
    crs_record: dict[str, str] = {}
    if stated is not None:
        said, checks, figure = stated
        import pyproj
        # Rotated-pole coordinates are angles (degrees), the others lengths (m, km).
        angular = bool(said.crs.is_geographic) or (gm is not None and crs is None and (
            _attr(gm, "grid_mapping_name").lower() == "rotated_latitude_longitude" or
            (x_dim in ds.variables and _std(ds.variables[x_dim]) == "grid_longitude")))
        if crs is not None and not angular:
            for d in (x_dim, y_dim):
                if d in ds.variables and _degrees(ds.variables[d]):
                    raise InputFileError(f"{path}: --crs {crs!r} is a projection, but {d!r} "
                                         f"is in degrees ({_attr(ds.variables[d], 'units')}), "
                                         "not a projection coordinate (m or km)")
        xs, ys = _axis_values(ds, path, x_dim, angular), _axis_values(ds, path, y_dim, angular)
        X, Y = np.meshgrid(xs, ys)
        step = float(np.median(np.abs(np.concatenate([np.diff(xs), np.diff(ys)]))))
        cell_m = step * (111_195.0 if angular else 1.0)
        for other in checks:
            _check_agreement(path, said, other, X, Y, angular, cell_m)
        plon, plat = _lonlat(said.crs, X, Y, angular)
        by = f"--crs {crs!r}" if crs is not None else repr(gm.name) if gm is not None else \
            said.where
        if file_lat is not None:
            off = haversine_m(file_lat, file_lon, plat, plon)  # type: ignore[arg-type]
            if not np.all(np.isfinite(off)) or np.nanmax(off) > cell_m:
                k = np.unravel_index(int(np.nanargmax(np.where(np.isfinite(off), off,
                                                               np.inf))), off.shape)
                raise InputFileError(
                    f"{path}: {pos[0]}/{pos[1]} and the projection of {x_dim}/{y_dim} by "  # type: ignore[index]
                    f"{by} disagree at point {tuple(int(x) for x in k)}: "
                    f"({file_lat[k]:.5f}, {file_lon[k]:.5f}) against ({plat[k]:.5f}, "  # type: ignore[index]
                    f"{plon[k]:.5f}), {off[k] / 1000:.3g} km apart, more than a cell "
                    f"({cell_m / 1000:.3g} km); the projection's earth figure: {figure}")
            lat, lon = file_lat, np.asarray(file_lon)
        else:
            lat, lon = plat, plon
        eps = 1e-3 * step
        # A rotated pole turns the sphere: its axes are at right angles on a sphere, so their
        # directions are taken on one (on the ellipsoid they would be 3e-4 rad askew).
        geod = pyproj.Geod(a=6371229.0, b=6371229.0) if angular else \
            (said.crs.get_geod() or pyproj.Geod(ellps="WGS84"))
        azimuths = []
        for dx, dy in ((eps, 0.0), (0.0, eps)):  # the images of small steps along x and y
            lon1, lat1 = _lonlat(said.crs, X + dx, Y + dy, angular)
            azimuths.append(np.radians(geod.inv(plon, plat, lon1, lat1)[0]))
        xe, xn = np.sin(azimuths[0]), np.cos(azimuths[0])
        ye, yn = np.sin(azimuths[1]), np.cos(azimuths[1])
        if crs is not None:
            mapping = f"--crs {crs}"
        elif gm is not None and said.where.startswith("the grid_mapping"):
            mapping = f"{gm.name}: {_attr(gm, 'grid_mapping_name')}" + \
                ("" if figure == "given" else f" (earth figure {figure})")
        else:
            mapping = said.where
        crs_record = {"crs": said.crs.to_wkt(), "crs_source": mapping}
        if crs is not None:
            crs_record["crs_given"] = crs
    else:
        if file_lat is None:
            raise InputFileError(f"{path}: no 2-D latitude/longitude for {u_name!r}")
        lat, lon = file_lat, np.asarray(file_lon)
        gy, gx = np.gradient(lat)
        ly, lx = np.gradient(np.degrees(np.unwrap(np.radians(lon), axis=1)))
        xe, xn = _directions(lat, np.zeros_like(lat), np.zeros_like(lat), lx, gx)
        ye, yn = _directions(lat, np.zeros_like(lat), np.zeros_like(lat), ly, gy)
        mapping = "none (2-D latitude/longitude)"
    try:
        CurvilinearGrid(lon, lat)
    except GridError as exc:
        raise InputFileError(f"{path}: the 2-D positions are not a usable grid ({exc})") from None
    if dims["depth"] is not None:
        dvar = ds.variables[dims["depth"]]
        depth = np.ma.filled(np.ma.asarray(dvar[:]).astype(np.float64), np.nan)
        if _attr(dvar, "positive").lower() == "up":
            depth = -depth
        if _attr(dvar, "units").lower() not in LENGTH_UNITS or \
                LENGTH_UNITS[_attr(dvar, "units").lower()] != 1.0:
            raise InputFileError(f"{path}: depth {dims['depth']!r} has units "
                                 f"{_attr(dvar, 'units')!r}; expected m")
    else:
        depth = np.array([0.0])
    flip = bool(depth.size > 1 and depth[0] > depth[-1])
    depth = depth[::-1].copy() if flip else depth
    if not np.all(np.isfinite(depth)) or (depth.size > 1 and not np.all(np.diff(depth) > 0)):
        raise InputFileError(f"{path}: depth levels are not finite and strictly monotonic")
    tdim = dims["time"]
    roles = {"time": (tdim, tdim)} if tdim is not None and tdim in ds.variables else {}
    times = snapshot_times(ds, path, roles, time_var, time)
    unit_names = [units or _attr(x, "units") for x in (uvar, vvar)]
    factors = (velocity_factor(unit_names[0], f"{path}: {u_name!r}"),
               velocity_factor(unit_names[1], f"{path}: {v_name!r}"))
    return GridFile(path=os.path.abspath(path), u_name=u_name, v_name=v_name,
                    u_units=unit_names[0], v_units=unit_names[1], lon=np.asarray(lon),
                    lat=np.asarray(lat), depth=depth, times=times,
                    attributes={k: str(ds.getncattr(k))[:2000] for k in ds.ncattrs()},
                    size_bytes=os.path.getsize(path) if size is None else size, mapping=mapping,
                    grid_relative=rel[0], axes_en=(xe, xn, ye, yn), _ds=ds, _dims=dims,
                    _flip=flip, _factors=factors, crs_record=crs_record)


def _claims(ds: Any, options: ReaderOptions) -> bool:
    """Mine: a velocity with a CF standard name (eastward or grid-x) on a projected or
    curvilinear grid, or any such velocity given ``--crs``; not with ``--lon-var``/``--lat-var``,
    which map a regular longitude/latitude grid."""
    name = candidate(ds, options.u_var)
    return name is not None and not (options.lon_var or options.lat_var) and \
        (options.crs is not None or is_cf_grid(ds, name))


def _open(ds: Any, path: str, size: int, options: ReaderOptions) -> GridFile:
    o = options
    return open_cf_grid_file(ds, path, u_var=o.u_var, v_var=o.v_var, time_var=o.time_var,
                             time=o.time, units=o.units, crs=o.crs, size=size)


def _refuse_unclaimed(path: str, options: ReaderOptions) -> None:
    """``--crs`` on a file this reader does not take is refused, saying why."""
    if options.crs is not None:
        raise InputFileError(
            f"{path}: --crs is for projected grids (x/y coordinates in m or km): "
            + ("not with --lon-var/--lat-var, which map a longitude/latitude grid"
               if options.lon_var or options.lat_var else "no component with a CF standard "
               "name (eastward_ or x_sea_water_velocity) to read on one; name it with --u-var"))


FORMAT = Format("cf_grids", _claims, _open, _refuse_unclaimed)
