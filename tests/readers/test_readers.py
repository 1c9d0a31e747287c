"""Readers: the variants users' files come in, written small in tmp_path."""

from __future__ import annotations

import numpy as np
import pytest
from nc_factory import write_grid

from ocean_current_core.readers import ReaderOptions
from ocean_current_core.errors import InputFileError
from ocean_current_core.readers import open_current_file


def read(path, **kw):
    with open_current_file(str(path), options=ReaderOptions(**kw)) as f:
        steps = [f.read_step(i) for i in range(len(f.times))]
        return f, steps


def test_cf_standard_names_find_odd_variable_names(tmp_path):
    p = write_grid(tmp_path / "a.nc", uv_names=("east_vel", "north_vel"),
                   uv_attrs={"east_vel": {"units": "m s-1",
                                          "standard_name": "eastward_sea_water_velocity"},
                             "north_vel": {"units": "m s-1",
                                           "standard_name": "northward_sea_water_velocity"}})
    f, _ = read(p)
    assert (f.u_name, f.v_name) == ("east_vel", "north_vel")


@pytest.mark.parametrize("uv,coords", [
    pytest.param(("u", "v"), ("lon", "lat", "depth", "time"), id="cora"),
    pytest.param(("water_u", "water_v"), ("lon", "lat", "depth", "time"), id="hycom"),
    pytest.param(("uo", "vo"), ("longitude", "latitude", "depth", "time"), id="cmems"),
    pytest.param(("u", "v"), ("Longitude", "Latitude", "Depth", "MT"), id="hycom-old"),
])
def test_product_names(tmp_path, uv, coords):
    attrs = {"lon": {"units": "degrees_east"}, "lat": {"units": "degrees_north"},
             "depth": {"units": "m"}, "time": {"units": "days since 1900-12-31 00:00:00"}}
    p = write_grid(tmp_path / "a.nc", uv_names=uv, names=coords, coord_attrs=attrs)
    f, steps = read(p)
    assert (f.u_name, f.v_name) == uv
    assert f.times == ["1900-12-31T00:00:00Z"]
    assert steps[0][0].shape == (3, 3, 4)


def test_axes_from_units_and_explicit_velocity_names(tmp_path):
    # A GFDL-like file: non-CF names, axes known by their units, velocities in cm/sec.
    attrs = {"lon": {"units": "degrees_east"}, "lat": {"units": "degrees_north"},
             "depth": {"units": "METERS", "positive": "down"},
             "time": {"units": "hour since 1980-01-14 14:00:00"}}
    u = np.random.default_rng(3).normal(0, 30.0, (1, 3, 3, 4))  # cm/sec
    p = write_grid(tmp_path / "g.nc", uv_names=("U", "V"), u=u, v=-2 * u, dtype="f8",
                   names=("PSXU91_108", "PSYU35_55", "PSZT1_10", "TIME1"), coord_attrs=attrs,
                   units="cm/sec")
    f, steps = read(p, u_var="U", v_var="V")
    assert f.times == ["1980-01-14T14:00:00Z"]
    assert f.depth.tolist() == [0.0, 10.0, 50.0]
    np.testing.assert_allclose(steps[0][0], u[0] * 0.01, rtol=0, atol=1e-15)  # cm/sec -> m/s
    np.testing.assert_allclose(steps[0][1], -2 * u[0] * 0.01, rtol=0, atol=1e-15)
    # Names that are neither CF standard names nor product names: refused until mapped.
    q = write_grid(tmp_path / "h.nc", uv_names=("UU", "VV"))
    with pytest.raises(InputFileError, match=r"h\.nc: no eastward velocity component"):
        open_current_file(str(q))
    f, _ = read(q, u_var="UU", v_var="VV")
    assert (f.u_name, f.v_name) == ("UU", "VV")


