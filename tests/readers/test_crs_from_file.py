"""Projections from what the file says: the CF grid mapping, its earth figure completed from
``crs_wkt`` or a ``proj4``/``proj4_string``/``proj4text`` attribute, the two checked against
each other, ``--crs`` over everything and recorded in both stores. Expected positions and
answers are computed here with pyproj directly and numpy interpolation of the analytic field
written into the files, never from the implementation."""

from __future__ import annotations

import json
import os
import sqlite3

import netCDF4
import numpy as np
import pyproj
import pytest
from cli_helpers import one_line, run_cli

from ocean_current_core.readers import ReaderOptions
from ocean_current_core import CurrentDatabase
from ocean_current_core.archive import ZarrArchive
from ocean_current_core.errors import InputFileError
from ocean_current_core.field import current_field
from ocean_current_core.readers import open_current_file
from ocean_current_core.readers.cf_grids import haversine_m
from ocean_current_core.sources import open_source

# The field's answer at a point against the analytic one (m/s). The curvilinear search inverts
# the bilinear map of a cell's corners in longitude/latitude, which differs from the
# projection's inside the cell by second-order terms (~1e-6 m/s here); a position off by one
# 4 km cell would be off by ~1e-2 m/s.
TOL = 2e-5

# A MET Norway / Arctic ROMS-family polar stereographic grid: CF attributes without an earth
# figure, the sphere in the PROJ string beside them.
SPHERE = ("+proj=stere +lat_0=90 +lat_ts=60 +lon_0=58 +x_0=3192800 +y_0=1784000 "
          "+a=6371000 +b=6371000 +units=m +no_defs")
SPHERE_AS_WGS84 = SPHERE.replace("+a=6371000 +b=6371000", "+ellps=WGS84")
PS_CF = {"grid_mapping_name": "polar_stereographic",
         "straight_vertical_longitude_from_pole": 58.0, "latitude_of_projection_origin": 90.0,
         "standard_parallel": 60.0, "false_easting": 3192800.0, "false_northing": 1784000.0}
PS_X = 3192800.0 + np.arange(-120e3, 120e3 + 1, 4e3)  # 4 km cells, 62.6-64.0 N
PS_Y = 1784000.0 + np.arange(-2900e3, -2740e3 + 1, 4e3)

LCC = "+proj=lcc +lat_1=30 +lat_2=60 +lat_0=45 +lon_0=10 +x_0=0 +y_0=0 +R=6371229 +units=m"
LCC_CF = {"grid_mapping_name": "lambert_conformal_conic", "standard_parallel": [30.0, 60.0],
          "latitude_of_projection_origin": 45.0, "longitude_of_central_meridian": 10.0,
          "false_easting": 0.0, "false_northing": 0.0}
LCC_X = np.arange(-150e3, 150e3 + 1, 10e3)
LCC_Y = np.arange(100e3, 300e3 + 1, 10e3)

TM_WKT = pyproj.CRS("EPSG:23032").to_wkt()  # ED50 / UTM 32N: the International 1924 ellipsoid
TM_CF = {"grid_mapping_name": "transverse_mercator", "scale_factor_at_central_meridian": 0.9996,
         "longitude_of_central_meridian": 9.0, "latitude_of_projection_origin": 0.0,
         "false_easting": 500000.0, "false_northing": 0.0}
TM_X = 500e3 + np.arange(-20e3, 20e3 + 1, 1e3)
TM_Y = 6100e3 + np.arange(0.0, 30e3 + 1, 1e3)


def field_u(X, Y):
    """The analytic eastward current (m/s): linear in the projection's x and y, so that its
    interpolation between grid points is exact and a position off by a cell shows."""
    return 0.5 + 2e-6 * (X - X.min()) - 1e-6 * (Y - Y.min())


def field_v(X, Y):
    return -0.2 + 1e-6 * (X - X.min()) + 3e-6 * (Y - Y.min())


def positions(definition, X, Y):
    """(lon, lat) of projection coordinates by pyproj directly, on the CRS's own figure."""
    crs = pyproj.CRS(definition)
    return pyproj.Transformer.from_crs(crs, crs.geodetic_crs, always_xy=True).transform(X, Y)


