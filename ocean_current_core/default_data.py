"""The embedded default dataset: a synthetic, deterministic stand-in for CORA.

It lies on the paper's CORA grid (longitude 99.5..149.5 E, latitude -9.5..51.5 N at 0.5 deg,
35 levels from 2.5 m to 5500 m) and holds a wind-driven subtropical gyre with a Kuroshio-like
western boundary jet (a Stommel-type streamfunction), equatorial current bands, a few westward
drifting mesoscale eddies, speeds that decay with depth, a land mask (a mainland coast and
islands) and a seabed that shoals towards the coasts. It is **synthetic**: not observations, not
a reanalysis. It says so in its global attributes, and the catalog marks it ``synthetic``.

Generated at set-up (``make data``) by ``data/make_default_dataset.py``; nothing is downloaded.
"""

from __future__ import annotations

import datetime as _dt
import os
from collections.abc import Callable

import numpy as np

from .store import CurrentDatabase

LON = np.round(np.arange(99.5, 149.5 + 1e-9, 0.5), 3)
LAT = np.round(np.arange(-9.5, 51.5 + 1e-9, 0.5), 3)
DEPTH = np.array([2.5, 5, 7.5, 10, 15, 20, 25, 30, 35, 40, 45, 50, 60, 70, 80, 90, 100, 125,
                  150, 200, 250, 300, 400, 500, 600, 700, 800, 1000, 1200, 1500, 2000, 2500,
                  3000, 4000, 5500], dtype=np.float64)
MONTHS = ("2020-01", "2020-02", "2020-03")
FILL = -9999.0
R_EARTH = 6371393.0

# Islands as ellipses: (lon centre, lat centre, lon semi-axis, lat semi-axis), degrees.
ISLANDS = ((122.5, 12.5, 2.5, 6.0),    # Philippines
           (121.0, 23.7, 0.8, 1.5),    # Taiwan
           (114.0, 1.0, 4.5, 4.5),     # Borneo
           (102.0, -2.0, 3.0, 6.0),    # Sumatra
           (136.5, 35.5, 5.5, 2.2),    # Honshu
           (143.0, 43.5, 2.2, 1.6),    # Hokkaido
           (139.5, -5.0, 8.0, 3.5))    # New Guinea


def coast_longitude(lat: np.ndarray) -> np.ndarray:
    """Longitude of the mainland coast at each latitude (land lies west of it), degrees east."""
    return (105.0 + 4.0 / (1 + np.exp(-(lat - 8.0) / 2.0)) + 8.0 / (1 + np.exp(-(lat - 22.0) / 3.0))
            + 10.0 / (1 + np.exp(-(lat - 38.0) / 2.5)))


