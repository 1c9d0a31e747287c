"""OpenDrift's ROMS native reader timed on a ROMS file, for `make bench-grids` (run with the
python of a scratch venv that has opendrift; never a dependency of this project).

Points: random positions inside water cells of the rho grid (bilinear in the cells of
lon_rho/lat_rho), depths 0..50 m (OpenDrift's z is negative up). One point per call (median of
200 calls), then 10 000 points per call (median of 5). Prints one JSON line.
"""
import json
import statistics
import sys
import time

import netCDF4
import numpy as np
from opendrift.readers import reader_ROMS_native


def points(path, n, seed=0):
    with netCDF4.Dataset(path) as ds:
        lon, lat = ds["lon_rho"][:].filled(), ds["lat_rho"][:].filled()
        mask = ds["mask_rho"][:].filled()
    rng = np.random.default_rng(seed)
    wet = (mask[:-1, :-1] + mask[1:, :-1] + mask[:-1, 1:] + mask[1:, 1:]) == 4
    cells = np.argwhere(wet[1:-1, 1:-1]) + 1  # away from the edge rows/columns
    pick = cells[rng.integers(0, len(cells), n)]
    fx, fy = rng.uniform(0, 1, n), rng.uniform(0, 1, n)
    j, i = pick[:, 0], pick[:, 1]

    def bil(a):
        return ((1 - fx) * (1 - fy) * a[j, i] + fx * (1 - fy) * a[j, i + 1]
                + (1 - fx) * fy * a[j + 1, i] + fx * fy * a[j + 1, i + 1])
    return bil(lon), bil(lat), -rng.uniform(0, 50, n)


def main(path):
    r = reader_ROMS_native.Reader(path)
    names = ["x_sea_water_velocity", "y_sea_water_velocity"]
    one = points(path, 201, 1)
    many = points(path, 10000, 2)

    def call(lon, lat, z):
        return r.get_variables_interpolated(names, time=r.start_time, lon=lon, lat=lat, z=z)
    call(*(a[:1] for a in one))
    single = []
    for k in range(1, 201):
        t0 = time.perf_counter()
        call(*(a[k:k + 1] for a in one))
        single.append(time.perf_counter() - t0)
    batch = []
    for _ in range(6):
        t0 = time.perf_counter()
        call(*many)
        batch.append(time.perf_counter() - t0)
    import opendrift
    print(json.dumps({"opendrift": opendrift.__version__,
                      "single_median_us": statistics.median(single) * 1e6,
                      "batch_10000_points_per_s": 10000 / statistics.median(batch[1:])}))


if __name__ == "__main__":
    main(sys.argv[1])