def projected_file(path, xs, ys, cf, *, latlon=None, proj4=None, proj4_attr="proj4_string",
                   proj4_on="mapping", wkt=None, mapping=True, gm_name="projection_stere",
                   axis_std=True):
    """A CF file on a projected grid (x/y in metres), eastward/northward components of the
    analytic field, two levels, one time; ``latlon``: the CRS its 2-D lat/lon are computed with
    (None: no 2-D positions); ``proj4``/``wkt``: the statements written beside the CF ones."""
    X, Y = np.meshgrid(xs, ys)
    with netCDF4.Dataset(path, "w") as ds:
        for n, a in (("time", [0.0]), ("depth", [0.0, 10.0]), ("Y", ys), ("X", xs)):
            ds.createDimension(n, len(a))
        t = ds.createVariable("time", "f8", ("time",))
        t.units, t[:] = "hours since 2020-01-01", [0.0]
        d = ds.createVariable("depth", "f8", ("depth",))
        d.units, d.positive, d[:] = "m", "down", [0.0, 10.0]
        for n, a, std in (("X", xs, "projection_x_coordinate"),
                          ("Y", ys, "projection_y_coordinate")):
            var = ds.createVariable(n, "f8", (n,))
            var.units = "m"
            if axis_std:
                var.standard_name = std
            var[:] = a
        if mapping:
            gm = ds.createVariable(gm_name, "i4", ())
            for k, val in cf.items():
                gm.setncattr(k, val)
            if wkt is not None:
                gm.crs_wkt = wkt
        if latlon is not None:
            lon, lat = positions(latlon, X, Y)
            for n, a, units in (("lat", lat, "degrees_north"), ("lon", lon, "degrees_east")):
                var = ds.createVariable(n, "f8", ("Y", "X"))
                var.units = units
                var[:] = a
        comps = []
        for n, std, f in (("u", "eastward_sea_water_velocity", field_u),
                          ("v", "northward_sea_water_velocity", field_v)):
            var = ds.createVariable(n, "f8", ("time", "depth", "Y", "X"))
            var.standard_name, var.units = std, "m s-1"
            if mapping:
                var.grid_mapping = gm_name
            if latlon is not None:
                var.coordinates = "lat lon"
            var[:] = np.broadcast_to(f(X, Y), (1, 2) + X.shape)
            comps.append(var)
        if proj4 is not None:
            holder = {"mapping": ds.variables.get(gm_name), "variable": comps[0],
                      "global": ds}[proj4_on]
            holder.setncattr(proj4_attr, proj4)
    return str(path)


def expected_at(definition, xs, ys, fx, fy):
    """The point at fractional grid indices (fx along x, fy along y), by pyproj directly, and
    the current there by numpy interpolation of the analytic field's grid values."""
    X, Y = np.meshgrid(xs, ys)
    x = np.interp(fx, np.arange(xs.size), xs)
    y = np.interp(fy, np.arange(ys.size), ys)
    lon, lat = positions(definition, np.array(x), np.array(y))
    out = []
    for f in (field_u, field_v):
        grid = f(X, Y)
        along_x = np.array([np.interp(x, xs, row) for row in grid])  # per row, then across rows
        out.append(float(np.interp(y, ys, along_x)))
    return float(lat), float(lon), out


def answer(path, lat, lon):
    with open_source(path) as src:
        return current_field(src).velocity(lat, lon, 5.0, "trilinear")


# -- the ROMS-family polar stereographic file: a sphere said by its PROJ string -------------
@pytest.mark.parametrize("attr,on,cf", [
    pytest.param("proj4_string", "mapping", PS_CF, id="proj4_string-on-mapping"),
    pytest.param("proj4", "variable", PS_CF, id="proj4-on-variable"),
    pytest.param("proj4text", "global", PS_CF, id="proj4text-global"),
    pytest.param("proj4_string", "mapping",
                 {**{k: v for k, v in PS_CF.items() if k != "standard_parallel"},
                  "scale_factor_at_projection_origin": (1 + np.sin(np.radians(60.0))) / 2},
                 id="scale-factor-instead-of-standard-parallel"),
])
def test_polar_stereographic_on_the_sphere_its_proj4_string_says(tmp_path, attr, on, cf):
    path = projected_file(tmp_path / "arctic.nc", PS_X, PS_Y, cf, latlon=SPHERE, proj4=SPHERE,
                          proj4_attr=attr, proj4_on=on)
    with open_current_file(path) as f:
        assert f"earth figure from {attr}" in f.mapping
        assert pyproj.CRS(f.grid_description()["crs"]).ellipsoid.semi_major_metre == 6371000.0
    db = tmp_path / "arctic.db"
    CurrentDatabase(db, create=True).ingest([path])
    lat, lon, (ue, ve) = expected_at(SPHERE, PS_X, PS_Y, 23.4, 17.7)
    got = answer(str(db), lat, lon)
    assert got[0] == pytest.approx(ue, abs=TOL) and got[1] == pytest.approx(ve, abs=TOL)
    # the same point by the WGS84 figure pyproj would otherwise take is cells away
    lon_w, lat_w = positions(SPHERE_AS_WGS84, *np.meshgrid(PS_X, PS_Y))
    lon_s, lat_s = positions(SPHERE, *np.meshgrid(PS_X, PS_Y))
    assert haversine_m(lat_s, lon_s, lat_w, lon_w).min() > 2 * 4e3


