"""Files that used to be read silently and wrongly (issue 8): each must be refused, naming the
file and what it is, or (where the file is fine) read right. Each test failed before the fix."""

from __future__ import annotations

import netCDF4
import numpy as np
import pytest
from nc_factory import write_grid

from ocean_current_core.readers import ReaderOptions
from ocean_current_core.errors import InputFileError
from ocean_current_core.readers import open_current_file


def write_projected(path, *, x_attrs, y_attrs, uv_std=None, grid_mapping=None, latlon=True,
                    scale=100.0):
    """A 10 x 10 subset of a polar-stereographic file, x/y divided by ``scale`` (so that the
    numbers look like degrees), with 2-D latitude/longitude and u/v on (time, depth, y, x)."""
    x = (np.arange(10) * 4.0 - 1800.0) / scale   # km / 100: -18 .. -17.64
    y = (np.arange(10) * 4.0 - 600.0) / scale
    with netCDF4.Dataset(path, "w") as ds:
        for name, n in (("time", 1), ("depth", 2), ("Y", 10), ("X", 10)):
            ds.createDimension(name, n)
        t = ds.createVariable("time", "f8", ("time",))
        t.units = "days since 2000-01-01"
        t[:] = [0.0]
        d = ds.createVariable("depth", "f8", ("depth",))
        d.units, d.positive = "m", "down"
        d[:] = [0.0, 10.0]
        for name, values, attrs in (("X", x, x_attrs), ("Y", y, y_attrs)):
            var = ds.createVariable(name, "f8", (name,))
            var.setncatts(attrs)
            var[:] = values
        if latlon:
            lon = ds.createVariable("longitude", "f8", ("Y", "X"))
            lon.units, lon.standard_name = "degrees_east", "longitude"
            lat = ds.createVariable("latitude", "f8", ("Y", "X"))
            lat.units, lat.standard_name = "degrees_north", "latitude"
            xx, yy = np.meshgrid(x * scale, y * scale)
            lon[:] = np.degrees(np.arctan2(xx, -yy))
            lat[:] = 90.0 - np.hypot(xx, yy) / 111.0
        if grid_mapping:
            gm = ds.createVariable("crs", "i4", ())
            gm.grid_mapping_name = grid_mapping
        for name, std in (("u", (uv_std or ("eastward_sea_water_velocity",
                                            "northward_sea_water_velocity"))[0]),
                          ("v", (uv_std or ("eastward_sea_water_velocity",
                                            "northward_sea_water_velocity"))[1])):
            var = ds.createVariable(name, "f4", ("time", "depth", "Y", "X"))
            var.units, var.standard_name = "m s-1", std
            if grid_mapping:
                var.grid_mapping = "crs"
            if latlon:
                var.coordinates = "longitude latitude"
            var[:] = np.full((1, 2, 10, 10), 0.1)
    return str(path)


@pytest.mark.parametrize("x_attrs,y_attrs,match", [
    pytest.param({"standard_name": "projection_x_coordinate", "units": "km", "axis": "X"},
                 {"standard_name": "projection_y_coordinate", "units": "km", "axis": "Y"},
                 "'X'/'Y' are projection coordinates but 'u' names no grid_mapping",
                 id="projection-standard-names"),
    pytest.param({"units": "km", "axis": "X"}, {"units": "km", "axis": "Y"},
                 "axis 'X' has units 'km', not degrees", id="km-units-only"),
    pytest.param({"units": "m", "axis": "X"}, {"units": "m", "axis": "Y"},
                 "axis 'X' has units 'm', not degrees", id="metre-units-only"),
    pytest.param({"units": "degrees", "axis": "X"}, {"units": "degrees", "axis": "Y"},
                 "axis 'X' has units 'degrees', not degrees", id="bare-degrees-is-not-cf"),
])
def test_projected_axes_are_refused(tmp_path, x_attrs, y_attrs, match):
    p = write_projected(tmp_path / "ps.nc", x_attrs=x_attrs, y_attrs=y_attrs, latlon=False)
    with pytest.raises(InputFileError, match=match):
        open_current_file(p)


