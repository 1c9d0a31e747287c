"""ROMS and CROCO native output: a curvilinear Arakawa C-grid on terrain-following s-levels,
turned into east/north currents at rho points with each column's own level depths.

* **Staggering.** A u-point ``i`` lies between rho points ``i`` and ``i + 1`` along xi, a
  v-point ``j`` between rho points ``j`` and ``j + 1`` along eta (0-based, as the arrays are
  stored). A full grid's u arrays are one shorter than rho along xi (L - 1); a subset cut with
  the same index range for every grid (the MET Norway Nordic files) has them as long as rho
  (L): both are accepted, anything else is refused. u and v are brought to rho points by
  averaging the two neighbours; where one neighbour is missing (the grid's edge) or masked,
  the rho point uses the one it has; with none it is invalid.
* **Validity** comes from the masks (``mask_rho``, ``mask_u``, ``mask_v``; from the history
  file or the ``--grid`` file, which is preferred for every grid variable it has);
  mask_u/mask_v derived from mask_rho where only it is given),
  not from fill values (the Nordic files' int16 ``u`` has an unusable ``_FillValue`` 1e37, so
  land decodes to 0.341 m/s; CROCO writes 0 on land).
* **Rotation** to east/north by ``angle`` (the angle between the xi axis and east):
  east = u cos(a) - v sin(a), north = u sin(a) + v cos(a). A file without ``angle`` has it
  computed from the rho points' positions along xi.
* **Depths** of each rho level from ROMS's transforms (``Vtransform`` 1 or 2, with ``h``,
  ``zeta``, ``hc``, ``s_rho`` and ``Cs_r``/``Cs_rho``, variables or global attributes), measured
  below the instantaneous surface: depth = zeta - z. Levels are stored shallowest first.
  Whether the shallowest level kept is the model's top level (``s_rho`` = -0.5/N, N from the
  ``s_w`` dimension or the global ``s_rho`` list) decides whether its value is held up to the
  surface (the CROCO test file kept the bottom three of 32: it is not).
* Names like ``sea_water_x_velocity_at_u_location`` are ROMS/CROCO conventions, not CF
  standard names. Position variables that are all zero (the Nordic files' ``lon_u``,
  ``lat_u``, ``lon_v``, ``lat_v``, ``lon_psi``) are placeholders and ignored (said once).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

import netCDF4
import numpy as np

from ..errors import InputFileError
from ..notes import say_once
from .classic import check_length
from .base import MAX_SPEED_M_S, Format, OpenFile, decode_times, velocity_factor
from .options import ReaderOptions

MODEL_DIMS = {"xi_u", "eta_u", "xi_v", "eta_v"}
H_TOLERANCE_M = 0.01       # |h(history) - h(grid)| allowed, plus 1e-4 of h
ANGLE_TOLERANCE_RAD = 0.05  # the file's angle against the one its positions give


def is_model_file(ds: netCDF4.Dataset, u_name: str | None) -> bool:
    """Whether a dataset is ROMS/CROCO native output (a C-grid velocity on s-levels)."""
    name = u_name or "u"
    var = ds.variables.get(name)
    if var is None or "s_rho" not in var.dimensions:
        return False
    return bool(MODEL_DIMS & set(var.dimensions)) or "xi_rho" in var.dimensions


def _plain(var: netCDF4.Variable, index: Any = Ellipsis) -> np.ndarray:
    """A variable's values as float64, unpacked by hand (scale_factor/add_offset), a usable
    _FillValue as NaN: netCDF4's own masking applies valid_min/max to packed values (the
    Nordic files' Cs_r would come out all masked)."""
    var.set_auto_maskandscale(False)
    raw = np.asarray(var[index])
    a = raw.astype(np.float64)
    fill = getattr(var, "_FillValue", None)
    if fill is not None and raw.dtype.kind in "fiu":
        f = float(np.asarray(fill).ravel()[0])
        if raw.dtype.kind == "f" or (np.isfinite(f) and np.iinfo(raw.dtype).min <= f
                                     <= np.iinfo(raw.dtype).max):
            a[raw == f] = np.nan  # representable: a real fill value (else unusable: ignored)
    a = a * float(getattr(var, "scale_factor", 1.0)) + float(getattr(var, "add_offset", 0.0))
    return a


def _param(ds: netCDF4.Dataset, name: str, path: str, *alts: str) -> np.ndarray | None:
    for n in (name, *alts):
        if n in ds.variables:
            return _plain(ds.variables[n])
        if n in ds.ncattrs():
            return np.atleast_1d(np.asarray(ds.getncattr(n), dtype=np.float64))
    return None