def test_without_lat_lon_the_positions_are_the_spheres(tmp_path):
    path = projected_file(tmp_path / "nolatlon.nc", PS_X, PS_Y, PS_CF, proj4=SPHERE)
    lon, lat = positions(SPHERE, *np.meshgrid(PS_X, PS_Y))
    with open_current_file(path) as f:
        np.testing.assert_allclose(f.lat, lat, rtol=0, atol=1e-9)
        np.testing.assert_allclose(f.lon, lon, rtol=0, atol=1e-9)


def test_the_lat_lon_check_still_refuses_a_wrong_figure(tmp_path):
    # no PROJ string: pyproj's WGS84 puts the sphere's positions ~11 km (almost 3 cells) off
    path = projected_file(tmp_path / "bare.nc", PS_X, PS_Y, PS_CF, latlon=SPHERE)
    with pytest.raises(InputFileError, match=r"bare\.nc: lat/lon and the projection of X/Y by "
                       r"'projection_stere' disagree at point .* km apart, more than a cell "
                       r"\(4 km\); the projection's earth figure: not given: WGS84 taken"):
        open_current_file(path)
    # a figure given, and wrong for these positions
    wrong = projected_file(tmp_path / "wgs.nc", PS_X, PS_Y,
                           {**PS_CF, "semi_major_axis": 6378137.0,
                            "inverse_flattening": 298.257223563}, latlon=SPHERE)
    with pytest.raises(InputFileError, match=r"wgs\.nc: lat/lon and the projection .* more "
                       r"than a cell \(4 km\); the projection's earth figure: given"):
        open_current_file(wrong)
    # --crs with the wrong figure over a right file: the positions still decide
    right = projected_file(tmp_path / "right.nc", PS_X, PS_Y, PS_CF, latlon=SPHERE,
                           proj4=SPHERE)
    with pytest.raises(InputFileError, match=r"right\.nc: lat/lon and the projection of X/Y by "
                       r"--crs '\+proj=stere .*\+ellps=WGS84.*' disagree at point"):
        open_current_file(right, options=ReaderOptions(crs=SPHERE_AS_WGS84))


def test_cf_attributes_and_proj4_that_disagree_are_refused_naming_both(tmp_path):
    # both complete, other figures
    path = projected_file(tmp_path / "two.nc", PS_X, PS_Y,
                          {**PS_CF, "semi_major_axis": 6378137.0,
                           "inverse_flattening": 298.257223563}, proj4=SPHERE)
    with pytest.raises(InputFileError, match=r"two\.nc: the grid_mapping 'projection_stere' "
                       r"attributes \(\+proj=stere .*\+ellps=WGS84.*\) and proj4_string of "
                       r"'projection_stere' \(\+proj=stere .*\+a=6371000 \+b=6371000.*\) "
                       r"disagree: they put grid point .* km apart"):
        open_current_file(path)
    # the CF attributes without a figure, the PROJ string on another meridian
    other = projected_file(tmp_path / "lon0.nc", PS_X, PS_Y, PS_CF,
                           proj4=SPHERE.replace("+lon_0=58", "+lon_0=45"))
    with pytest.raises(InputFileError, match=r"lon0\.nc: the grid_mapping 'projection_stere' "
                       r"attributes \(.*\+lon_0=58.*\) and proj4_string of 'projection_stere' "
                       r"\(.*\+lon_0=45.*\) disagree.*choose the projection with --crs"):
        open_current_file(other)
    # ... and --crs decides where the file contradicts itself
    with open_current_file(other, options=ReaderOptions(crs=SPHERE)) as f:
        assert f.mapping == f"--crs {SPHERE}"
    # both complete and the same: accepted
    same = projected_file(tmp_path / "same.nc", PS_X, PS_Y,
                          {**PS_CF, "earth_radius": 6371000.0}, latlon=SPHERE, proj4=SPHERE)
    with open_current_file(same) as f:
        assert f.mapping == "projection_stere: polar_stereographic"