def test_unknown_axis_dimension_can_be_named(tmp_path):
    # Horizontal axes say they are degrees (units); depth and time give no clue but a name.
    attrs = {"lon": {"units": "degrees_east"}, "lat": {"units": "degrees_north"},
             "depth": {"units": "m"}, "time": {"units": "days since 2000-01-01"}}
    p = write_grid(tmp_path / "x.nc", names=("xx", "yy", "zz", "tt"), coord_attrs=attrs)
    with pytest.raises(InputFileError, match="cannot tell which axis dimension 'zz'"):
        open_current_file(str(p))
    f, _ = read(p, depth_var="zz", time_var="tt")
    assert f.lon.tolist() == [10.0, 11.0, 12.0, 13.0]
    assert f.depth.tolist() == [0.0, 10.0, 50.0]


def test_axes_without_units_are_not_taken_as_degrees_even_when_named(tmp_path):
    # Until the issue-8 fix an explicit --lon-var made any numbers degrees; a unit-less axis
    # may be projected metres or grid indices, so it is refused by name.
    attrs = {"lon": {}, "lat": {"units": "degrees_north"}, "depth": {"units": "m"},
             "time": {"units": "days since 2000-01-01"}}
    p = write_grid(tmp_path / "x.nc", names=("xx", "yy", "zz", "tt"), coord_attrs=attrs)
    with pytest.raises(InputFileError, match="axis 'xx' has no units and no standard_name"):
        open_current_file(str(p),
                          options=ReaderOptions(lon_var="xx", depth_var="zz", time_var="tt"))
    # With no units, the standard_name alone says degrees (CF).
    attrs["lon"] = {"standard_name": "longitude"}
    p = write_grid(tmp_path / "y.nc", names=("xx", "yy", "zz", "tt"), coord_attrs=attrs)
    f, _ = read(p, depth_var="zz", time_var="tt")
    assert f.lon.tolist() == [10.0, 11.0, 12.0, 13.0]


def test_packed_integers_fill_and_nan(tmp_path):
    u = np.full((1, 3, 3, 4), 0.5)
    v = np.full((1, 3, 3, 4), -0.25)
    u[0, 2, 0, 0] = np.nan
    v[0, 1, 1, 1] = np.nan
    scale = {"units": "m s-1", "scale_factor": 0.001, "add_offset": 0.0}
    p = write_grid(tmp_path / "p.nc", u=u, v=v, dtype="i2", fill=np.int16(-32767),
                   uv_attrs={"u": scale, "v": scale})
    f, steps = read(p)
    uu, vv = steps[0]
    assert np.isnan(uu[2, 0, 0]) and np.isnan(vv[2, 0, 0])  # invalid in one -> invalid in both
    assert np.isnan(uu[1, 1, 1]) and np.isnan(vv[1, 1, 1])
    assert np.nanmax(np.abs(uu - 0.5)) < 1e-12 and np.nanmax(np.abs(vv + 0.25)) < 1e-12
    assert np.isfinite(uu).sum() == 36 - 2


def test_missing_value_attribute(tmp_path):
    u = np.full((1, 3, 3, 4), 0.1)
    u[0, 0, 0, 0] = -1e34
    p = write_grid(tmp_path / "m.nc", u=u, uv_attrs={"u": {"units": "m/s",
                                                           "missing_value": np.float32(-1e34)},
                                                     "v": {"units": "m/s"}})
    _, steps = read(p)
    assert np.isnan(steps[0][0][0, 0, 0])


@pytest.mark.parametrize("unit,factor", [("m s-1", 1.0), ("m/s", 1.0), ("cm/s", 0.01),
                                         ("cm/sec", 0.01), ("CM/SEC", 0.01)])
def test_velocity_units(tmp_path, unit, factor):
    u = np.full((1, 3, 3, 4), 10.0)
    p = write_grid(tmp_path / "u.nc", u=u, v=u, units=unit, dtype="f8")
    _, steps = read(p)
    assert np.allclose(steps[0][0], 10.0 * factor, rtol=0, atol=1e-15)