def test_projected_grid_mapping_is_refused_even_with_degree_axes(tmp_path):
    deg = ({"units": "degrees_east"}, {"units": "degrees_north"})
    p = write_projected(tmp_path / "gm.nc", x_attrs=deg[0], y_attrs=deg[1],
                        grid_mapping="polar_stereographic")
    # (projected grids are read since issue 13; this mapping lacks its parameters, and degrees
    # are no projection coordinates: refused either way, naming the mapping)
    with pytest.raises(InputFileError, match=r"gm\.nc: grid_mapping 'crs' \(polar_stereographic\)"
                                             r" is not a projection pyproj knows"):
        open_current_file(p)
    # A latitude_longitude mapping is the regular grid itself: fine.
    p = write_projected(tmp_path / "ll.nc", x_attrs=deg[0], y_attrs=deg[1],
                        grid_mapping="latitude_longitude", latlon=False)
    with open_current_file(p) as f:
        assert f.lon.size == 10


def test_rotated_pole_is_refused_by_name(tmp_path):
    rot = ({"standard_name": "grid_longitude", "units": "degrees"},
           {"standard_name": "grid_latitude", "units": "degrees"})
    p = write_projected(tmp_path / "rot.nc", x_attrs=rot[0], y_attrs=rot[1], latlon=False)
    # (rotated poles are read through their grid_mapping since issue 13: without one the
    # rotation is unknown)
    with pytest.raises(InputFileError, match="rot.nc: 'X'/'Y' are projection coordinates but "
                                             "'u' names no grid_mapping"):
        open_current_file(p)
    deg = ({"units": "degrees_east"}, {"units": "degrees_north"})
    p = write_projected(tmp_path / "rgm.nc", x_attrs=deg[0], y_attrs=deg[1], latlon=False,
                        grid_mapping="rotated_latitude_longitude")
    with pytest.raises(InputFileError, match=r"rgm.nc: grid_mapping 'crs' "
                                             r"\(rotated_latitude_longitude\) is not a projection"):
        open_current_file(p)


def test_two_d_coordinates_named_are_used_or_refused_never_ignored(tmp_path):
    proj = ({"standard_name": "projection_x_coordinate", "units": "km"},
            {"standard_name": "projection_y_coordinate", "units": "km"})
    p = write_projected(tmp_path / "c.nc", x_attrs=proj[0], y_attrs=proj[1])
    with pytest.raises(InputFileError, match="'longitude' is a 2-D coordinate that varies along "
                                             "2 dimensions .*: a curvilinear grid"):
        open_current_file(p, options=ReaderOptions(lon_var="longitude", lat_var="latitude"))


def test_regular_two_d_coordinates_named_explicitly_are_used(tmp_path):
    with netCDF4.Dataset(tmp_path / "r.nc", "w") as ds:
        for name, n in (("t", 1), ("z", 2), ("j", 3), ("i", 4)):
            ds.createDimension(name, n)
        for name, dims, values, attrs in (
                ("t", ("t",), [0.0], {"units": "days since 2000-01-01"}),
                ("z", ("z",), [0.0, 5.0], {"units": "m", "positive": "down"}),
                ("j", ("j",), [0.0, 1.0, 2.0], {}),
                ("i", ("i",), [0.0, 1.0, 2.0, 3.0], {})):
            var = ds.createVariable(name, "f8", dims)
            var.setncatts(attrs)
            var[:] = values
        lon = ds.createVariable("plon", "f8", ("j", "i"))
        lon.units = "degrees_east"
        lon[:] = np.tile([20.0, 20.5, 21.0, 21.5], (3, 1))
        lat = ds.createVariable("plat", "f8", ("j", "i"))
        lat.units = "degrees_north"
        lat[:] = np.tile([[50.0], [50.5], [51.0]], (1, 4))
        for name in ("u", "v"):
            var = ds.createVariable(name, "f4", ("t", "z", "j", "i"))
            var.units = "m/s"
            var[:] = np.ones((1, 2, 3, 4))
    with open_current_file(str(tmp_path / "r.nc"),
                           options=ReaderOptions(lon_var="plon", lat_var="plat")) as f:
        assert f.lon.tolist() == [20.0, 20.5, 21.0, 21.5]
        assert f.lat.tolist() == [50.0, 50.5, 51.0]


def test_auxiliary_two_d_coordinates_must_agree_with_the_axes(tmp_path):
    deg = ({"units": "degrees_east"}, {"units": "degrees_north"})
    # The 2-D lon/lat are a polar-stereographic grid: nowhere near the 1-D "degree" axes.
    p = write_projected(tmp_path / "dis.nc", x_attrs=deg[0], y_attrs=deg[1])
    with pytest.raises(InputFileError, match="the 1-D axis 'X' and the 2-D coordinate "
                                             "'longitude' disagree"):
        open_current_file(p)


