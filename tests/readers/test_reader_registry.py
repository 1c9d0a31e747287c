"""Issue 22 part 2: the readers' formats as a registry the dispatcher asks in order, the reader
options as one frozen value, the archive's reader and writer apart, and the interpolation
methods registering themselves."""

from __future__ import annotations

import dataclasses

import netCDF4
import numpy as np
import pytest

from nc_factory import month_file
from ocean_current_core.archive import ArchiveReader, ZarrArchive
from ocean_current_core.archive import reader as archive_reader
from ocean_current_core.archive import writer as archive_writer
from ocean_current_core.errors import InputFileError, InvalidQueryError
from ocean_current_core.interpolation import parse_method
from ocean_current_core.interpolation import (REGISTRY, Interpolator, NearestInterpolator,
                                              TableInterpolator, register)
from ocean_current_core.readers import (FORMATS, Format, ReaderOptions, open_current_file,
                                        open_current_files, read_dataset)
from ocean_current_core.readers.cf_grids import GridFile
from ocean_current_core.readers.regular import CurrentFile
from ocean_current_core.readers.roms import ModelFile


# ---------------------------------------------------------------------------- options
def test_reader_options_are_one_frozen_value():
    o = ReaderOptions(u_var="U", u_file=["a.nc"], v_file=["b.nc"])
    assert o.u_file == ("a.nc",) and o.v_file == ("b.nc",)  # as argparse gives them: tuples
    assert ReaderOptions(u_file=None).u_file == ()
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.u_var = "V"  # type: ignore[misc]
    assert hash(o) == hash(ReaderOptions(u_var="U", u_file=("a.nc",), v_file=("b.nc",)))
    with pytest.raises(TypeError, match="unexpected keyword argument 'u_variable'"):
        ReaderOptions(u_variable="U")  # type: ignore[call-arg]


def test_the_cli_builds_the_options_the_readers_take():
    from ocean_current_core.apps.cli import READER_OPTIONS, _reader_options, build_parser
    args = build_parser().parse_args(["ingest", "--db", "x.db", "--u-var", "U", "--v-var", "V",
                                      "--u-file", "a.nc", "--v-file", "b.nc", "f.nc"])
    o = _reader_options(args)
    assert (o.u_var, o.v_var, o.u_file, o.v_file, o.time) == ("U", "V", ("a.nc",), ("b.nc",),
                                                              None)
    assert set(READER_OPTIONS) == {f.name for f in dataclasses.fields(ReaderOptions)}


# ---------------------------------------------------------------------------- the dispatcher
@pytest.mark.parametrize("name,options,fmt,kind", [
    ("croco_his.nc", {}, "roms", ModelFile),
    ("Nordic_subset_day1.nc", {}, "roms", ModelFile),
    ("GLORYS_NA_20120101.nc", {}, "regular", CurrentFile),
    ("gt4d011.cdf", {"u_var": "U", "v_var": "V"}, "regular", CurrentFile),
])
def test_each_real_file_is_claimed_by_its_format_first(real, name, options, fmt, kind):
    assert [f.name for f in FORMATS] == ["roms", "cf_grids", "regular"]
    o = ReaderOptions(**options)
    with netCDF4.Dataset(real(name)) as ds:
        claims = [f.name for f in FORMATS if f.claims(ds, o)]
    assert claims[0] == fmt
    assert claims[-1] == "regular"  # the fallback claims every file
    if name != "croco_his.nc":  # CROCO's history file needs its grid file: the claim is enough
        with open_current_file(real(name), o) as f:
            assert type(f) is kind


def test_a_projected_cf_file_is_claimed_by_the_cf_grid_reader(tmp_path):
    from test_crs_from_file import PS_CF, PS_X, PS_Y, projected_file
    path = tmp_path / "p.nc"
    projected_file(path, PS_X, PS_Y, PS_CF)
    with netCDF4.Dataset(path) as ds:
        assert [f.name for f in FORMATS if f.claims(ds, ReaderOptions())] == ["cf_grids",
                                                                              "regular"]
    with open_current_file(str(path)) as f:
        assert type(f) is GridFile


