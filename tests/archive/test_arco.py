"""Reading archives as others publish them (issue 11): Copernicus Marine's ARCO layouts
(labelled synthetic fixtures written here), locally and over HTTP from a server on 127.0.0.1,
with the same answers as the same data ingested from NetCDF into the SQLite store."""

from __future__ import annotations

import os

import numpy as np
import pytest
from http_helpers import serving
from nc_factory import write_grid

from ocean_current_core import CurrentDatabase, current_field
from ocean_current_core.archive.arco import ArcoArchive
from ocean_current_core.errors import DatabaseError
from ocean_current_core.interpolation import METHODS
from ocean_current_core.sources import open_source
from ocean_current_core.tiles import tiled_field

LON = np.arange(-5.0, -5.0 + 24 * 0.25, 0.25)          # 24 columns
LAT = np.arange(40.0, 40.0 + 18 * 0.25, 0.25)          # 18 rows
DEPTH = np.array([0.494, 1.54, 2.65, 5.08, 10.5, 22.8, 47.4, 92.3])
HOURS = np.array([659_016.0, 659_040.0, 659_064.0])    # 2025-03-07..09 daily, hours since 1950
FILL = np.float32(9.969209968386869e36)


def truth():
    """Smooth currents with land (a corner) and a seabed (deep levels missing inland)."""
    t, z, y, x = np.meshgrid(np.arange(3), DEPTH, LAT, LON, indexing="ij")
    u = (0.3 * np.sin(np.radians(40 * x)) * np.cos(np.radians(30 * y)) * np.exp(-z / 60)
         + 0.01 * t)
    v = 0.2 * np.cos(np.radians(25 * x)) * np.exp(-z / 80) - 0.005 * t
    land = (x > -1.0) & (y > 43.0)
    seabed = (z > 30.0) & (x > -2.5)
    for a in (u, v):
        a[land | seabed] = np.nan
    return u.astype(np.float32).astype(np.float64), v.astype(np.float32).astype(np.float64)


def write_arco(path, layout: str):
    """A Zarr v2 store as the toolbox's ARCO datasets are laid out (xarray's conventions:
    ``_ARRAY_DIMENSIONS``, consolidated ``.zmetadata``). SYNTHETIC data."""
    import zarr
    u, v = truth()
    g = zarr.open_group(str(path), mode="w", zarr_format=2)
    g.attrs.update({"title": "SYNTHETIC fixture in the CMEMS ARCO layout", "synthetic": "true"})
    if layout == "geoChunked":
        zname, zvals = "elevation", -DEPTH[::-1]        # negative, ascending
        chunks = (3, 2, 8, 8)
        data = {"uo": u[:, ::-1], "vo": v[:, ::-1]}
    else:
        zname, zvals = "depth", DEPTH
        chunks = (1, 1, 18, 24)
        data = {"uo": u, "vo": v}
    for name, values, attrs in (
            ("time", HOURS, {"units": "hours since 1950-01-01", "calendar": "gregorian",
                             "standard_name": "time"}),
            (zname, zvals, {"units": "m", "positive": "up" if zname == "elevation" else
                            "down"}),
            ("latitude", LAT, {"units": "degrees_north", "standard_name": "latitude"}),
            ("longitude", LON, {"units": "degrees_east", "standard_name": "longitude"})):
        a = g.create_array(name, shape=values.shape, dtype="f8", chunks=values.shape,
                           attributes={**attrs, "_ARRAY_DIMENSIONS": [name]})
        a[:] = values
    for name, std in (("uo", "eastward_sea_water_velocity"),
                      ("vo", "northward_sea_water_velocity")):
        dims = {"_ARRAY_DIMENSIONS": ["time", zname, "latitude", "longitude"],
                "standard_name": std, "units": "m s-1"}
        values = data[name]
        if layout == "geoChunked":
            a = g.create_array(name, shape=values.shape, dtype="f4", chunks=chunks,
                               fill_value=FILL, attributes=dims)
            a[:] = np.where(np.isfinite(values), values, FILL).astype(np.float32)
        else:  # packed int16, as xarray writes a packed NetCDF
            packed = np.where(np.isfinite(values), np.round(values / 1e-4), -32767)
            a = g.create_array(name, shape=values.shape, dtype="i2", chunks=chunks,
                               fill_value=-32767, attributes={
                                   **dims, "scale_factor": 1e-4, "add_offset": 0.0,
                                   "_FillValue": -32767})
            a[:] = packed.astype(np.int16)
    zarr.consolidate_metadata(str(path))
    return str(path)


def reference_db(tmp_path, layout):
    """The same numbers as NetCDF in the SQLite store: the independent path."""
    u, v = truth()
    if layout == "timeChunked":  # what the packed store holds
        u, v = (np.round(a / 1e-4) * 1e-4 for a in (u, v))
    nc = write_grid(tmp_path / f"{layout}.nc", lon=LON, lat=LAT, depth=DEPTH,
                    times=tuple(HOURS), time_units="hours since 1950-01-01", u=u, v=v,
                    dtype="f8")
    db = CurrentDatabase(tmp_path / f"{layout}.db", create=True)
    db.ingest([str(nc)])
    return db


