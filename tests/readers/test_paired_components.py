"""Components from two files: HYCOM (water_u/water_v, archive _3zu/_3zv with MT and Date) and
per-variable CMEMS downloads (uo, vo) paired when they share grid, levels and times exactly,
refused naming what differs, ``--u-file/--v-file`` where the pairing is ambiguous. Each file's
partner is written here in tmp_path from a real file's grid; expected values are read from the
files with netCDF4, never from the implementation."""

from __future__ import annotations

import json
import os
import sqlite3

import cftime
import netCDF4
import numpy as np
import pytest
from cli_helpers import one_line, run_cli

from ocean_current_core.readers import ReaderOptions
from ocean_current_core import CurrentDatabase
from ocean_current_core.archive import ZarrArchive
from ocean_current_core.errors import InputFileError
from ocean_current_core.field import current_field
from ocean_current_core.readers import open_current_files
from ocean_current_core.sources import open_source



def copy_without(src_path, dst_path, drop=(), add=None, change=None, subset=None):
    """Copy a NetCDF file's dimensions, attributes and variables except ``drop``; ``add``:
    name -> (like-variable, (data, attributes)) written with the like-variable's dimensions
    and attributes (updated); ``change``: name -> new data; ``subset``: dimension -> slice."""
    subset = subset or {}
    with netCDF4.Dataset(src_path) as src, netCDF4.Dataset(dst_path, "w") as dst:
        dst.setncatts({k: src.getncattr(k) for k in src.ncattrs()})
        for name, dim in src.dimensions.items():
            size = len(range(len(dim))[subset[name]]) if name in subset else len(dim)
            dst.createDimension(name, None if dim.isunlimited() else size)
        todo = [(n, v, None) for n, v in src.variables.items() if n not in drop]
        todo += [(n, src.variables[like], data) for n, (like, data) in (add or {}).items()]
        for name, var, data in todo:
            var.set_auto_maskandscale(False)
            fill = var.getncattr("_FillValue") if "_FillValue" in var.ncattrs() else None
            out = dst.createVariable(name, var.dtype, var.dimensions, fill_value=fill)
            attrs = {k: var.getncattr(k) for k in var.ncattrs() if k != "_FillValue"}
            if data is not None:
                attrs.update(data[1])
                data = data[0]
            out.setncatts(attrs)
            cut = tuple(subset.get(d, slice(None)) for d in var.dimensions)
            values = (change or {}).get(name, var[cut] if data is None else data)
            if var.ndim == 0:
                out.assignValue(values)
            else:
                out[...] = values
    return str(dst_path)


def northward_from(u):
    """A northward component made from an eastward one: valid where it is, another field."""
    return np.where(np.isfinite(u), -0.5 * u + 0.1, np.nan).astype(np.float32)


def hycom_pair(tmp_path, real):
    """The real HYCOM water_u file and a water_v file on its grid, written here; and one file
    holding both (the reference)."""
    u_path = real("hycom_glby_test_water_u.nc")
    with netCDF4.Dataset(u_path) as ds:
        u = np.ma.filled(ds["water_u"][:].astype(np.float64), np.nan)
    v = northward_from(u)
    v_path = copy_without(u_path, tmp_path / "hycom_glby_test_water_v.nc", drop=("water_u",),
                          add={"water_v": ("water_u", (v, {
                              "standard_name": "northward_sea_water_velocity",
                              "long_name": "Northward Water Velocity"}))})
    both = copy_without(u_path, tmp_path / "hycom_both.nc", add={"water_v": ("water_u", (v, {
        "standard_name": "northward_sea_water_velocity"}))})
    return u_path, v_path, both, u, v


def ingest(store, paths, **options):
    """Ingest in this process (the reference stores; the CLI is run for what it adds)."""
    if store.endswith(".zarr"):
        ZarrArchive.ingest(store, paths, options=ReaderOptions(**options))
    else:
        with CurrentDatabase(store, create=True) as db:
            db.ingest(paths, options=ReaderOptions(**options))


def snapshots(path):
    with open_source(str(path)) as src:
        return [src.snapshot(t) for t in src.times()]


def same_snapshots(a, b):
    sa, sb = snapshots(a), snapshots(b)
    assert [s.time for s in sa] == [s.time for s in sb]
    for x, y in zip(sa, sb):
        for name in ("lon", "lat", "depth", "u", "v"):
            np.testing.assert_array_equal(getattr(x, name), getattr(y, name), err_msg=name)