def test_a_proj4_string_pyproj_cannot_read_is_refused(tmp_path):
    path = projected_file(tmp_path / "junk.nc", PS_X, PS_Y, PS_CF, proj4="+proj=nonsense +a=1")
    with pytest.raises(InputFileError, match=r"junk\.nc: proj4_string of 'projection_stere' "
                       r"'\+proj=nonsense \+a=1' is not a CRS pyproj reads"):
        open_current_file(path)


# -- crs_wkt (CF 1.7): Lambert conformal and transverse Mercator ----------------------------
@pytest.mark.parametrize("definition,xs,ys,cf,fx,fy", [
    pytest.param(LCC, LCC_X, LCC_Y, LCC_CF, 11.3, 7.6, id="lambert-conformal-sphere"),
    pytest.param(TM_WKT, TM_X, TM_Y, TM_CF, 17.25, 12.5, id="transverse-mercator-ed50"),
])
def test_crs_wkt_completes_the_earth_figure(tmp_path, definition, xs, ys, cf, fx, fy):
    wkt = pyproj.CRS(definition).to_wkt()
    X, Y = np.meshgrid(xs, ys)
    lon, lat = positions(definition, X, Y)
    path = projected_file(tmp_path / "w.nc", xs, ys, cf, wkt=wkt, gm_name="crs")
    with open_current_file(path) as f:
        assert "earth figure from crs_wkt of 'crs'" in f.mapping
        np.testing.assert_allclose(f.lat, lat, rtol=0, atol=1e-9)
        np.testing.assert_allclose(f.lon, lon, rtol=0, atol=1e-9)
    wlon, wlat = positions(pyproj.CRS.from_cf(cf), X, Y)
    assert haversine_m(lat, lon, wlat, wlon).max() > 50.0  # WGS84 would have put them elsewhere
    # with 2-D positions from the same figure: accepted; answers as computed here
    both = projected_file(tmp_path / "wl.nc", xs, ys, cf, wkt=wkt, gm_name="crs",
                          latlon=definition)
    db = tmp_path / "w.db"
    CurrentDatabase(db, create=True).ingest([both])
    plat, plon, (ue, ve) = expected_at(definition, xs, ys, fx, fy)
    got = answer(str(db), plat, plon)
    assert got[0] == pytest.approx(ue, abs=TOL) and got[1] == pytest.approx(ve, abs=TOL)


def test_crs_wkt_that_contradicts_the_cf_attributes_is_refused(tmp_path):
    wkt = pyproj.CRS(LCC.replace("+lat_1=30", "+lat_1=35")).to_wkt()
    path = projected_file(tmp_path / "lcc.nc", LCC_X, LCC_Y, LCC_CF, wkt=wkt, gm_name="crs")
    with pytest.raises(InputFileError, match=r"lcc\.nc: the grid_mapping 'crs' attributes "
                       r"\(\+proj=lcc .*\+lat_1=30.*\) and crs_wkt of 'crs' \(\+proj=lcc "
                       r".*\+lat_1=35.*\) disagree"):
        open_current_file(path)


def test_crs_wkt_alone_names_the_projection(tmp_path):
    # a grid-mapping variable with crs_wkt and no CF parameters (as GDAL writes them)
    path = projected_file(tmp_path / "gdal.nc", LCC_X, LCC_Y, {}, wkt=pyproj.CRS(LCC).to_wkt(),
                          gm_name="crs")
    lon, lat = positions(LCC, *np.meshgrid(LCC_X, LCC_Y))
    with open_current_file(path) as f:
        assert f.mapping == "crs_wkt of 'crs'"
        np.testing.assert_allclose(f.lat, lat, rtol=0, atol=1e-9)