def s_level_z(vtransform: int, s: np.ndarray, cs: np.ndarray, hc: float, h: np.ndarray,
              zeta: np.ndarray) -> np.ndarray:
    """z (m, positive up) of the levels ``s``/``cs`` (levels first) at columns of depth ``h``
    with free surface ``zeta``: ROMS's Vtransform 1 or 2."""
    s = s.reshape(-1, *([1] * h.ndim))
    cs = cs.reshape(-1, *([1] * h.ndim))
    if vtransform == 1:
        z0 = hc * s + (h - hc) * cs
        return z0 + zeta * (1.0 + z0 / h)
    z0 = (hc * s + h * cs) / (hc + h)
    return zeta + (zeta + h) * z0


def to_rho(values: np.ndarray, mask: np.ndarray, axis: int, n_rho: int) -> np.ndarray:
    """C-grid values (…, n) along ``axis`` (-1: xi for u, -2: eta for v) at rho points: the
    mean of the valid neighbours (point k-1 and k), one where only one is valid or present,
    NaN with none. ``mask`` (same trailing shape) says which points are valid."""
    vals = np.moveaxis(values, axis, -1)
    m = np.moveaxis(np.broadcast_to(mask, values.shape), axis, -1) & np.isfinite(vals)
    n = vals.shape[-1]
    if n not in (n_rho - 1, n_rho):
        raise AssertionError(n)
    x = np.where(m, vals, 0.0)
    total = np.zeros(vals.shape[:-1] + (n_rho,))
    count = np.zeros_like(total)
    # point k lies between rho k and k + 1: it is rho k's second and rho k+1's first neighbour
    total[..., :n] += x
    count[..., :n] += m
    total[..., 1:n + 1] += x[..., :n_rho - 1]
    count[..., 1:n + 1] += m[..., :n_rho - 1]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(count > 0, total / count, np.nan)
    return np.moveaxis(out, -1, axis)