def test_the_pair_is_recorded_with_both_files_and_their_digests(tmp_path, real):
    import hashlib
    u_path, v_path, _, _, _ = hycom_pair(tmp_path, real)
    db = tmp_path / "p.db"
    CurrentDatabase(db, create=True).ingest([u_path, v_path])
    digest = [hashlib.sha256(open(p, "rb").read()).hexdigest() for p in (u_path, v_path)]
    with sqlite3.connect(db) as conn:
        path, sha, grid = conn.execute("SELECT path, sha256, grid FROM source_file").fetchone()
    assert path == f"{os.path.abspath(u_path)} + {os.path.abspath(v_path)}"
    assert sha == "+".join(digest)
    files = json.loads(grid)["component_files"]
    assert files["u"] == {"path": os.path.abspath(u_path), "variable": "water_u",
                          "sha256": digest[0]}
    assert files["v"]["variable"] == "water_v" and files["v"]["sha256"] == digest[1]
    ZarrArchive.ingest(str(tmp_path / "p.zarr"), [u_path, v_path])
    with open(tmp_path / "p.zarr" / "zarr.json") as fh:
        source = json.load(fh)["attributes"]["catalog"]["sources"][0]
    assert source["component_files"] == files and source["sha256"] == sha


# -- CMEMS per-variable downloads: uo and vo -----------------------------------------------
def cmems_pair(tmp_path, real):
    """Three days of the real CMEMS file (its grid and levels), as one file holding both
    components and as per-variable downloads, written here."""
    real_path = real("cmems_glo12_anfc_daily_french_coast_uovo.nc")
    days = {"time": slice(2, 5)}
    return (copy_without(real_path, tmp_path / "cmems_uovo.nc", subset=days),
            copy_without(real_path, tmp_path / "cmems_uo.nc", drop=("vo",), subset=days),
            copy_without(real_path, tmp_path / "cmems_vo.nc", drop=("uo",), subset=days))


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["sqlite", "zarr"])
def test_cmems_uo_and_vo_files_pair_as_the_file_holding_both(tmp_path, real, fmt):
    src, uo, vo = cmems_pair(tmp_path, real)
    ext = ".db" if fmt == "sqlite" else ".zarr"
    paired, single = str(tmp_path / f"paired{ext}"), str(tmp_path / f"single{ext}")
    if fmt == "sqlite":  # from the command line
        proc = run_cli("ingest", "--db", paired, "--quiet", "--u-file", uo, "--v-file", vo)
        assert proc.returncode == 0, proc.stderr
    else:
        ingest(paired, [], u_file=[uo], v_file=[vo])
    ingest(single, [src])
    same_snapshots(paired, single)
    with netCDF4.Dataset(src) as ds:
        u = np.ma.filled(ds["uo"][:].astype(np.float64), np.nan)  # 2025-02-08 .. 10
        v = np.ma.filled(ds["vo"][:].astype(np.float64), np.nan)
        lat, lon, depth = ds["latitude"][:], ds["longitude"][:], ds["depth"][:]
    k = np.argwhere(np.isfinite(u[1, 3]))[0]
    want = (u[1, 3, k[0], k[1]], v[1, 3, k[0], k[1]])
    if fmt == "zarr":
        with open_source(paired) as src:
            got = current_field(src, "2025-02-09").velocity(float(lat[k[0]]), float(lon[k[1]]),
                                                            float(depth[3]), "trilinear")
        assert got == pytest.approx(want, abs=1e-7)
        return
    proc = run_cli("query", "--db", paired, "--time", "2025-02-09", "--lat", repr(float(lat[k[0]])),
               "--lon", repr(float(lon[k[1]])), "--depth", repr(float(depth[3])), "--method",
               "trilinear", "--json")
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    got = (out["u"], out["v"])
    assert got == pytest.approx(want, abs=1e-7)