def test_unknown_unit_is_refused(tmp_path):
    p = write_grid(tmp_path / "k.nc", units="knots")
    with pytest.raises(InputFileError, match=r"k\.nc: variable 'u': unknown velocity unit 'knots'"):
        open_current_file(str(p))


def test_longitudes_across_the_dateline_and_descending_latitude(tmp_path):
    lon = np.array([178.0, 179.0, 180.0, 181.0])  # 0..360 convention across 180
    lat = np.array([42.0, 41.0, 40.0])  # descending
    u = np.arange(36, dtype=float).reshape(1, 3, 3, 4)
    p = write_grid(tmp_path / "d.nc", lon=lon, lat=lat, u=u, v=-u, dtype="f8")
    f, steps = read(p)
    assert f.lon.tolist() == [178.0, 179.0, 180.0, 181.0]
    assert f.lat.tolist() == [40.0, 41.0, 42.0]
    # The file's first latitude row (42 N) is now the last.
    assert steps[0][0][0, 2].tolist() == u[0, 0, 0].tolist()

    lon2 = np.array([178.0, 179.0, -180.0, -179.0])  # -180..180 convention across 180
    f2, steps2 = read(write_grid(tmp_path / "e.nc", lon=lon2, u=u, v=-u, dtype="f8"))
    assert f2.lon.tolist() == [178.0, 179.0, 180.0, 181.0]


def test_any_dimension_order(tmp_path):
    u = np.arange(36, dtype=float).reshape(1, 3, 3, 4)
    ref, ref_steps = read(write_grid(tmp_path / "r.nc", u=u, v=u, dtype="f8"))
    f, steps = read(write_grid(tmp_path / "o.nc", u=u, v=u, dtype="f8",
                               order=("lon", "lat", "time", "depth")))
    assert np.array_equal(steps[0][0], ref_steps[0][0])


def test_positive_up_depth_is_turned_down(tmp_path):
    attrs = {"depth": {"units": "m", "positive": "up"}}
    u = np.arange(36, dtype=float).reshape(1, 3, 3, 4)
    f, steps = read(write_grid(tmp_path / "z.nc", depth=[-50.0, -10.0, 0.0], u=u, v=u,
                               coord_attrs=attrs, dtype="f8"))
    assert f.depth.tolist() == [0.0, 10.0, 50.0]
    assert steps[0][0][0].tolist() == u[0, 2].tolist()


def test_scalar_time_and_no_time(tmp_path):
    f, _ = read(write_grid(tmp_path / "s.nc", time_mode="scalar", times=(1.5,),
                           time_units="days since 2021-06-28"))
    assert f.times == ["2021-06-29T12:00:00Z"]
    p = write_grid(tmp_path / "n.nc", time_mode="none")
    with pytest.raises(InputFileError, match=r"n\.nc: no time coordinate; give the snapshot time "
                                             r"with --time"):
        open_current_file(str(p))
    # Every time error names the file (issue 8): a bad --time is an error of this file's input.
    with pytest.raises(InputFileError, match=r"n\.nc: --time: time '2019-07' is not an ISO 8601 "
                                             "timestamp"):
        open_current_file(str(p), options=ReaderOptions(time="2019-07"))


def test_time_override_must_be_iso(tmp_path):
    p = write_grid(tmp_path / "n.nc", time_mode="none")
    f, _ = read(p, time="2019-07-16")
    assert f.times == ["2019-07-16T00:00:00Z"]


@pytest.mark.parametrize("calendar,value,expected", [
    ("noleap", 365.0 + 59, "2001-03-01T00:00:00Z"),
    ("360_day", 360.0 + 15, "2001-01-16T00:00:00Z"),
    ("julian", 0.0, "2000-01-01T00:00:00Z"),
])
def test_calendars(tmp_path, calendar, value, expected):
    f, _ = read(write_grid(tmp_path / "c.nc", times=(value,), calendar=calendar))
    assert f.times == [expected]


def test_360_day_date_without_gregorian_equivalent(tmp_path):
    p = write_grid(tmp_path / "c.nc", times=(59.0,), calendar="360_day")  # 2000-02-30
    with pytest.raises(InputFileError, match="2000-02-30 of calendar '360_day' has no Gregorian"):
        open_current_file(str(p))