# -- --crs: where the file says nothing, and recorded in both stores ------------------------
def test_a_projected_grid_without_a_mapping_needs_crs(tmp_path):
    path = projected_file(tmp_path / "bare.nc", PS_X, PS_Y, {}, mapping=False)
    with pytest.raises(InputFileError, match=r"bare\.nc: 'X'/'Y' are projection coordinates "
                       r"but 'u' names no grid_mapping saying which projection; give it with "
                       r"--crs"):
        open_current_file(path)
    with open_current_file(path, options=ReaderOptions(crs=SPHERE)) as f:
        lon, lat = positions(SPHERE, *np.meshgrid(PS_X, PS_Y))
        np.testing.assert_allclose(f.lat, lat, rtol=0, atol=1e-9)
        assert f.grid_description()["crs_given"] == SPHERE
    # x/y in metres without standard names: --crs says they are projection coordinates
    plain = projected_file(tmp_path / "plain.nc", PS_X, PS_Y, {}, mapping=False,
                           axis_std=False)
    # NSIDC north polar stereographic
    with open_current_file(plain, options=ReaderOptions(crs="EPSG:3413")) as f:
        assert f.mapping == "--crs EPSG:3413"


def test_crs_on_a_longitude_latitude_grid_is_refused(tmp_path):
    from nc_factory import write_grid
    path = str(write_grid(tmp_path / "reg.nc", uv_attrs={
        "u": {"units": "m s-1", "standard_name": "eastward_sea_water_velocity"},
        "v": {"units": "m s-1", "standard_name": "northward_sea_water_velocity"}}))
    with pytest.raises(InputFileError, match=r"reg\.nc: --crs 'EPSG:3413' is a projection, but "
                       r"'lon' is in degrees \(degrees_east\), not a projection coordinate"):
        open_current_file(path, options=ReaderOptions(crs="EPSG:3413"))
    nameless = str(write_grid(tmp_path / "names.nc"))  # u/v without standard names
    with pytest.raises(InputFileError, match=r"names\.nc: --crs is for projected grids"):
        open_current_file(nameless, options=ReaderOptions(crs="EPSG:3413"))




@pytest.mark.slow
def test_crs_is_recorded_in_the_sqlite_catalog_and_the_zarr_attributes(tmp_path):
    path = projected_file(tmp_path / "bare.nc", PS_X, PS_Y, {}, mapping=False)
    db, zarr = str(tmp_path / "c.db"), str(tmp_path / "c.zarr")
    proc = run_cli("ingest", "--db", db, "--quiet", "--crs", SPHERE, path)  # the command line
    assert proc.returncode == 0, proc.stderr
    ZarrArchive.ingest(zarr, [path], options=ReaderOptions(crs=SPHERE))
    with sqlite3.connect(db) as conn:
        grid = json.loads(conn.execute("SELECT grid FROM source_file").fetchone()[0])
    assert grid["crs_given"] == SPHERE and grid["crs_source"] == f"--crs {SPHERE}"
    assert pyproj.CRS(grid["crs"]).ellipsoid.semi_major_metre == 6371000.0
    with open(os.path.join(zarr, "zarr.json")) as fh:
        source = json.load(fh)["attributes"]["catalog"]["sources"][0]
    assert source["crs_given"] == SPHERE and pyproj.CRS(source["crs"]) == pyproj.CRS(grid["crs"])
    for store in (db, zarr):
        with open_source(store) as src:
            assert src.info()["sources"][0]["grid"]["crs_given"] == SPHERE
    # both stores answer as computed here
    lat, lon, (ue, ve) = expected_at(SPHERE, PS_X, PS_Y, 40.5, 3.25)
    for store in (db, zarr):
        got = answer(store, lat, lon)
        assert got[0] == pytest.approx(ue, abs=TOL) and got[1] == pytest.approx(ve, abs=TOL)
    with ZarrArchive(zarr) as archive:
        assert archive.info()["sources"][0]["grid"]["crs_source"] == f"--crs {SPHERE}"
    with CurrentDatabase(db) as store:
        assert store.info()["sources"][0]["grid"]["crs_source"] == f"--crs {SPHERE}"


@pytest.mark.slow
def test_bad_crs_from_the_command_line_is_one_line_and_writes_nothing(tmp_path):
    path = projected_file(tmp_path / "bare.nc", PS_X, PS_Y, {}, mapping=False)
    db = tmp_path / "c.db"
    one_line(run_cli("ingest", "--db", str(db), "--crs", "EPSG:999999", path),
             r"bare\.nc: --crs 'EPSG:999999' is not a CRS pyproj reads")
    with pytest.raises(InputFileError, match=r"give it with --crs"):
        CurrentDatabase(db, create=True).ingest([path])
    assert CurrentDatabase(db).times() == []