def land_mask(lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """True on land, shape (lat, lon)."""
    lo, la = np.meshgrid(lon, lat)
    land = lo < coast_longitude(la)
    for cx, cy, ax, ay in ISLANDS:
        land |= ((lo - cx) / ax) ** 2 + ((la - cy) / ay) ** 2 <= 1.0
    return land


def seabed_depth(lon: np.ndarray, lat: np.ndarray) -> np.ndarray:
    """Water depth in metres, shape (lat, lon): a shelf near land, an abyssal plain offshore."""
    land = land_mask(lon, lat)
    # Distance to the nearest land cell, in km, by a brute-force pass over land cells.
    lo, la = np.meshgrid(lon, lat)
    ly, lx = np.nonzero(land)
    dist = np.full(land.shape, 5000.0)
    for y0, x0 in zip(ly[::2], lx[::2]):
        d = np.hypot((lo - lon[x0]) * 111.0 * np.cos(np.radians(la)), (la - lat[y0]) * 111.0)
        np.minimum(dist, d, out=dist)
    shelf = 30.0 + 170.0 * np.clip(dist / 150.0, 0, 1)
    depth = shelf + 5400.0 * (1 - np.exp(-np.clip(dist - 100.0, 0, None) / 350.0))
    depth += 300.0 * np.sin(np.radians(lo * 7.0)) * np.cos(np.radians(la * 5.0))  # ridges
    depth = np.clip(depth, 20.0, 5600.0)
    depth[land] = 0.0
    return depth


_SEABED: list[np.ndarray] = []


def _default_seabed() -> np.ndarray:
    if not _SEABED:
        _SEABED.append(seabed_depth(LON, LAT))
    return _SEABED[0]


def velocity(month_index: int, lon: np.ndarray = LON, lat: np.ndarray = LAT,
             depth: np.ndarray = DEPTH) -> tuple[np.ndarray, np.ndarray]:
    """u, v in m/s of month ``month_index`` (0 = January 2020), shape (depth, lat, lon), NaN
    on land and below the seabed."""
    lo, la = np.meshgrid(lon, lat)
    season = 1.0 + 0.15 * np.cos(2 * np.pi * month_index / 12.0)
    # Subtropical gyre between 14 N and 46 N, western boundary at the coast, Stommel-like.
    x0 = coast_longitude(la)
    width = np.maximum(160.0 - x0, 1.0)
    x = np.clip((lo - x0) / width, 0.0, 1.0)
    y = np.clip((la - 14.0) / 32.0, 0.0, 1.0)
    delta = 0.045
    g = (1 - x) * (1 - np.exp(-x / delta))
    dg = -(1 - np.exp(-x / delta)) + (1 - x) * np.exp(-x / delta) / delta
    inside = (la >= 14.0) & (la <= 46.0)
    # psi = A sin^2(pi y) g(x): u = -dpsi/dy, v = dpsi/dx (per unit distance; scaled below),
    # both zero at the gyre's northern and southern edges, so the field is continuous there.
    m_per_x = width * 111e3 * np.cos(np.radians(la))
    m_per_y = 32.0 * 111e3
    u = np.where(inside, -np.pi * np.sin(2 * np.pi * y) * g / m_per_y, 0.0)
    v = np.where(inside, np.sin(np.pi * y) ** 2 * dg / m_per_x, 0.0)
    scale = 1.25 / np.nanmax(np.hypot(u, v))
    u, v = u * scale * season, v * scale * season
    # Equatorial bands: the North Equatorial Counter Current (east) and the South Equatorial
    # Current (west).
    u = u + 0.35 * np.exp(-((la - 6.5) / 1.8) ** 2) - 0.45 * np.exp(-((la - 0.5) / 2.2) ** 2)
    # Mesoscale eddies drifting west by about 1.1 deg a month.
    rng = np.random.default_rng(20240219)
    for _ in range(14):
        cx, cy = rng.uniform(128, 148), rng.uniform(15, 40)
        sign, radius, amp = rng.choice([-1, 1]), rng.uniform(0.8, 1.6), rng.uniform(0.15, 0.35)
        cx -= 1.1 * month_index
        dx = (lo - cx) * np.cos(np.radians(la))
        dy = la - cy
        e = amp * np.exp(-(dx ** 2 + dy ** 2) / (2 * radius ** 2))
        u = u - sign * e * dy / radius
        v = v + sign * e * dx / radius
    decay = 0.88 * np.exp(-depth / 450.0) + 0.12 * np.exp(-depth / 2500.0)
    # A weak deep return flow, opposite to the surface, below 1500 m.
    deep = -0.04 * np.clip((depth - 1500.0) / 2000.0, 0.0, 1.0)
    u3 = u[None] * (decay + deep)[:, None, None]
    v3 = v[None] * (decay + deep)[:, None, None]
    seabed = _default_seabed() if (lon is LON and lat is LAT) else seabed_depth(lon, lat)
    invalid = depth[:, None, None] > seabed[None]
    u3[invalid] = np.nan
    v3[invalid] = np.nan
    return u3, v3


def write_month(path: str, month_index: int, month: str | None = None) -> str:
    """Write month ``month_index`` of the default dataset as a CORA-style NetCDF file, dated
    the 15th of its own month, or of ``month`` (``YYYY-MM``) where one is given."""
    import netCDF4  # only when writing: the node imports this module to find the database

    u, v = velocity(month_index)
    month = month or MONTHS[month_index]
    with netCDF4.Dataset(path, "w", format="NETCDF4") as ds:
        ds.title = "SYNTHETIC CORA-like monthly currents (default dataset of ocean_current)"
        ds.synthetic = "true"
        ds.comment = ("SYNTHETIC DATA, not observations and not a reanalysis: a deterministic "
                      "wind-driven gyre with a Kuroshio-like western boundary jet, equatorial "
                      "bands and drifting eddies on the CORA 0.5 deg grid of the NW Pacific, "
                      "made by ocean_current_core.default_data for demos and tests.")
        ds.Conventions = "CF-1.8"
        ds.source = "ocean_current_core.default_data"
        ds.createDimension("time", None)
        ds.createDimension("depth", DEPTH.size)
        ds.createDimension("lat", LAT.size)
        ds.createDimension("lon", LON.size)
        t = ds.createVariable("time", "f8", ("time",))
        t.units = "days since 2000-01-01 00:00:00"
        t.calendar = "standard"
        t.standard_name = "time"
        t.axis = "T"
        y, m = int(month[:4]), int(month[5:])
        t[0] = (_dt.datetime(y, m, 15) - _dt.datetime(2000, 1, 1)).days
        for name, values, attrs in (
                ("depth", DEPTH, {"units": "m", "positive": "down", "axis": "Z",
                                  "standard_name": "depth"}),
                ("lat", LAT, {"units": "degrees_north", "axis": "Y",
                              "standard_name": "latitude"}),
                ("lon", LON, {"units": "degrees_east", "axis": "X",
                              "standard_name": "longitude"})):
            var = ds.createVariable(name, "f8", (name,))
            var.setncatts(attrs)
            var[:] = values
        for name, data, std in (("u", u, "eastward_sea_water_velocity"),
                                ("v", v, "northward_sea_water_velocity")):
            var = ds.createVariable(name, "f4", ("time", "depth", "lat", "lon"), zlib=True,
                                    complevel=4, fill_value=np.float32(FILL))
            var.units = "m s-1"
            var.standard_name = std
            var[0] = np.where(np.isfinite(data), data, FILL).astype(np.float32)
    return path


def data_dir() -> str:
    """Where the default dataset lives: ``$OCEAN_CURRENT_DATA_DIR``, else the ``data/`` folder of
    a source checkout, else ``~/.local/share/ocean_current``."""
    env = os.environ.get("OCEAN_CURRENT_DATA_DIR")
    if env:
        return env
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    checkout = os.path.join(root, "data")  # the checkout's data/, beside ocean_current_core/
    if os.path.isfile(os.path.join(checkout, "make_default_dataset.py")):
        return checkout
    return os.path.join(os.path.expanduser("~"), ".local", "share", "ocean_current")


def default_database_path() -> str:
    """Path of the default database (it may not exist yet: see :func:`ensure_default_database`)."""
    return os.path.join(data_dir(), "default_cora_synthetic.db")


def ensure_default_database(directory: str | None = None,
                            progress: Callable[[str], None] | None = None) -> str:
    """Generate the default NetCDF files and ingest them, unless the database exists already."""
    directory = directory or data_dir()
    db_path = os.path.join(directory, "default_cora_synthetic.db")
    if os.path.exists(db_path) and os.path.getsize(db_path) > 0:
        return db_path
    os.makedirs(directory, exist_ok=True)
    files = []
    for i, month in enumerate(MONTHS):
        path = os.path.join(directory, f"cora_synthetic_{month}.nc")
        if not os.path.exists(path):
            write_month(path + ".part", i)
            os.replace(path + ".part", path)
        files.append(path)
        if progress:
            progress(f"generated {path}")
    tmp = db_path + ".part"
    for suffix in ("", "-wal", "-shm"):
        if os.path.exists(tmp + suffix):
            os.remove(tmp + suffix)
    with CurrentDatabase(tmp, create=True) as db:
        db.ingest(files)
    os.replace(tmp, db_path)
    return db_path
