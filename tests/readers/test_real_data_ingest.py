"""Every real file of ../shared/data with both components goes in, and every valid cell read
back from the database equals what netCDF4 reads from the file (after unit conversion)."""

from __future__ import annotations

import netCDF4
import numpy as np
import pytest

from ocean_current_core.readers import ReaderOptions
from ocean_current_core import CurrentDatabase
from ocean_current_core.errors import InputFileError

# (file, u variable, v variable, factor to m/s, mapping options)
REAL_FILES = [
    pytest.param("cmems_glo12_anfc_daily_french_coast_uovo.nc", "uo", "vo", 1.0, {}, id="cmems"),
    pytest.param("GLORYS_coarse_test_data.nc", "uo", "vo", 1.0, {}, id="glorys-coarse"),
    pytest.param("GLORYS_NA_20120101.nc", "uo", "vo", 1.0, {}, id="glorys-packed"),
    pytest.param("cmems_glo12_profile_ship_uv.nc", "uo", "vo", 1.0, {}, id="cmems-profile"),
    pytest.param("gt4d011.cdf", "U", "V", 0.01, {"u_var": "U", "v_var": "V"}, id="gfdl-mom"),
]


def _independent_cells(path, uname, vname, factor):
    """{(time index, lon mod 360, lat, depth): (u, v)} read with netCDF4 only."""
    with netCDF4.Dataset(path) as ds:
        u, v = ds[uname], ds[vname]
        dims = u.dimensions
        coords = {d: np.asarray(ds[d][:], dtype=float) for d in dims}
        ua = np.ma.filled(np.ma.asarray(u[:]).astype(float), np.nan) * factor
        va = np.ma.filled(np.ma.asarray(v[:]).astype(float), np.nan) * factor
    ok = np.isfinite(ua) & np.isfinite(va)
    roles = []
    for d in dims:
        units = ""
        with netCDF4.Dataset(path) as ds:
            units = getattr(ds[d], "units", "")
        roles.append("lon" if "east" in units else "lat" if "north" in units
                     else "time" if "since" in units else "depth")
    out = {}
    for idx in zip(*np.nonzero(ok)):
        key = {r: coords[d][i] for r, d, i in zip(roles, dims, idx)}
        t = [i for r, i in zip(roles, idx) if r == "time"]
        out[(t[0] if t else 0, round(key["lon"] % 360.0, 4), round(key["lat"], 4),
             round(key["depth"], 3))] = (ua[idx], va[idx])
    return out, int(ua.size)


@pytest.mark.slow
@pytest.mark.parametrize("name,uname,vname,factor,options", REAL_FILES)
def test_real_file_round_trip(tmp_path, real, name, uname, vname, factor, options):
    path = real(name)
    db = CurrentDatabase(tmp_path / "real.db", create=True)
    [result] = db.ingest([path], options=ReaderOptions(**options))
    expected, total = _independent_cells(path, uname, vname, factor)
    assert result.rows == len(expected) > 0
    got = {}
    for i, t in enumerate(result.times):
        for lon, lat, depth, u, v in db.connection.execute(
                "SELECT lon, lat, depth, u, v FROM current_data WHERE time = ?", (t,)):
            got[(i, round(lon % 360.0, 4), round(lat, 4), round(depth, 3))] = (u, v)
    assert got.keys() == expected.keys()  # every valid cell, and no invalid one
    worst = max(max(abs(got[k][0] - e[0]), abs(got[k][1] - e[1])) for k, e in expected.items())
    assert worst == 0.0
    # The fast path holds the same values.
    snap = db.snapshot(result.times[-1])
    assert np.isfinite(snap.u).sum() == sum(1 for k in expected if k[0] == len(result.times) - 1)
    db.close()


def test_hycom_file_without_northward_component_is_refused(tmp_path, real):
    path = real("hycom_glby_test_water_u.nc")
    db = CurrentDatabase(tmp_path / "real.db", create=True)
    with pytest.raises(InputFileError, match=r"hycom_glby_test_water_u\.nc: no northward "
                                             r"velocity component"):
        db.ingest([path])
    assert db.times() == []


@pytest.mark.slow
def test_all_real_files_each_in_its_store_and_read_together(tmp_path, real):
    # One grid per store (issue 20): the five products are five stores, read together in
    # priority order (store.grids, layered); into one database they are refused.
    from ocean_current_core.errors import GridMismatchError
    from ocean_current_core.layered import layered_field

    names = [p.values[0] for p in REAL_FILES]
    with pytest.raises(GridMismatchError, match="given in the same ingest"):
        CurrentDatabase(tmp_path / "all.db", create=True).ingest(
            [real(n) for n in names if n != "gt4d011.cdf"])
    dbs = []
    for n in names:
        db = CurrentDatabase(tmp_path / f"{n}.db", create=True)
        db.ingest([real(n)], options=ReaderOptions(
            **({"u_var": "U", "v_var": "V"} if n == "gt4d011.cdf" else {})))
        dbs.append(db)
    assert sum(len(db.times()) for db in dbs) == 9 + 1 + 1 + 5 + 25
    gfdl = dbs[names.index("gt4d011.cdf")].snapshot("1982-08-17")
    assert gfdl.lon.min() == pytest.approx(221.0 - 360.0)  # longitudes > 180 normalised
    assert np.nanmax(np.abs(gfdl.u)) < 2.0  # cm/sec converted to m/s
    # Each store at its own first snapshot (no --time): nothing blended across them; a time
    # outside a store's snapshots skips it (linear: nothing is extrapolated).
    field = layered_field(dbs)
    lat, lon, depth = np.array([48.0, 0.0, 60.0]), np.array([-3.0, 0.0, -5.0]), \
        np.array([1.0, 10.0, 10.0])
    u, v, k = field.velocity_from(lat, lon, depth)
    assert np.all(k >= 0) and np.all(np.isfinite(u))
    assert names[k[1]] == "cmems_glo12_profile_ship_uv.nc"
    for j in range(3):
        alone = layered_field([dbs[k[j]]])
        assert u[j] == pytest.approx(alone.velocity(lat[j], lon[j], depth[j])[0], abs=1e-14)
    assert [n for n, _ in layered_field(dbs, "2020-01-01T00:00:00Z",
                                        time_interpolation="linear").skipped] == [
        dbs[names.index(n)].path for n in ("cmems_glo12_anfc_daily_french_coast_uovo.nc",
                                           "cmems_glo12_profile_ship_uv.nc", "gt4d011.cdf")]
    for db in dbs:
        db.close()
