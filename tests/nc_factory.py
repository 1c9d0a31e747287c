"""Small NetCDF files for the tests, written with netCDF4 in a test's tmp_path."""

from __future__ import annotations

import netCDF4
import numpy as np


def write_grid(path, *, lon=None, lat=None, depth=None, times=(0.0,), u=None, v=None,
               names=("lon", "lat", "depth", "time"), uv_names=("u", "v"),
               order=("time", "depth", "lat", "lon"), units="m s-1",
               time_units="days since 2000-01-01", calendar="standard",
               coord_attrs=None, uv_attrs=None, dtype="f4", fill=None, time_mode="dim",
               global_attrs=None, v_present=True):
    """Write a gridded u/v file. Data are given as (time, depth, lat, lon) arrays; ``order``
    chooses the dimension order in the file; ``time_mode`` is 'dim', 'scalar' or 'none'."""
    lon = np.asarray(lon if lon is not None else [10.0, 11.0, 12.0, 13.0])
    lat = np.asarray(lat if lat is not None else [40.0, 41.0, 42.0])
    depth = np.asarray(depth if depth is not None else [0.0, 10.0, 50.0])
    nt = len(times)
    shape = (nt, depth.size, lat.size, lon.size)
    rng = np.random.default_rng(1)
    if u is None:
        u = rng.normal(0, 0.3, shape)
    if v is None:
        v = rng.normal(0, 0.3, shape)
    role_name = dict(zip(("lon", "lat", "depth", "time"), names))
    coord_attrs = coord_attrs or {}
    defaults = {
        "lon": {"units": "degrees_east", "standard_name": "longitude"},
        "lat": {"units": "degrees_north", "standard_name": "latitude"},
        "depth": {"units": "m", "positive": "down"},
        "time": {"units": time_units, "calendar": calendar},
    }
    with netCDF4.Dataset(path, "w") as ds:
        for key, value in (global_attrs or {}).items():
            ds.setncattr(key, value)
        sizes = {"lon": lon.size, "lat": lat.size, "depth": depth.size, "time": nt}
        dims_in_file = [r for r in order if not (r == "time" and time_mode != "dim")]
        for r in dims_in_file:
            ds.createDimension(role_name[r], sizes[r])
        for r, values in (("lon", lon), ("lat", lat), ("depth", depth)):
            var = ds.createVariable(role_name[r], "f8", (role_name[r],))
            var.setncatts(coord_attrs.get(r, defaults[r]))
            var[:] = values
        if time_mode == "dim":
            t = ds.createVariable(role_name["time"], "f8", (role_name["time"],))
            t.setncatts(coord_attrs.get("time", defaults["time"]))
            t[:] = np.asarray(times)
        elif time_mode == "scalar":
            t = ds.createVariable(role_name["time"], "f8", ())
            t.setncatts(coord_attrs.get("time", defaults["time"]))
            t.assignValue(times[0])
        dims = tuple(role_name[r] for r in dims_in_file)
        perm = [("time", "depth", "lat", "lon").index(r) for r in order]
        for name, data, present in ((uv_names[0], u, True), (uv_names[1], v, v_present)):
            if not present:
                continue
            kwargs = {"fill_value": fill} if fill is not None else {}
            var = ds.createVariable(name, dtype, dims, **kwargs)
            attrs = (uv_attrs or {}).get(name, {"units": units} if units else {})
            for key, value in attrs.items():
                if key not in ("scale_factor", "add_offset"):
                    var.setncattr(key, value)
            if "scale_factor" in attrs:
                var.scale_factor = attrs["scale_factor"]
                var.add_offset = attrs.get("add_offset", 0.0)
            arr = np.transpose(np.asarray(data), perm)
            if time_mode != "dim":
                arr = np.take(arr, 0, axis=list(order).index("time"))
            var[:] = np.ma.masked_invalid(arr)
    return path


def month_file(tmp_path, name, days, value=None, shape=(3, 3, 4)):
    """A file of ``len(days)`` snapshots on a (depth, lat, lon) grid of ``shape``."""
    nz, ny, nx = shape
    full = (len(days), *shape)
    u = np.random.default_rng(len(days)).normal(0, 0.3, full) if value is None \
        else np.full(full, value)
    return str(write_grid(tmp_path / name, times=days, u=u, v=-u,
                          lon=10.0 + np.arange(nx), lat=40.0 + 0.5 * np.arange(ny),
                          depth=[0.0, 10.0, 50.0] if nz == 3 else 5.0 * np.arange(nz)))


def global_file(tmp_path, name="g.nc"):
    """A global grid of 18 columns (20 degrees apart: the seam cell is 340 -> 360), 4 rows and
    3 levels, with a current that varies across the seam."""
    lon = np.arange(0.0, 360.0, 20.0)
    lat = np.array([-10.0, 0.0, 10.0, 20.0])
    depth = np.array([0.0, 50.0, 200.0])
    x = lon[None, None, None, :] + 0 * lat[None, None, :, None] + 0 * depth[None, :, None, None]
    u = np.cos(np.radians(x)) * (1 + 0.1 * lat[None, None, :, None])
    return write_grid(tmp_path / name, lon=lon, lat=lat, depth=depth, u=u, v=0.5 * u,
                      dtype="f8")
