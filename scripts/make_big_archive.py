"""Generate the SYNTHETIC global 1/12 degree, 50-level archives of ``make bench-big`` (never
committed; written under out/bench-big): the project's own layout (Zarr v3, 64 x 64 columns a
tile, every level) and the CMEMS ARCO ``geoChunked`` layout (Zarr v2, time 3 x elevation 2 x
lat 32 x lon 64, float32 with the netCDF fill 9.969e36 on land). Written chunk by chunk: a
global field is never in memory whole.

usage: make_big_archive.py OUT_DIR [--days 3] [--layouts own,geo]
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import sys
import time

import numpy as np

NX, NY, NZ = 4320, 2041, 50
LON = -180.0 + np.arange(NX) / 12.0
LAT = -80.0 + np.arange(NY) / 12.0
# The CMEMS GLO12 depth axis's shape: 0.494 m .. 5727.9 m over 50 levels.
DEPTH = 0.494 + (5727.9 - 0.494) * (np.linspace(0.0, 1.0, NZ) ** 2.4)
FILL = np.float32(9.969209968386869e36)


def _land(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    return (np.sin(1.7 * x) * np.cos(2.3 * y) > 0.62) | (np.abs(np.degrees(y)) > 78.0)


def land(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """Where the synthetic continents stand (degrees in, elementwise)."""
    return _land(np.radians(lat), np.radians(lon))


def field(day: int, lat: np.ndarray, lon: np.ndarray, depth: np.ndarray):
    """Smooth gyres, a western boundary current, eddies drifting with the day; land where a
    few continents stand, the seabed where the water is shallower than the level."""
    y, x = np.meshgrid(np.radians(lat), np.radians(lon), indexing="ij")
    z = depth[:, None, None]
    u = (0.4 * np.cos(3 * y) * np.sin(2 * x + 0.05 * day) + 0.2 * np.sin(9 * x - y * 7 + day)
         * np.cos(5 * y)) * np.exp(-z / 900.0)
    v = (0.3 * np.sin(2 * y) * np.cos(3 * x - 0.04 * day) + 0.15 * np.cos(11 * y + x)) * \
        np.exp(-z / 1100.0)
    ground = _land(y, x)
    bottom = 1200.0 + 4200.0 * (0.5 + 0.5 * np.cos(4.1 * x) * np.sin(3.3 * y))
    invalid = ground[None] | (z > bottom[None])
    u, v = u.astype(np.float32), v.astype(np.float32)
    u[invalid] = np.nan
    v[invalid] = np.nan
    return u, v


def own(path: str, days: int) -> None:
    import zarr

    from ocean_current_core.archive.layout import FORMAT, FORMAT_VERSION
    from ocean_current_core.archive.writer import commit
    g = zarr.open_group(path, mode="w", zarr_format=3)
    for name, values in (("lon", LON), ("lat", LAT), ("depth", DEPTH)):
        a = g.create_array(name, shape=values.shape, dtype="f8")
        a[:] = values
    arrays = {name: g.create_array(name, shape=(days, NZ, NY, NX), dtype="f4",
                                   chunks=(1, NZ, 64, 64), fill_value=np.nan,
                                   attributes={"units": "m s-1"}) for name in ("u", "v")}
    snapshots, cells = {}, {}
    for day in range(days):
        t = (dt.datetime(2024, 1, 1) + dt.timedelta(days=day)).strftime("%Y-%m-%dT%H:%M:%SZ")
        n = 0
        for j0 in range(0, NY, 64):
            for i0 in range(0, NX, 64):
                u, v = field(day, LAT[j0:j0 + 64], LON[i0:i0 + 64], DEPTH)
                arrays["u"][day, :, j0:j0 + 64, i0:i0 + 64] = u
                arrays["v"][day, :, j0:j0 + 64, i0:i0 + 64] = v
                n += int(np.isfinite(u).sum())
        snapshots[t], cells[t] = day, n
        print(f"own: day {day + 1}/{days} written", file=sys.stderr, flush=True)
    commit(path, {"format": FORMAT, "format_version": FORMAT_VERSION,
                   "snapshots": snapshots, "valid_cells": cells,
                   "catalog": {"sources": [{"name": "SYNTHETIC global 1/12 degree",
                                            "path": "", "sha256": "", "times": list(snapshots),
                                            "variables": ["u", "v"],
                                            "units": ["m s-1", "m s-1"], "synthetic": True,
                                            "attributes": {"synthetic": "true"}}]}})


def geo(path: str, days: int) -> None:
    import zarr
    g = zarr.open_group(path, mode="w", zarr_format=2)
    g.attrs.update({"title": "SYNTHETIC global 1/12 degree currents in the CMEMS geoChunked "
                             "layout", "synthetic": "true"})
    hours = np.array([(dt.datetime(2024, 1, 1) - dt.datetime(1950, 1, 1)).total_seconds()
                      / 3600.0 + 24.0 * d for d in range(days)])
    for name, values, attrs in (
            ("time", hours, {"units": "hours since 1950-01-01", "calendar": "gregorian"}),
            ("elevation", -DEPTH[::-1], {"units": "m", "positive": "up"}),
            ("latitude", LAT, {"units": "degrees_north"}),
            ("longitude", LON, {"units": "degrees_east"})):
        a = g.create_array(name, shape=values.shape, dtype="f8", chunks=values.shape,
                           attributes={**attrs, "_ARRAY_DIMENSIONS": [name]})
        a[:] = values
    arrays = {}
    for name, std in (("uo", "eastward_sea_water_velocity"),
                      ("vo", "northward_sea_water_velocity")):
        arrays[name] = g.create_array(
            name, shape=(days, NZ, NY, NX), dtype="f4", chunks=(days, 2, 32, 64),
            fill_value=FILL, attributes={"_ARRAY_DIMENSIONS": ["time", "elevation", "latitude",
                                                               "longitude"],
                                         "standard_name": std, "units": "m s-1"})
    for j0 in range(0, NY, 32):
        for i0 in range(0, NX, 64):
            us, vs = zip(*(field(d, LAT[j0:j0 + 32], LON[i0:i0 + 64], DEPTH)
                           for d in range(days)))
            for name, stack in (("uo", us), ("vo", vs)):
                block = np.stack(stack)[:, ::-1]  # elevation ascending = depth descending
                arrays[name][:, :, j0:j0 + 32, i0:i0 + 64] = np.where(np.isfinite(block),
                                                                      block, FILL)
        if j0 % 320 == 0:
            print(f"geo: rows {j0}/{NY}", file=sys.stderr, flush=True)
    zarr.consolidate_metadata(path)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("out")
    p.add_argument("--days", type=int, default=3)
    p.add_argument("--layouts", default="own,geo")
    a = p.parse_args()
    os.makedirs(a.out, exist_ok=True)
    report = {}
    for layout in a.layouts.split(","):
        path = os.path.join(a.out, f"{layout}.zarr")
        done = os.path.join(a.out, f"{layout}.done")
        if os.path.exists(done):
            print(f"{path}: there already", file=sys.stderr)
            continue
        t0 = time.perf_counter()
        (own if layout == "own" else geo)(path, a.days)
        seconds = time.perf_counter() - t0
        size = sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(path)
                   for f in fs)
        report[layout] = {"seconds": seconds, "bytes": size,
                          "cells_per_s": NX * NY * NZ * a.days / seconds}
        with open(done, "w") as fh:
            json.dump(report[layout], fh)
        print(f"{path}: {size / 1e9:.2f} GB in {seconds:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