def test_a_format_added_to_the_registry_is_asked_in_its_place(tmp_path):
    path = month_file(tmp_path, "m.nc", (1.0,))
    with netCDF4.Dataset(path, "a") as ds:
        ds.setncattr("product", "refused-by-test")

    def claims(ds, options):
        return "product" in ds.ncattrs() and ds.getncattr("product") == "refused-by-test"

    def refuse(ds, path, size, options):
        raise InputFileError(f"{path}: the test's format refuses it ({size} bytes)")

    mine = Format("test", claims, refuse)
    FORMATS.insert(len(FORMATS) - 1, mine)  # before the fallback
    try:
        with pytest.raises(InputFileError, match=r"m\.nc: the test's format refuses it \(\d+ "):
            open_current_file(path)
    finally:
        FORMATS.remove(mine)
    with open_current_file(path) as f:  # gone again: the regular reader takes it
        assert type(f) is CurrentFile


def test_read_dataset_gives_what_open_current_file_gives(tmp_path):
    path = month_file(tmp_path, "m.nc", (1.0, 2.0))
    with netCDF4.Dataset(path) as ds:
        a = read_dataset(ds, path, 0, ReaderOptions())
        ua, va = a.read_step(1)
    with open_current_file(path) as b:
        ub, vb = b.read_step(1)
        assert a.times == b.times
    np.testing.assert_array_equal(ua, ub)
    np.testing.assert_array_equal(va, vb)


def test_options_only_one_format_takes_are_refused_on_the_others(tmp_path):
    path = month_file(tmp_path, "m.nc", (1.0,))
    with pytest.raises(InputFileError, match="--grid and --time-origin are for ROMS/CROCO "
                                             "model files; this is not one"):
        open_current_files([path], ReaderOptions(time_origin="2000-01-01"))
    with pytest.raises(InputFileError, match="--crs is for projected grids"):
        open_current_file(path, ReaderOptions(crs="EPSG:3413"))


# ---------------------------------------------------------------------------- the archive
def test_the_archives_reader_and_writer_are_apart(tmp_path):
    path = str(tmp_path / "a.zarr")
    assert ZarrArchive.ingest is archive_writer.ingest
    assert ZarrArchive.delete is archive_writer.delete
    assert ZarrArchive.compact is archive_writer.compact
    assert not hasattr(ArchiveReader, "ingest")
    written = archive_writer.ingest(path, [month_file(tmp_path, "m.nc", (1.0, 2.0))], tile=2)
    assert len(written) == 2
    a, b = archive_reader.ArchiveReader(path), ZarrArchive(path)
    assert a.times() == b.times() == written
    np.testing.assert_array_equal(a.snapshot().u, b.snapshot().u)
    assert a.info() == b.info()


# ---------------------------------------------------------------------------- interpolation
def test_each_method_builds_the_class_its_module_registered():
    from test_interpolation import make_snapshot
    snap = make_snapshot(lambda x, y, z: 0.1 + 0 * x)
    assert REGISTRY["nearest"] is NearestInterpolator
    for m in ("trilinear", "newton", "spline", "pchip"):
        assert REGISTRY[m] is TableInterpolator
        assert type(Interpolator(snap, m)) is TableInterpolator
    assert type(Interpolator(snap, "nearest")) is NearestInterpolator
    # A name is checked once, at the edge (parse_method); the registry takes a Method.
    with pytest.raises(InvalidQueryError, match="unknown interpolation method 'cubic' "
                                                r"\(choose one of nearest, trilinear"):
        Interpolator(snap, parse_method("cubic"))


def test_a_method_registered_twice_or_unknown_is_refused():
    with pytest.raises(ValueError, match="interpolation method 'spline' is registered twice "
                                         r"\(TableInterpolator and Twice\)"):
        @register("spline")
        class Twice(TableInterpolator):
            pass
    with pytest.raises(InvalidQueryError, match="unknown interpolation method 'cubic'"):
        @register("cubic")
        class Unknown(TableInterpolator):
            pass
    assert REGISTRY["spline"] is TableInterpolator and "cubic" not in REGISTRY