def angle_from_positions(lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """The angle (radians) between the xi axis and east at each rho point, from the positions
    of its neighbours along xi (centred differences; one-sided at the edges)."""
    dlon = np.gradient(np.unwrap(np.radians(lon), axis=1), axis=1)
    dlat = np.gradient(np.radians(lat), axis=1)
    return np.arctan2(dlat, dlon * np.cos(np.radians(lat)))


@dataclass
class ModelFile(OpenFile):
    """A validated ROMS/CROCO history file (with its grid file); ``read_step(i)`` gives east
    and north at rho points, ``step_depth(i)`` each column's level depths; ``lon``/``lat`` are
    (eta_rho, xi_rho)."""

    grid_path: str | None
    held_above: bool
    vtransform: int
    hc: float
    s_rho: np.ndarray
    cs_r: np.ndarray
    h: np.ndarray
    angle: np.ndarray
    mask_u: np.ndarray
    mask_v: np.ndarray
    mask_rho: np.ndarray
    time_dim: str | None
    _factors: tuple[float, float] = (1.0, 1.0)

    @property
    def depth(self) -> np.ndarray:
        """The level depths of the first time step (for the catalog)."""
        return self.step_depth(0)

    def grid_description(self) -> dict:
        """JSON-able summary of the grid, for the catalog."""
        depth = self.step_depth(0)
        return {"layout": "curvilinear", "vertical": "s-levels",
                "lon": {"n": int(self.lon.shape[1]), "min": float(self.lon.min()),
                        "max": float(self.lon.max())},
                "lat": {"n": int(self.lon.shape[0]), "min": float(self.lat.min()),
                        "max": float(self.lat.max())},
                "depth": {"n": int(self.s_rho.size), "min": float(depth.min()),
                          "max": float(depth.max())},
                "Vtransform": self.vtransform, "hc": self.hc, "held_above": self.held_above,
                "grid_file": self.grid_path}

    def _step(self, name: str, index: int) -> np.ndarray:
        var = self._ds.variables[name]
        sel = tuple(index if d == self.time_dim else slice(None) for d in var.dimensions)
        return _plain(var, sel)

    def step_depth(self, index: int) -> np.ndarray:
        """Depths (m, positive down, below the instantaneous surface) of each rho level,
        shape (levels, eta, xi), shallowest level first."""
        zeta = np.zeros_like(self.h)
        if "zeta" in self._ds.variables:
            zeta = np.nan_to_num(self._step("zeta", index), nan=0.0)
        else:
            say_once(f"nozeta:{self.path}", f"{self.path}: no zeta: depths with the free "
                     "surface at 0 m")
        z = s_level_z(self.vtransform, self.s_rho, self.cs_r, self.hc, self.h, zeta)
        return np.ascontiguousarray((zeta[None] - z)[::-1])

    def read_step(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """East and north (m/s) at rho points, (levels, eta, xi) shallowest first, NaN
        invalid."""
        try:
            u = self._step(self.u_name, index) * self._factors[0]
            v = self._step(self.v_name, index) * self._factors[1]
        except (OSError, RuntimeError, ValueError, IndexError) as exc:
            raise InputFileError(f"{self.path}: cannot read the velocity data ({exc})") from None
        ny, nx = self.lon.shape
        for name, a, m in ((self.u_name, u, self.mask_u), (self.v_name, v, self.mask_v)):
            fast = (np.abs(np.where(m, a, 0.0)) > MAX_SPEED_M_S)
            if fast.any():
                raise InputFileError(
                    f"{self.path}: {int(fast.sum())} value(s) of {name!r} in time step {index} "
                    f"exceed {MAX_SPEED_M_S:g} m/s at water points: not a current")
        ur = to_rho(u, self.mask_u, -1, nx)
        vr = to_rho(v, self.mask_v, -2, ny)
        c, s = np.cos(self.angle), np.sin(self.angle)
        east = ur * c - vr * s
        north = ur * s + vr * c
        bad = ~(np.isfinite(east) & np.isfinite(north)) | ~self.mask_rho[None]
        east[bad] = np.nan
        north[bad] = np.nan
        return np.ascontiguousarray(east[::-1]), np.ascontiguousarray(north[::-1])


def _find2d(sources: list[tuple[str, netCDF4.Dataset]], name: str, shape: tuple[int, int] | None
            ) -> tuple[np.ndarray, str] | None:
    """The first usable copy of a 2-D grid variable: (values, file); all-zero position
    placeholders are skipped (said once)."""
    for where, ds in sources:
        if name not in ds.variables:
            continue
        a = _plain(ds.variables[name])
        if a.ndim > 2:
            a = a.reshape(a.shape[-2:]) if a.size == a.shape[-2] * a.shape[-1] else a[0]
        if name.startswith(("lon_", "lat_")) and a.size and np.all(a == 0):
            say_once(f"placeholder:{where}", f"{where}: {name} (and others) are all zero: "
                     "placeholders, not positions; ignored")
            continue
        if shape is not None and a.shape != shape:
            raise InputFileError(f"{where}: {name!r} has shape {a.shape}, the rho grid is "
                                 f"{shape}")
        return a, where
    return None


def _dims_of(path: str, var: netCDF4.Variable) -> tuple[str | None, tuple[int, int]]:
    dims = var.dimensions
    if len(dims) not in (3, 4) or dims[-3] != "s_rho":
        raise InputFileError(f"{path}: {var.name!r} has dimensions {dims}; a ROMS/CROCO "
                             "velocity is ([time,] s_rho, eta, xi)")
    return (dims[0] if len(dims) == 4 else None), tuple(var.shape[-2:])  # type: ignore


def _check_same_grid(path: str, grid_path: str, ds: netCDF4.Dataset, grd: netCDF4.Dataset,
                     rho: tuple[int, int]) -> None:
    """A grid file must describe the history file's grid: the same rho shape, ``h`` within
    a small tolerance, and positions within a small part of a cell where both have them."""
    for name in ("mask_rho", "h", "lon_rho", "lat_rho", "angle"):
        if name in grd.variables and tuple(grd.variables[name].shape[-2:]) != rho:
            raise InputFileError(f"{path}: the grid file {grid_path} does not match: its "
                                 f"{name!r} is {tuple(grd.variables[name].shape[-2:])}, the "
                                 f"history file's rho grid {rho}")
    if "h" in ds.variables and "h" in grd.variables:
        a, b = _plain(ds.variables["h"]), _plain(grd.variables["h"])
        diff = np.abs(a - b)
        tol = H_TOLERANCE_M + 1e-4 * np.abs(b)
        if np.any(diff > tol):
            k = np.unravel_index(int(np.argmax(diff - tol)), diff.shape)
            raise InputFileError(f"{path}: the grid file {grid_path} does not match: h is "
                                 f"{a[k]:.6g} m in the history file and {b[k]:.6g} m in the "
                                 f"grid file at rho point {tuple(int(x) for x in k)}")
    his = _find2d([(path, ds)], "lon_rho", rho), _find2d([(path, ds)], "lat_rho", rho)
    grd_pos = _find2d([(grid_path, grd)], "lon_rho", rho), _find2d([(grid_path, grd)],
                                                                   "lat_rho", rho)
    if all(x is not None for x in (*his, *grd_pos)):
        lon_a, lat_a = his[0][0], his[1][0]  # type: ignore[index]
        lon_b, lat_b = grd_pos[0][0], grd_pos[1][0]  # type: ignore[index]
        cell = max(float(np.median(np.abs(np.diff(lat_b, axis=0)))) if rho[0] > 1 else 0.0,
                   float(np.median(np.abs(np.diff(lon_b, axis=1)))) if rho[1] > 1 else 0.0)
        off = np.hypot((lon_a - lon_b + 180.0) % 360.0 - 180.0, lat_a - lat_b)
        if np.any(off > 0.5 * cell):
            k = np.unravel_index(int(np.argmax(off)), off.shape)
            raise InputFileError(f"{path}: the grid file {grid_path} does not match: rho point "
                                 f"{tuple(int(x) for x in k)} is at ({lat_a[k]:.6g}, "
                                 f"{lon_a[k]:.6g}) in the history file and ({lat_b[k]:.6g}, "
                                 f"{lon_b[k]:.6g}) in the grid file")


def _model_times(ds: netCDF4.Dataset, path: str, time_dim: str | None,
                 time_origin: str | None, steps: int) -> list[str]:
    if time_dim is None:
        raise InputFileError(f"{path}: the velocity has no time dimension")
    names = [n for n, v in ds.variables.items() if v.dimensions == (time_dim,)]
    names.sort(key=lambda n: (n != time_dim, n not in ("ocean_time", "time")))
    if not names:
        raise InputFileError(f"{path}: no time variable along {time_dim!r}")
    var = ds.variables[names[0]]
    units = str(getattr(var, "units", ""))
    values = _plain(var)
    if " since " in units.lower():
        if time_origin is not None:
            raise InputFileError(f"{path}: --time-origin given, but time {var.name!r} has its "
                                 f"own reference date ({units!r})")
        return decode_times(var, values, path)
    if time_origin is None:
        raise InputFileError(f"{path}: time {var.name!r} has units {units!r} and no reference "
                             "date ('<unit> since <date>'); give the model's start with "
                             "--time-origin ISO (e.g. --time-origin 2000-01-01T00:00:00Z)")
    from ..times import iso, parse_iso
    try:
        origin = iso(parse_iso(time_origin)).replace("T", " ").rstrip("Z")
    except ValueError as exc:
        raise InputFileError(f"{path}: --time-origin: {exc}") from None

    class _Units:  # the file's time with the origin the user gave
        name = var.name

        def getncattr(self, key: str) -> str:
            return {"units": f"{units} since {origin}", "calendar": "standard"}[key]

        def ncattrs(self) -> list[str]:
            return ["units", "calendar"]
    return decode_times(_Units(), values, path)  # type: ignore[arg-type]


def open_model_file(ds: netCDF4.Dataset, path: str, *, grid: str | None = None,
                    time_origin: str | None = None, u_var: str | None = None,
                    v_var: str | None = None) -> ModelFile:
    """Validate an open ROMS/CROCO history file (and its ``grid`` file; see the module
    docstring); the caller closes ``ds`` when this raises. Every refusal is one line naming
    the file."""
    grd = None
    try:
        if grid is not None:
            if not os.path.isfile(grid):
                raise InputFileError(f"{path}: --grid {grid}: no such file")
            short = check_length(grid)
            if short is not None:
                raise InputFileError(f"{path}: --grid {short}")
            try:
                grd = netCDF4.Dataset(grid, "r")
            except (OSError, RuntimeError, ValueError) as exc:
                raise InputFileError(f"{path}: --grid {grid}: not a readable NetCDF file "
                                     f"({exc})") from None
        return _describe_model(ds, grd, path, grid, time_origin, u_var or "u", v_var or "v")
    except (OSError, RuntimeError, ValueError, KeyError, IndexError) as exc:
        raise InputFileError(f"{path}: cannot read the model file's layout ({exc})") from None
    finally:
        if grd is not None:
            grd.close()


def _describe_model(ds: netCDF4.Dataset, grd: netCDF4.Dataset | None, path: str,
                    grid: str | None, time_origin: str | None, u_name: str, v_name: str
                    ) -> ModelFile:
    for name in (u_name, v_name):
        if name not in ds.variables:
            raise InputFileError(f"{path}: no variable {name!r} (a ROMS/CROCO velocity)")
    uvar, vvar = ds.variables[u_name], ds.variables[v_name]
    tdim, ushape = _dims_of(path, uvar)
    tdim_v, vshape = _dims_of(path, vvar)
    # The grid file first: its grid variables are the model's own (a history file's h is often
    # a float32 copy); the two were checked to agree.
    sources: list[tuple[str, netCDF4.Dataset]] = \
        ([(str(grid), grd)] if grd is not None else []) + [(path, ds)]
    found = {n: _find2d(sources, n, None) for n in ("lon_rho", "lat_rho")}
    rho_ref = next((ds_.variables[n].shape[-2:] for _, ds_ in sources[::-1]
                    for n in ("mask_rho", "h", "lon_rho") if n in ds_.variables), None)
    if rho_ref is None:
        raise InputFileError(f"{path}: no rho-point grid (mask_rho, h or lon_rho) in the file"
                             f"{' or its grid file' if grid else '; give the grid with --grid'}")
    rho = (int(rho_ref[0]), int(rho_ref[1]))
    if grd is not None:
        _check_same_grid(path, grid, ds, grd, rho)  # type: ignore[arg-type]
    if found["lon_rho"] is None or found["lat_rho"] is None:
        where = f" in it or {grid}" if grid else "; give the grid file with --grid"
        raise InputFileError(f"{path}: no lon_rho/lat_rho positions{where}")
    lon, lat = found["lon_rho"][0], found["lat_rho"][0]
    if lon.shape != rho or lat.shape != rho:
        raise InputFileError(f"{path}: lon_rho/lat_rho are {lon.shape}, the rho grid {rho}")
    ny, nx = rho
    if ushape not in ((ny, nx - 1), (ny, nx)):
        raise InputFileError(f"{path}: {u_name!r} is {ushape} horizontally: on a C-grid of "
                             f"{ny} x {nx} rho points a u array is ({ny}, {nx - 1}) or, cut "
                             f"with the rho index range, ({ny}, {nx})")
    if vshape not in ((ny - 1, nx), (ny, nx)):
        raise InputFileError(f"{path}: {v_name!r} is {vshape} horizontally: on a C-grid of "
                             f"{ny} x {nx} rho points a v array is ({ny - 1}, {nx}) or, cut "
                             f"with the rho index range, ({ny}, {nx})")
    if uvar.shape[-3] != vvar.shape[-3] or tdim != tdim_v:
        raise InputFileError(f"{path}: {u_name!r} and {v_name!r} differ in levels or time")
    mrho = _find2d(sources, "mask_rho", rho)
    mask_rho = (mrho[0] > 0.5) if mrho is not None else np.ones(rho, bool)
    masks, found_any = [], mrho is not None
    for name, shape, derive in (
            ("mask_u", ushape, lambda m: np.concatenate([m[:, :-1] & m[:, 1:], m[:, -1:]],
                                                        axis=1)[:, :ushape[1]]),
            ("mask_v", vshape, lambda m: np.concatenate([m[:-1] & m[1:], m[-1:]],
                                                        axis=0)[:vshape[0]])):
        got = _find2d(sources, name, shape)
        found_any = found_any or got is not None
        masks.append(got[0] > 0.5 if got is not None else derive(mask_rho))
    if not found_any:
        say_once(f"nomask:{path}", f"{path}: no masks: validity from the values alone")
    hv = _find2d(sources, "h", rho)
    if hv is None:
        raise InputFileError(f"{path}: no bathymetry h (needed for the s-level depths)")
    h = hv[0]
    av = _find2d(sources, "angle", rho)
    if nx < 2 and av is None:
        raise InputFileError(f"{path}: no angle, and one rho point along xi gives no way to "
                             "compute it")
    computed = angle_from_positions(lon, lat) if nx >= 2 else None
    if av is None:
        say_once(f"angle:{path}", f"{path}: no angle: computed from lon_rho/lat_rho")
        angle = angle_from_positions(lon, lat)
    else:
        angle = av[0]
        if computed is not None:
            off = np.abs((angle - computed + np.pi) % (2 * np.pi) - np.pi)
            if np.nanmax(off) > ANGLE_TOLERANCE_RAD:
                k = np.unravel_index(int(np.nanargmax(off)), off.shape)
                raise InputFileError(f"{av[1]}: angle {angle[k]:.4f} rad at rho point "
                                     f"{tuple(int(x) for x in k)} disagrees with the "
                                     f"{computed[k]:.4f} rad its lon_rho/lat_rho give")
    nz = int(uvar.shape[-3])
    s_rho = _param(ds, "s_rho", path)
    cs = _param(ds, "Cs_r", path, "Cs_rho")
    if s_rho is None or cs is None or s_rho.size != nz or cs.size != nz:
        raise InputFileError(f"{path}: s_rho and Cs_r/Cs_rho with {nz} values are needed for "
                             "the s-level depths")
    hc_v = _param(ds, "hc", path)
    vt = _param(ds, "Vtransform", path)
    if vt is None and "VertCoordType" in ds.ncattrs():
        vt = np.array([2.0 if str(ds.getncattr("VertCoordType")).upper() == "NEW" else 1.0])
    if hc_v is None or vt is None:
        raise InputFileError(f"{path}: no {'hc' if hc_v is None else 'Vtransform'} (variable "
                             "or global attribute)")
    vtransform = int(round(float(vt.ravel()[0])))
    if vtransform not in (1, 2):
        raise InputFileError(f"{path}: Vtransform {vtransform}: only ROMS's 1 and 2 exist")
    n_model = len(ds.dimensions["s_w"]) - 1 if "s_w" in ds.dimensions else \
        (np.size(ds.getncattr("s_rho")) if "s_rho" in ds.ncattrs() else nz)
    held = bool(abs(float(np.max(s_rho)) + 0.5 / n_model) < 1e-6)
    if not held:
        say_once(f"partial:{path}", f"{path}: the shallowest level kept (s_rho "
                 f"{float(np.max(s_rho)):g}) is not the model's top level (of {n_model}): no "
                 "current above it")
    times = _model_times(ds, path, tdim, time_origin, int(uvar.shape[0]) if tdim else 1)
    units = [str(getattr(var, "units", "")) for var in (uvar, vvar)]
    factors = (velocity_factor(units[0], f"{path}: {u_name!r}"),
               velocity_factor(units[1], f"{path}: {v_name!r}"))
    attributes = {k: str(ds.getncattr(k))[:2000] for k in ds.ncattrs()}
    order = np.argsort(s_rho)  # bottom first, as ROMS stores them
    return ModelFile(
        path=os.path.abspath(path), grid_path=os.path.abspath(grid) if grid else None,
        u_name=u_name, v_name=v_name, u_units=units[0], v_units=units[1], lon=lon, lat=lat,
        times=times, attributes=attributes, size_bytes=os.path.getsize(path),
        held_above=held, vtransform=vtransform, hc=float(hc_v.ravel()[0]),
        s_rho=s_rho[order], cs_r=cs[order], h=h, angle=angle, mask_u=masks[0], mask_v=masks[1],
        mask_rho=mask_rho, time_dim=tdim, _ds=ds, _factors=factors)


def _claims(ds: Any, options: ReaderOptions) -> bool:
    return is_model_file(ds, options.u_var)


def _open(ds: Any, path: str, size: int, options: ReaderOptions) -> ModelFile:
    o = options
    given = [opt for opt, x in (("--lon-var", o.lon_var), ("--lat-var", o.lat_var),
                                ("--depth-var", o.depth_var), ("--time-var", o.time_var),
                                ("--time", o.time), ("--units", o.units), ("--crs", o.crs)) if x]
    if given:
        raise InputFileError(f"{path}: a ROMS/CROCO file: {', '.join(given)} do not apply "
                             "(its grid, levels and units come from the file; a time "
                             "without a date takes --time-origin)")
    return open_model_file(ds, path, grid=o.grid, time_origin=o.time_origin, u_var=o.u_var,
                           v_var=o.v_var)


def _refuse_unclaimed(path: str, options: ReaderOptions) -> None:
    """``--grid`` and ``--time-origin`` on a file that is not a model's are refused."""
    if options.grid is not None or options.time_origin is not None:
        raise InputFileError(f"{path}: --grid and --time-origin are for ROMS/CROCO model "
                             "files; this is not one")


FORMAT = Format("roms", _claims, _open, _refuse_unclaimed,
                unpaired="ROMS/CROCO components from two files are not supported (their "
                "history file holds both)")