# -- HYCOM archive files: _3zu/_3zv with MT and Date ---------------------------------------
def archv_file(path, component, *, days=(0.0, 1.0), date_shift=None, lat0=-10.0,
               depths=(0.0, 10.0, 30.0), seed=0):
    """A HYCOM archv2ncdf3z-like file holding one component ('u' or 'v'): MT (days since
    1900-12-31) and Date (YYYYMMDD.f) along it, Depth, 1-D Latitude/Longitude."""
    base = cftime.date2num(cftime.DatetimeGregorian(2020, 3, 1, 6), "days since 1900-12-31",
                           "standard")
    mt = base + np.asarray(days)
    ny, nx = 4, 5
    rng = np.random.default_rng(seed)
    data = rng.normal(0.0, 0.3, (len(days), len(depths), ny, nx))
    data[:, -1, 0, 0] = np.nan  # a cell below the seabed
    with netCDF4.Dataset(path, "w", format="NETCDF3_64BIT_OFFSET") as ds:
        ds.createDimension("MT", None)
        for n, size in (("Depth", len(depths)), ("Y", ny), ("X", nx)):
            ds.createDimension(n, size)
        t = ds.createVariable("MT", "f8", ("MT",))
        t.long_name, t.units, t.calendar, t.axis = "time", "days since 1900-12-31 00:00:00", \
            "standard", "T"
        t[:] = mt
        d = ds.createVariable("Date", "f8", ("MT",))
        d.long_name, d.units, d.C_format = "date", "day as %Y%m%d.%f", "%13.4f"
        dates = []
        for x in mt + (np.zeros(len(days)) if date_shift is None else np.asarray(date_shift)):
            when = cftime.num2date(x, "days since 1900-12-31", "standard")
            dates.append(when.year * 10000 + when.month * 100 + when.day +
                         (when.hour * 3600 + when.minute * 60 + when.second) / 86400.0)
        d[:] = dates
        z = ds.createVariable("Depth", "f4", ("Depth",))
        z.standard_name, z.units, z.positive, z.axis = "depth", "m", "down", "Z"
        z[:] = depths
        la = ds.createVariable("Latitude", "f4", ("Y",))
        la.standard_name, la.units = "latitude", "degrees_north"
        la[:] = lat0 + 0.08 * np.arange(ny)
        lo = ds.createVariable("Longitude", "f4", ("X",))
        lo.standard_name, lo.units = "longitude", "degrees_east"
        lo[:] = 150.0 + 0.08 * np.arange(nx)
        var = ds.createVariable(component, "f4", ("MT", "Depth", "Y", "X"),
                                fill_value=np.float32(1.267651e30))
        var.standard_name = {"u": "eastward_sea_water_velocity",
                             "v": "northward_sea_water_velocity"}[component]
        var.units, var.long_name = "m/s", f" {component}-veloc. [90H]"
        var[:] = np.ma.masked_invalid(data)
    return str(path), data


def test_hycom_archive_pair_with_date_that_agrees(tmp_path):
    u_path, u = archv_file(tmp_path / "archv.2020_061_06_3zu.nc", "u", seed=1)
    v_path, v = archv_file(tmp_path / "archv.2020_061_06_3zv.nc", "v", seed=2)
    files = open_current_files([u_path, v_path])
    try:
        assert len(files) == 1
        f = files[0]
        assert f.times == ["2020-03-01T06:00:00Z", "2020-03-02T06:00:00Z"]
        for k in range(2):
            got_u, got_v = f.read_step(k)
            np.testing.assert_array_equal(got_u, u[k].astype(np.float32).astype(np.float64))
            np.testing.assert_array_equal(got_v, v[k].astype(np.float32).astype(np.float64))
    finally:
        for f in files:
            f.close()


@pytest.mark.slow
def test_hycom_date_that_disagrees_with_mt_is_refused_or_chosen(tmp_path):
    u_path, _ = archv_file(tmp_path / "a_3zu.nc", "u", date_shift=(0.0, 1.0))
    v_path, _ = archv_file(tmp_path / "a_3zv.nc", "v", date_shift=(0.0, 1.0))
    with pytest.raises(InputFileError, match=r"a_3zu\.nc \+ .*a_3zv\.nc: the time axis 'MT' "
                       r"says 2020-03-02T06:00:00Z \(43526\.25 days since 1900-12-31 00:00:00\) "
                       r"but 'Date' says 2020-03-03T06:00:00Z \(20200303\.250000\) at step 1, "
                       r"86400 s apart; choose one with --time-source axis or --time-source "
                       "date"):
        open_current_files([u_path, v_path])
    for source, second in (("axis", "2020-03-02T06:00:00Z"), ("date", "2020-03-03T06:00:00Z")):
        files = open_current_files([u_path, v_path], options=ReaderOptions(time_source=source))
        assert files[0].times == ["2020-03-01T06:00:00Z", second]
        files[0].close()
    # one file alone: the same check
    with pytest.raises(InputFileError, match=r"a_3zu\.nc: .*no northward"):
        open_current_files([u_path])
    db = str(tmp_path / "a.db")
    proc = run_cli("ingest", "--db", db, "--quiet", "--time-source", "date", u_path, v_path)
    assert proc.returncode == 0, proc.stderr
    with CurrentDatabase(db) as store:
        assert store.times() == ["2020-03-01T06:00:00Z", "2020-03-03T06:00:00Z"]


