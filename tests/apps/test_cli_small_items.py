"""Issue 20's smaller items of the command line, each failing before its fix: the batch's
Parquet metadata time, the profile's direction line through north, a float start outside the
data, one exit rule for query and batch, curvilinear "outside" messages, hemispheres in text
output, and the axes named by what they are."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from nc_factory import write_grid

from ocean_current_core import CurrentDatabase
from ocean_current_core.apps.figures import direction_line, profile_axes
from ocean_current_core.apps.positions import (axes_label, labelled, latitude, longitude,
                                               position)
from ocean_current_core.curvilinear import CurvilinearGrid
from ocean_current_core.errors import OutOfDomainError

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CLI = [sys.executable, "-W", "error", "-m", "ocean_current_core.apps.cli"]


def cli(*args):
    return subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)


class Ran:
    """A command run in this process (quicker than a process for commands that draw nothing):
    its status, stdout and stderr."""

    def __init__(self, capsys, *args) -> None:
        from ocean_current_core.apps.cli import main
        capsys.readouterr()
        self.returncode = main([str(x) for x in args])
        self.stdout, self.stderr = capsys.readouterr()


def one_error_line(proc) -> str:
    assert "Traceback" not in proc.stderr and "Warning" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    return lines[0]


@pytest.fixture(scope="module")
def south_west_db(tmp_path_factory):
    """Three daily snapshots off Argentina (south and west), the current turning through
    north with depth (320 degrees at the surface, 40 at 200 m), land in one corner."""
    tmp = tmp_path_factory.mktemp("sw")
    lon = -60.0 + 0.25 * np.arange(8)
    lat = -36.0 + 0.25 * np.arange(6)
    depth = np.array([0.0, 25.0, 50.0, 100.0, 150.0, 200.0])
    theta = np.radians(np.linspace(-40.0, 40.0, depth.size))[None, :, None, None]
    speed = 0.3 + 0.0 * np.zeros((3, depth.size, lat.size, lon.size))
    u, v = speed * np.sin(theta), speed * np.cos(theta)
    u[:, :, -2:, -2:] = np.nan
    nc = write_grid(tmp / "sw.nc", lon=lon, lat=lat, depth=depth, times=(0.0, 1.0, 2.0), u=u,
                    v=v, dtype="f8")
    path = tmp / "sw.db"
    with CurrentDatabase(path, create=True) as db:
        db.ingest([str(nc)])
    return str(path)


# ------------------------------------------------------------------ Parquet metadata time
def test_batch_metadata_names_the_snapshot_used_when_time_is_left_out(capsys, south_west_db,
                                                                      tmp_path):
    pts = tmp_path / "p.parquet"
    pq.write_table(pa.table({"lat": [-35.5], "lon": [-59.5], "depth": [10.0]}), pts)
    out = tmp_path / "r.parquet"
    assert Ran(capsys, "batch", "--db", south_west_db, "--points", pts, "--out", out,
               "--quiet").returncode == 0
    meta = pq.read_metadata(out).metadata
    assert meta[b"ocean_current.time"] == b"2000-01-01T00:00:00Z"  # the first: the one used
    assert meta[b"ocean_current.snapshots"] == b"2000-01-01T00:00:00Z"
    assert Ran(capsys, "batch", "--db", south_west_db, "--points", pts, "--out", out, "--quiet",
               "--time", "2000-01-02T06:00:00Z", "--time-interpolation", "linear"
               ).returncode == 0
    meta = pq.read_metadata(out).metadata
    assert meta[b"ocean_current.time"] == b"2000-01-02T06:00:00Z"
    assert meta[b"ocean_current.snapshots"] == b"2000-01-02T00:00:00Z,2000-01-03T00:00:00Z"


# ------------------------------------------------------------------ the profile through north
def test_direction_line_is_broken_through_north():
    d, z = direction_line(np.array([350.0, 355.0, 5.0, 10.0]), np.array([0.0, 1.0, 2.0, 3.0]))
    # Out to 360 at the depth it turns through north (355 -> 365 halfway: 1.5 m), in from 0.
    assert np.array_equal(d[:2], [350.0, 355.0]) and d[2] == 360.0 and np.isnan(d[3])
    assert d[4] == 0.0 and np.array_equal(d[5:], [5.0, 10.0])
    assert z[2] == pytest.approx(1.5) and z[4] == pytest.approx(1.5)
    d, _ = direction_line(np.array([10.0, 5.0, 355.0]), np.array([0.0, 1.0, 2.0]))
    assert d[2] == 0.0 and np.isnan(d[3]) and d[4] == 360.0  # the other way round
    d, _ = direction_line(np.array([10.0, 355.0]), np.array([0.0, 1.0]), edges=False)
    assert np.isnan(d[1]) and d.size == 3
    d, _ = direction_line(np.array([100.0, 200.0, 250.0]), np.zeros(3))
    assert d.size == 3  # no turn through north: the line as it was


def test_the_profile_figure_draws_no_line_across_the_wrap(south_west_db):
    import matplotlib.pyplot as plt

    with CurrentDatabase(south_west_db) as db:
        snap = db.snapshot(None)
    fig = profile_axes(snap, -35.5, -59.5)
    try:
        lines = [ln for ln in fig.axes[1].lines if ln.get_label() in
                 ("nearest", "trilinear", "newton", "spline", "pchip")]
        assert len(lines) == 5
        for ln in lines:
            x = np.asarray(ln.get_xdata(), dtype=float)
            x = x[np.isfinite(x)]
            assert x.min() < 30.0 and x.max() > 330.0  # it does turn through north
            steps = np.abs(np.diff(np.asarray(ln.get_xdata(), dtype=float)))
            assert np.nanmax(steps) <= 180.0, ln.get_label()
        assert "35.500 S, 59.500 W" in fig._suptitle.get_text()
    finally:
        plt.close(fig)


# ------------------------------------------------------------------ float --time outside
@pytest.mark.slow
@pytest.mark.parametrize("time", ["2000-02-01", "1999-12-31T23:00:00Z"], ids=["after", "before"])
def test_float_start_outside_the_data_is_refused_in_one_line(south_west_db, tmp_path, time):
    out = tmp_path / "f"
    proc = cli("float", "--db", south_west_db, "--time", time, "--origin-lat", -35.5,
               "--origin-lon", -59.5, "--cycles", 1, "--out", out)
    assert proc.returncode == 2
    line = one_error_line(proc)
    assert "outside the snapshots of" in line and "2000-01-01T00:00:00Z .. " \
        "2000-01-03T00:00:00Z" in line and "give a start within them" in line
    assert not out.exists() and [n for n in os.listdir(tmp_path) if "partial" in n] == []
    proc = cli("float", "--db", south_west_db, "--time", time, "--origin-lat", -35.5,
               "--origin-lon", -59.5, "--ensemble", 2, "--spread-m", 10, "--out", out)
    assert proc.returncode == 2 and "outside the snapshots of" in one_error_line(proc)
    assert not out.exists()


@pytest.mark.slow
def test_a_float_that_cannot_start_leaks_no_matplotlib_warning(south_west_db, tmp_path):
    proc = cli("float", "--db", south_west_db, "--origin-lat", -34.75, "--origin-lon", -58.25,
               "--cycles", 1, "--methods", "spline", "--out", tmp_path / "f")  # on land
    assert proc.returncode == 3
    assert "Warning" not in proc.stderr and "legend" not in proc.stderr, proc.stderr
    assert "ends" not in proc.stdout and "no cycle completed" in proc.stdout
    assert (tmp_path / "f" / "float_3d.png").exists()


@pytest.mark.slow
def test_a_float_start_between_the_snapshots_runs(south_west_db, tmp_path):
    proc = cli("float", "--db", south_west_db, "--time", "2000-01-02T12:00:00Z", "--origin-lat",
               -35.5, "--origin-lon", -59.5, "--cycles", 1, "--methods", "trilinear",
               "--out", tmp_path / "f")
    assert proc.returncode == 0, proc.stderr
    assert "Warning" not in proc.stderr
    # Hemispheres, not signs.
    assert "trilinear  ends at 35." in proc.stdout and " S 59." in proc.stdout \
        and " W after" in proc.stdout


# ------------------------------------------------------------------ one exit rule
def test_query_and_batch_exit_3_only_when_no_point_is_answered(capsys, south_west_db, tmp_path):
    mixed = tmp_path / "mixed.csv"
    mixed.write_text("lat,lon,depth\n-35.5,-59.5,10\n-34.75,-58.25,10\n-35.5,-59.5,9000\n")
    bad = tmp_path / "bad.csv"
    bad.write_text("lat,lon,depth\n-34.75,-58.25,10\n-10,-59.5,10\n")
    for args in (("query", "--points"), ("batch", "--quiet", "--out", tmp_path / "r.csv",
                                         "--points")):
        p = Ran(capsys, *args[:-1], "--db", south_west_db, args[-1], mixed)
        assert p.returncode == 0, p.stderr
        line = one_error_line(p)
        assert line.startswith("ocean-current: note: 2 of 3 point(s) invalid, 1 answered; "
                               "first: "), (args[0], line)
        p = Ran(capsys, *args[:-1], "--db", south_west_db, args[-1], bad)
        assert p.returncode == 3, p.stderr
        assert one_error_line(p).startswith("ocean-current: every point is invalid (2 of 2); "
                                            "first: "), args[0]
    p = Ran(capsys, "query", "--db", south_west_db, "--lat", -35.5, "--lon", -59.5, "--depth", 10)
    assert p.returncode == 0 and p.stderr == ""
    p = Ran(capsys, "query", "--db", south_west_db, "--lat", -34.75, "--lon", -58.25, "--depth", 10)
    assert p.returncode == 3 and "every point is invalid (1 of 1)" in p.stderr


# ------------------------------------------------------------------ curvilinear "outside"
def rotated_grid() -> CurvilinearGrid:
    a = math.radians(30.0)
    jj, ii = np.mgrid[0:10, 0:12].astype(float)
    x, y = ii * math.cos(a) - jj * math.sin(a), ii * math.sin(a) + jj * math.cos(a)
    return CurvilinearGrid(10 + 0.05 * x, 60 + 0.025 * y)


def test_a_point_in_the_box_but_in_no_cell_is_said_to_be_so():
    g = rotated_grid()
    w, e, s, n = g.bounds
    corner = (n - 0.001, w + 0.001)  # the box's north-west corner: no cell of a rotated grid
    with pytest.raises(OutOfDomainError, match=r"its lon/lat box \(longitude .*\) contains the "
                       r"point, but none of its 9 x 11 cells does; the nearest of the grid's "
                       r"edge points, \(.*\), is [0-9.]+ km away"):
        g.locate_scalar(*corner)
    with pytest.raises(OutOfDomainError, match=r"curvilinear grid \(10 x 12 points; beyond "
                       r"their lon/lat box, longitude"):
        g.locate_scalar(s - 1.0, w)
    code, texts = g.outside_reasons(np.array([corner[0], s - 1.0, 0.5 * (s + n)]),
                                    np.array([corner[1], w, 0.5 * (w + e)]))
    assert list(code) == [1, 0, -1]
    assert "contains the point, but none of its" in texts[1] and "beyond" in texts[0]
    code, texts = g.outside_reasons(np.array([corner[0]]), np.array([corner[1]]))
    assert list(code) == [0] and len(texts) == 1 and "contains the point" in texts[0]


def test_the_edge_distance_is_the_great_circle_to_the_nearest_edge_point():
    from ocean_current_core.geodesy import great_circle_distance
    g = rotated_grid()
    lat, lon = 59.9, 10.0  # south of the grid's first corner (10, 60)
    d, elat, elon = g.edge_distance(lat, lon)
    assert (elat, elon) == (60.0, 10.0)
    assert d == pytest.approx(great_circle_distance(lat, lon, 60.0, 10.0))


# ------------------------------------------------------------------ hemispheres, axes
def test_positions_are_written_with_their_hemisphere():
    assert latitude(-35.87, 2) == "35.87 S" and latitude(35.87, 2) == "35.87 N"
    assert longitude(-139.0, 1) == "139.0 W" and longitude(221.0, 1) == "139.0 W"
    assert longitude(180.0, 0) == "180 E" and longitude(-180.0, 0) == "180 E"
    assert latitude(-0.000001, 3) == "0.000 N" and longitude(-1e-9, 2) == "0.00 E"
    assert latitude(float("nan")) == "nan" and latitude(1e300) == "1e+300 N"
    assert position(-35.87, 18.5, 2) == "35.87 S 18.50 E"
    assert labelled("-3.333318", "lat") == "3.333318 S" and labelled("-0", "lon") == "0 E"
    assert labelled("122", "lon") == "122 E"


def test_query_and_info_print_south_and_west(capsys, south_west_db):
    p = Ran(capsys, "query", "--db", south_west_db, "--lat", -35.5, "--lon", -59.5, "--depth", 10)
    assert p.stdout.startswith("35.50000 S 59.50000 W 10 m  u "), p.stdout
    assert "-35.5" not in p.stdout
    p = Ran(capsys, "info", "--db", south_west_db)
    assert "longitude       60 W .. 58.25 W" in p.stdout
    assert "latitude        36 S .. 34.75 S" in p.stdout
    assert "grid 8x6x6 (lon x lat x depth)" in p.stdout
    p = Ran(capsys, "months", "--db", south_west_db)
    assert "grid 8x6x6 (lon x lat x depth)" in p.stdout


def test_curvilinear_grids_are_labelled_by_their_own_axes():
    assert axes_label({"layout": "regular"}) == "lon x lat x depth"
    assert axes_label({"layout": "curvilinear", "vertical": "s-levels"}) == \
        "i x j x level, curvilinear, s-levels"
    assert axes_label({"layout": "curvilinear"}) == "i x j x depth, curvilinear"
    assert axes_label({"layout": "regular", "vertical": "s-levels"}) == \
        "lon x lat x level, s-levels"


def test_months_and_info_on_a_curvilinear_file(capsys, tmp_path):
    """A small rotated curvilinear CF file (2-D lat/lon): xi x eta are not lon x lat."""
    import netCDF4
    g = rotated_grid()
    path = tmp_path / "curv.nc"
    with netCDF4.Dataset(path, "w") as ds:
        ds.createDimension("time", 1)
        ds.createDimension("depth", 2)
        ds.createDimension("y", g.ny)
        ds.createDimension("x", g.nx)
        t = ds.createVariable("time", "f8", ("time",))
        t.units, t[:] = "days since 2000-01-01", [0.0]
        d = ds.createVariable("depth", "f8", ("depth",))
        d.units, d.positive, d[:] = "m", "down", [0.0, 10.0]
        for name, values, units, std in (("nav_lon", g.lon, "degrees_east", "longitude"),
                                         ("nav_lat", g.lat, "degrees_north", "latitude")):
            var = ds.createVariable(name, "f8", ("y", "x"))
            var.units, var.standard_name, var[:] = units, std, values
        for name, std in (("uo", "eastward_sea_water_velocity"),
                          ("vo", "northward_sea_water_velocity")):
            var = ds.createVariable(name, "f4", ("time", "depth", "y", "x"))
            var.units, var.standard_name, var.coordinates = "m s-1", std, "nav_lat nav_lon"
            var[:] = np.full((1, 2, g.ny, g.nx), 0.1)
    db = tmp_path / "c.db"
    p = Ran(capsys, "ingest", "--quiet", "--db", db, path)
    assert p.returncode == 0, p.stderr
    for command in ("months", "info"):
        p = Ran(capsys, command, "--db", db)
        assert "grid 12x10x2 (i x j x depth, curvilinear)" in p.stdout, p.stdout
        assert "lon x lat" not in p.stdout
    info = json.loads(Ran(capsys, "info", "--db", db, "--json").stdout)
    assert info["sources"][0]["grid"]["layout"] == "curvilinear"


def test_csv_points_with_a_header_only_are_refused_by_query(capsys, tmp_path, south_west_db):
    f = tmp_path / "e.csv"
    pacsv.write_csv(pa.table({"lat": pa.array([], pa.float64()), "lon": pa.array([], pa.float64()),
                              "depth": pa.array([], pa.float64())}), str(f))
    p = Ran(capsys, "query", "--db", south_west_db, "--points", f)
    assert p.returncode == 2 and "no points" in one_error_line(p)
