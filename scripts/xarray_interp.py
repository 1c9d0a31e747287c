"""xarray's own ``Dataset.interp`` on a Zarr store, what a Pangeo user writes, for ``make
bench-big`` (``benchmarks/bench_side.py``). Run with the python of a scratch venv that has
xarray, pandas and dask (never a dependency of this project: ``out/xarray-venv``).

``xarray.open_zarr(STORE)`` (dask-backed, its chunks the store's), one snapshot (``--isel
DIM=K``), then ``ds[["u", "v"]].interp(lon=xr.DataArray(lon, dims="p"), lat=..., depth=...,
method="linear")`` with vectorised points (indexers sharing the dimension ``p``) and
``.compute()`` (dask's default threaded scheduler). The points come from a .npy of shape
(3, n): lat, lon, depth (m). Writes u, v (shape (2, n), float64) to OUT (.npy) and prints one
JSON line: the times of opening and of interpolating, and the versions.

usage: xarray_interp.py STORE POINTS.npy OUT.npy [--isel DIM=K] [--names lon,lat,depth,u,v]
"""
import argparse
import json
import sys
import time
import warnings

import dask
import numpy as np
import xarray as xr
import zarr


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("store")
    p.add_argument("points")
    p.add_argument("out")
    p.add_argument("--isel", default="slot=0", help="the snapshot: DIM=INDEX (default slot=0)")
    p.add_argument("--names", default="lon,lat,depth,u,v",
                   help="the store's lon, lat, depth, u, v names (default: the project's)")
    a = p.parse_args()
    lon_name, lat_name, depth_name, u_name, v_name = a.names.split(",")
    dim, index = a.isel.split("=")
    lat, lon, depth = np.load(a.points)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zarr's note on consolidated metadata in Zarr v3
        ds = xr.open_zarr(a.store)
    sub = ds[[u_name, v_name]].isel({dim: int(index)})
    t1 = time.perf_counter()
    res = sub.interp({lon_name: xr.DataArray(lon, dims="p"),
                      lat_name: xr.DataArray(lat, dims="p"),
                      depth_name: xr.DataArray(depth, dims="p")}, method="linear").compute()
    t2 = time.perf_counter()
    u = np.asarray(res[u_name].values, dtype=np.float64)
    v = np.asarray(res[v_name].values, dtype=np.float64)
    np.save(a.out, np.stack([u, v]))
    print(json.dumps({"points": int(lat.size), "open_s": t1 - t0, "interp_s": t2 - t1,
                      "total_s": t2 - t0,
                      "valid": int((np.isfinite(u) & np.isfinite(v)).sum()),
                      "dask_chunks_u": [list(c)[:3] for c in ds[u_name].chunks][:4],
                      "xarray": xr.__version__, "dask": dask.__version__,
                      "zarr": zarr.__version__, "numpy": np.__version__}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