def test_time_source_on_a_file_without_date_is_refused(tmp_path, real):
    with pytest.raises(InputFileError, match=r"--time-source date: the file has no Date "
                       "variable"):
        open_current_files([real("GLORYS_NA_20120101.nc")],
                           options=ReaderOptions(time_source="date"))


def test_a_date_a_second_off_is_still_the_same_time(tmp_path):
    u_path, _ = archv_file(tmp_path / "s_3zu.nc", "u", date_shift=(0.0, 0.9 / 86400))
    v_path, _ = archv_file(tmp_path / "s_3zv.nc", "v", date_shift=(0.0, 0.9 / 86400))
    files = open_current_files([u_path, v_path])
    assert files[0].times[1] == "2020-03-02T06:00:00Z"
    files[0].close()


# -- what keeps two files apart ------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("v_kwargs,pattern", [
    pytest.param({"lat0": -10.5}, r"their latitudes 'Latitude' differ: at index 0 -10 "
                 r"in b_3zu\.nc, -10\.5 in b_3zv\.nc", id="grid"),
    pytest.param({"depths": (0.0, 10.0, 40.0)}, r"their depth levels 'Depth' differ: at index 2 "
                 r"30 in b_3zu\.nc, 40 in b_3zv\.nc", id="level-values"),
    pytest.param({"depths": (0.0, 10.0)}, r"their depth levels 'Depth' differ in number: 3 in "
                 r"b_3zu\.nc, 2 in b_3zv\.nc", id="level-count"),
    pytest.param({"days": (0.0, 2.0)}, r"their times 'MT' differ: at index 1 "
                 r"2020-03-02T06:00:00Z \(43526\.25\) in b_3zu\.nc, 2020-03-03T06:00:00Z "
                 r"\(43527\.25\) in b_3zv\.nc", id="times"),
    pytest.param({"days": (0.0,)}, r"their times 'MT' differ in number: 2 in b_3zu\.nc, 1 "
                 r"in b_3zv\.nc", id="time-count"),
    pytest.param({"date_shift": (0.0, 0.5)}, r"their 'Date' values differ: at index 1 "
                 r"20200302\.25 in b_3zu\.nc, 20200302\.75 in b_3zv\.nc", id="date"),
])
def test_pairs_that_differ_are_refused_naming_what_differs(tmp_path, request, v_kwargs,
                                                           pattern):
    u_path, _ = archv_file(tmp_path / "b_3zu.nc", "u")
    v_path, _ = archv_file(tmp_path / "b_3zv.nc", "v", **v_kwargs)
    with pytest.raises(InputFileError, match=r"b_3zu\.nc \+ .*b_3zv\.nc: cannot pair 'u' with "
                       r"'v': " + pattern):
        open_current_files([u_path, v_path])
    with pytest.raises(InputFileError, match=r"cannot pair 'u' with 'v': " + pattern):
        open_current_files([], options=ReaderOptions(u_file=[u_path], v_file=[v_path]))
    if request.node.callspec.id == "times":  # and from the command line, in one line
        db = str(tmp_path / "d.db")
        one_line(run_cli("ingest", "--db", db, u_path, v_path),
                 r"cannot pair 'u' with 'v': " + pattern)
        assert not os.path.exists(db)