@pytest.mark.parametrize("std", ["sea_water_x_velocity", "x_sea_water_velocity",
                                 "sea_water_x_velocity_at_u_location"])
def test_grid_relative_components_are_refused(tmp_path, std):
    deg = ({"units": "degrees_east"}, {"units": "degrees_north"})
    p = write_projected(tmp_path / "gr.nc", x_attrs=deg[0], y_attrs=deg[1], latlon=False,
                        uv_std=(std, std.replace("x", "y", 1)))
    with pytest.raises(InputFileError, match=f"standard_name '{std}': a component along the "
                                             "model grid's axes"):
        open_current_file(p, options=ReaderOptions(u_var="u", v_var="v"))


def test_same_variable_twice_and_swapped_components_are_refused(tmp_path):
    attrs = {"uo": {"units": "m s-1", "standard_name": "eastward_sea_water_velocity"},
             "vo": {"units": "m s-1", "standard_name": "northward_sea_water_velocity"}}
    p = str(write_grid(tmp_path / "c.nc", uv_names=("uo", "vo"), uv_attrs=attrs))
    with pytest.raises(InputFileError, match="'uo' is given as both the eastward and the "
                                             "northward component"):
        open_current_file(p, options=ReaderOptions(u_var="uo", v_var="uo"))
    with pytest.raises(InputFileError, match=r"--u-var 'vo' has standard_name "
                                             r"'northward_sea_water_velocity', the other "
                                             r"component; are --u-var and --v-var swapped\?"):
        open_current_file(p, options=ReaderOptions(u_var="vo", v_var="uo"))


def test_time_option_on_a_file_with_its_own_time_is_refused(tmp_path):
    p = str(write_grid(tmp_path / "t.nc", times=(10.0,)))
    with pytest.raises(InputFileError, match=r"t\.nc: --time '2001-01-01' given, but the file "
                                             r"has its own time coordinate 'time' "
                                             r"\(2000-01-11T00:00:00Z\)"):
        open_current_file(p, options=ReaderOptions(time="2001-01-01"))
    # A time that does not decode to a real date may be given with --time.
    p = str(write_grid(tmp_path / "d.nc", times=(29.0,), calendar="360_day",
                       time_units="days since 2001-02-01"))
    with pytest.raises(InputFileError, match="2001-02-30 of calendar '360_day' has no Gregorian"):
        open_current_file(p)
    with open_current_file(p, options=ReaderOptions(time="2001-03-01")) as f:
        assert f.times == ["2001-03-01T00:00:00Z"]


def test_model_years_below_1000_keep_their_year_and_offsets_convert_to_utc(tmp_path):
    p = str(write_grid(tmp_path / "y21.nc", times=(20 * 360.0,), calendar="360_day",
                       time_units="days since 0001-01-01"))
    with open_current_file(p) as f:
        assert f.times == ["0021-01-01T00:00:00Z"]
    p = str(write_grid(tmp_path / "n.nc", time_mode="none"))
    with open_current_file(p, options=ReaderOptions(time="2020-01-01T18:00:00+02:00")) as f:
        assert f.times == ["2020-01-01T16:00:00Z"]


GFDL_MAP = {"u_var": "U", "v_var": "V"}


def test_gfdl_axis_options_that_name_no_axis_of_the_velocity_are_refused(real):
    path = real("gt4d011.cdf")
    with pytest.raises(InputFileError, match=r"--depth-var 'PSZW1_10' has dimensions "
                                             r"\('PSZW1_10',\), which are not one axis of the "
                                             r"velocity 'U' \('TIME1', 'PSZT1_10', 'PSYU35_55', "
                                             r"'PSXU91_108'\)"):
        open_current_file(path, options=ReaderOptions(depth_var="PSZW1_10", **GFDL_MAP))
    with pytest.raises(InputFileError, match="--lon-var 'PSYU' is a latitude") as err:
        open_current_file(path, options=ReaderOptions(lon_var="PSYU", **GFDL_MAP))
    assert "name it with --lon-var" not in str(err.value)
    with open_current_file(path, options=ReaderOptions(
            depth_var="PSZT1_10", lon_var="PSXU91_108", **GFDL_MAP)) as f:
        assert f.depth.size == 10 and f.lon.size == 18