def test_non_monotonic_axis(tmp_path):
    p = write_grid(tmp_path / "nm.nc", lon=[10.0, 12.0, 11.0, 13.0])
    with pytest.raises(InputFileError, match=r"nm\.nc: axis 'lon' is not strictly monotonic"):
        open_current_file(str(p))


def test_missing_northward_component(tmp_path):
    p = write_grid(tmp_path / "onlyu.nc", uv_names=("water_u", "water_v"), v_present=False)
    with pytest.raises(InputFileError, match=r"onlyu\.nc: no northward velocity component"):
        open_current_file(str(p))


def test_not_netcdf_and_missing(tmp_path):
    bad = tmp_path / "bad.nc"
    bad.write_text("not a netcdf file\n")
    with pytest.raises(InputFileError, match=r"bad\.nc: not a readable NetCDF file"):
        open_current_file(str(bad))
    with pytest.raises(InputFileError, match=r"nope\.nc: no such file"):
        open_current_file(str(tmp_path / "nope.nc"))


def test_curvilinear_grid_is_refused(tmp_path):
    import netCDF4
    p = tmp_path / "curv.nc"
    with netCDF4.Dataset(p, "w") as ds:
        ds.createDimension("y", 2)
        ds.createDimension("x", 3)
        ds.createDimension("depth", 1)
        d = ds.createVariable("depth", "f8", ("depth",))
        d.units = "m"
        d[:] = [0.0]
        lo = ds.createVariable("Longitude", "f8", ("y", "x"))
        lo.units = "degrees_east"
        lo[:] = [[0, 1, 2], [0.5, 1.5, 2.5]]
        la = ds.createVariable("Latitude", "f8", ("y", "x"))
        la.units = "degrees_north"
        la[:] = [[0, 0, 0], [1, 1, 1]]
        for n in ("u", "v"):
            var = ds.createVariable(n, "f4", ("depth", "y", "x"))
            var.units = "m/s"
            var[:] = 0.1
    with pytest.raises(InputFileError, match="curvilinear grid"):
        open_current_file(str(p), options=ReaderOptions(time="2020-01-01"))


def test_old_hycom_with_regular_2d_coordinates(tmp_path):
    import netCDF4
    p = tmp_path / "hycom_old.nc"
    lon = np.array([140.0, 140.08, 140.16, 140.24])
    lat = np.array([10.0, 10.08, 10.16])
    with netCDF4.Dataset(p, "w") as ds:
        for name, n in (("MT", 1), ("Depth", 2), ("Y", lat.size), ("X", lon.size)):
            ds.createDimension(name, n)
        mt = ds.createVariable("MT", "f8", ("MT",))
        mt.units = "days since 1900-12-31 00:00:00"
        mt[:] = [44000.0]
        d = ds.createVariable("Depth", "f8", ("Depth",))
        d.units = "m"
        d[:] = [0.0, 10.0]
        lo = ds.createVariable("Longitude", "f8", ("Y", "X"))
        lo.units = "degrees_east"
        lo[:] = np.tile(lon, (lat.size, 1))
        la = ds.createVariable("Latitude", "f8", ("Y", "X"))
        la.units = "degrees_north"
        la[:] = np.tile(lat[:, None], (1, lon.size))
        for n, value in (("u", 0.3), ("v", -0.1)):
            var = ds.createVariable(n, "f4", ("MT", "Depth", "Y", "X"), fill_value=1.267e30)
            var.units = "m/s"
            var[:] = value
    f, steps = read(p)
    assert f.lon.tolist() == pytest.approx(lon.tolist())
    assert f.lat.tolist() == pytest.approx(lat.tolist())
    assert f.times == ["2021-06-19T00:00:00Z"]  # 1900-12-31 + 44000 days
    assert np.allclose(steps[0][0], 0.3) and np.allclose(steps[0][1], -0.1)