@pytest.mark.slow
def test_a_daily_series_pairs_by_its_times_and_ambiguity_is_refused(tmp_path):
    u1, _ = archv_file(tmp_path / "d1_3zu.nc", "u", days=(0.0,), seed=3)
    u2, _ = archv_file(tmp_path / "d2_3zu.nc", "u", days=(1.0,), seed=4)
    v1, _ = archv_file(tmp_path / "d1_3zv.nc", "v", days=(0.0,), seed=5)
    v2, _ = archv_file(tmp_path / "d2_3zv.nc", "v", days=(1.0,), seed=6)
    files = open_current_files([v2, u1, v1, u2])
    try:
        assert sorted((f.name, f.times[0]) for f in files) == [
            ("d1_3zu.nc + d1_3zv.nc", "2020-03-01T06:00:00Z"),
            ("d2_3zu.nc + d2_3zv.nc", "2020-03-02T06:00:00Z")]
    finally:
        for f in files:
            f.close()
    # two eastward files that fit one northward one: ambiguous, paired by hand
    other, _ = archv_file(tmp_path / "x1_3zu.nc", "u", days=(0.0,), seed=7)
    with pytest.raises(InputFileError, match=r"d1_3zv\.nc: holds only the northward component "
                       r"and could pair with .*d1_3zu\.nc, .*x1_3zu\.nc .*--u-file F --v-file G"):
        open_current_files([u1, other, v1])
    db = str(tmp_path / "x.db")
    proc = run_cli("ingest", "--db", db, "--quiet", "--u-file", other, "--v-file", v1)
    assert proc.returncode == 0, proc.stderr
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT name FROM source_file").fetchall() == [
            ("x1_3zu.nc + d1_3zv.nc",)]
    # an eastward file with no northward partner among several
    odd, _ = archv_file(tmp_path / "o_3zu.nc", "u", days=(5.0,), seed=8)
    with pytest.raises(InputFileError, match=r"o_3zu\.nc: holds only the eastward component "
                       r"'u' and none of the files holding a northward one shares its grid, "
                       r"levels and times \(d1_3zv\.nc: their times 'MT' differ: at index 0 "
                       r"2020-03-06T06:00:00Z \(43530\.25\) in o_3zu\.nc, "
                       r"2020-03-01T06:00:00Z \(43525\.25\) in d1_3zv\.nc; d2_3zv\.nc: .*\); "
                       r"name the pairs with --u-file F --v-file G"):
        open_current_files([odd, u2, v1, v2])


@pytest.mark.slow
def test_explicit_pairs_are_checked(tmp_path, real):
    u_path, _ = archv_file(tmp_path / "e_3zu.nc", "u")
    v_path, _ = archv_file(tmp_path / "e_3zv.nc", "v")
    with pytest.raises(InputFileError, match=r"--u-file given 1 time\(s\) but --v-file 0"):
        open_current_files([], options=ReaderOptions(u_file=[u_path]))
    with pytest.raises(InputFileError, match=r"e_3zv\.nc: no eastward velocity component to "
                       "pair"):
        open_current_files([], options=ReaderOptions(u_file=[v_path], v_file=[u_path]))
    both = real("GLORYS_NA_20120101.nc")
    with pytest.raises(InputFileError, match=r"GLORYS_NA_20120101\.nc: holds both components "
                       r"\('uo' and 'vo'\); only files holding one component each are paired"):
        open_current_files([], options=ReaderOptions(u_file=[both], v_file=[v_path]))
    with pytest.raises(InputFileError, match=r"e_3zu\.nc: given both as a FILE and with "
                       "--u-file"):
        open_current_files([u_path], options=ReaderOptions(u_file=[u_path], v_file=[v_path]))
    from ocean_current_core.apps.cli import build_parser
    from ocean_current_core.errors import InvalidQueryError
    args = build_parser().parse_args(["ingest", "--db", str(tmp_path / "n.db")])
    with pytest.raises(InvalidQueryError, match="give the files to ingest"):
        args.func(args)
    one_line(run_cli("ingest", "--db", str(tmp_path / "n.db"), v_path),
             r"e_3zv\.nc: no eastward velocity component .*or give the file holding the other "
             "component with it")


def test_a_whole_day_date_is_compared_by_its_day(tmp_path):
    path, _ = archv_file(tmp_path / "i_3zu.nc", "u")
    with netCDF4.Dataset(path, "a") as ds:  # Date as an integer day: 06:00 is on that day
        ds.renameVariable("Date", "Date_f")
        ds["Date_f"].units = "1"
        d = ds.createVariable("Date", "i4", ("MT",))
        d.units = "day as %Y%m%d.%f"
        d[:] = [20200301, 20200302]
    v_path = copy_without(path, tmp_path / "i_3zv.nc", drop=("u",), add={"v": ("u", (
        np.zeros((2, 3, 4, 5), np.float32), {"standard_name": "northward_sea_water_velocity"}))})
    files = open_current_files([path, v_path])
    assert files[0].times == ["2020-03-01T06:00:00Z", "2020-03-02T06:00:00Z"]
    files[0].close()