@pytest.fixture
def served(tmp_path):
    """A real HTTP server on 127.0.0.1 at an ephemeral port, serving tmp_path; stopped."""
    with serving(str(tmp_path)) as url:
        yield url


@pytest.mark.slow
@pytest.mark.parametrize("layout", ["geoChunked", "timeChunked"])
def test_published_layouts_give_the_databases_answers_locally_and_over_http(
        tmp_path, served, layout):
    store = write_arco(tmp_path / f"{layout}.zarr", layout)
    db = reference_db(tmp_path, layout)
    rng = np.random.default_rng(3)
    n = 3000
    lat = rng.uniform(LAT[0], LAT[-1], n)
    lon = rng.uniform(LON[0], LON[-1], n)
    z = rng.uniform(0.0, DEPTH[-1], n)
    # Every method and both time modes locally; over HTTP (the same code path above the
    # store) two methods, to keep the test short.
    for location, methods in ((store, METHODS), (f"{served}/{layout}.zarr",
                                                 ("trilinear", "spline"))):
        arc = open_source(location)
        assert isinstance(arc, ArcoArchive)
        assert arc.times() == db.times()
        np.testing.assert_array_equal(arc.grid(arc.times()[0]).depth, DEPTH)
        for method in methods:
            for t, mode in (("2025-03-08", "none"), ("2025-03-08T06:00:00Z", "linear")):
                a = tiled_field(arc, t, time_interpolation=mode, tile=(9, 12))
                b = current_field(db, t, time_interpolation=mode)
                ua, va = a.velocity(lat, lon, z, method)
                ub, vb = b.velocity(lat, lon, z, method)
                np.testing.assert_allclose(ua, ub, rtol=0, atol=1e-12, equal_nan=True)
                np.testing.assert_allclose(va, vb, rtol=0, atol=1e-12, equal_nan=True)
    db.close()


def test_a_missing_chunk_reads_as_invalid_not_as_an_error(tmp_path, served):
    store = write_arco(tmp_path / "g.zarr", "geoChunked")
    # Remove one chunk of uo (a 404 over HTTP): its cells are invalid, the rest is served.
    victim = os.path.join(store, "uo", ".".join(["0"] * 4))  # chunk (0, 0, 0, 0) of uo
    assert os.path.exists(victim)
    os.remove(victim)
    for location in (store, f"{served}/g.zarr"):
        arc = open_source(location)
        snap = arc.snapshot()
        assert np.isnan(snap.u[-2:, :8, :8]).all()   # the chunk's cells (levels reversed)
        assert np.isfinite(snap.u[:2, 10:, :5]).any()  # and the rest is there


def test_unusable_stores_are_named(tmp_path, served):
    import zarr
    g = zarr.open_group(str(tmp_path / "nouv.zarr"), mode="w", zarr_format=2)
    a = g.create_array("temp", shape=(2,), dtype="f4")
    a[:] = 1.0
    zarr.consolidate_metadata(str(tmp_path / "nouv.zarr"))
    with pytest.raises(DatabaseError, match=r"nouv\.zarr: no eastward velocity"):
        open_source(str(tmp_path / "nouv.zarr"))
    with pytest.raises(DatabaseError, match="cannot (open|reach) the Zarr store"):
        ArcoArchive(f"{served}/nothing-here.zarr")
    with pytest.raises(DatabaseError, match="cannot (open|reach) the Zarr store"):
        ArcoArchive("http://127.0.0.1:9/unreachable.zarr")  # the discard port: refused


def test_the_projects_own_archive_reads_the_same_over_http(tmp_path, served):
    from nc_factory import month_file

    from ocean_current_core.archive import ZarrArchive
    files = [month_file(tmp_path, f"m{k}.nc", (31.0 * k,), shape=(6, 20, 30)) for k in range(2)]
    ZarrArchive.ingest(str(tmp_path / "own.zarr"), files, tile=8)
    local = open_source(str(tmp_path / "own.zarr"))
    remote = open_source(f"{served}/own.zarr")
    assert isinstance(remote, ZarrArchive) and remote.remote
    assert remote.times() == local.times()
    rng = np.random.default_rng(1)
    lat, lon, z = rng.uniform(40, 49.5, 500), rng.uniform(10, 39, 500), rng.uniform(0, 25, 500)
    for method in ("nearest", "pchip"):
        a = tiled_field(remote, None, tile=remote.tile).velocity(lat, lon, z, method)
        b = tiled_field(local, None, tile=local.tile).velocity(lat, lon, z, method)
        np.testing.assert_array_equal(a[0], b[0])
