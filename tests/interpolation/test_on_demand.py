"""Fits on demand (issue 23): an interpolator that fits only the columns its queries touch gives
the precomputed table's answers, for every method and grid, on the grid's edges, on land, below
the seabed and across a global grid's seam; invalid points get the same reasons; the batch and
the command line take it, the node's stream keeps the table."""

from __future__ import annotations

import glob
import os
from argparse import Namespace

import numpy as np
import pytest
from nc_factory import global_file, write_grid
from test_interpolation import DEPTH, LAT, LON, make_snapshot

from ocean_current_core import CurrentDatabase, MemoryBudget, Snapshot, current_field
from ocean_current_core.archive import ZarrArchive
from ocean_current_core.batch import run_batch
from ocean_current_core.batch.points import Points
from ocean_current_core.errors import OutOfDomainError
from ocean_current_core.interpolation import METHODS, Interpolator
from ocean_current_core.interpolation.fits import distinct
from ocean_current_core.interpolation.columns import (ColumnCoefficients, evaluation_axis,
                                                      linear_rows_at, spans,
                                                      weighed_linear_rows_at, weighed_rows)
from ocean_current_core.sources import open_source
from ocean_current_core.tiles import TileSet, tiled_field

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
T0 = "2020-01-01T00:00:00Z"


def wavy(x, y, z):
    return 0.4 * np.sin(np.radians(40 * x)) * np.cos(np.radians(30 * y)) * np.exp(-z / 900.0) \
        + 1e-4 * z


def z_levels(held: bool = True) -> Snapshot:
    """The test grid with land, a short column, a column with a gap, and seabeds of every
    depth."""
    mask = np.zeros((DEPTH.size, LAT.size, LON.size), bool)
    mask[:, 1, 1] = True                    # land
    mask[8:, 2, 3] = True                   # seabed at 300 m
    mask[3:, 3, 4] = True                   # seabed at 7.5 m
    mask[1:, 0, 5] = True                   # one level
    mask[5, 3, 2] = True                    # a gap at 50 m
    mask[10:, 4, :3] = True                 # seabed at 3000 m
    snap = make_snapshot(wavy, mask=mask)
    return snap if held else Snapshot(T0, snap.lon, snap.lat, snap.depth, snap.u, snap.v,
                                      held_above=False)


def s_levels(curvilinear: bool) -> Snapshot:
    """Per-column level depths (terrain-following: each column stretched to its own floor),
    on a regular grid given as 2-D positions or on a sheared (curvilinear) one."""
    rng = np.random.default_rng(3)
    lon, lat = np.linspace(10, 12, 9), np.linspace(60, 61, 7)
    L, A = np.meshgrid(lon, lat)
    if curvilinear:
        L = L + 0.15 * (A - 60.0)
    depth = np.array([1.0, 5, 12, 30, 60, 100, 200, 400, 800, 1500, 3000, 4000])
    zz = depth[:, None, None] * (0.4 + rng.uniform(size=(1, 7, 9)))
    u = np.sin(zz / 300.0) * np.cos(L)[None] + 0.05 * rng.standard_normal(zz.shape)
    v = np.cos(zz / 500.0) * np.sin(A)[None]
    u[6:, 2, 3] = v[6:, 2, 3] = np.nan   # a short column
    u[:, 4, 4] = v[:, 4, 4] = np.nan     # land
    return Snapshot(T0, L, A, zz, u, v)


def global_grid() -> Snapshot:
    """A global grid (periodic in longitude) with land across its seam."""
    lon = np.arange(0.0, 360.0, 30.0)
    lat = np.array([-20.0, 0.0, 15.0, 30.0])
    depth = np.array([0.0, 20.0, 100.0, 500.0, 1500.0])
    z, y, x = np.meshgrid(depth, lat, lon, indexing="ij")
    u = np.cos(np.radians(x)) * (1 + 0.01 * y) * np.exp(-z / 700.0)
    v = np.sin(np.radians(2 * x)) + 1e-3 * z
    u[:, 1, -1] = v[:, 1, -1] = np.nan   # land at the last longitude, by the seam
    u[3:, 2, 0] = v[3:, 2, 0] = np.nan   # a seabed at the first longitude
    return Snapshot(T0, lon, lat, depth, u, v)


GRIDS = {"z-levels": lambda: z_levels(), "z-levels not held above": lambda: z_levels(False),
         "s-levels": lambda: s_levels(False), "curvilinear s-levels": lambda: s_levels(True),
         "global": global_grid}


def points(snap: Snapshot, n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random points over the grid and a little beyond it, from above the surface to below the
    deepest level, and points exactly on nodes, cell edges, levels and the bounds."""
    rng = np.random.default_rng(seed)
    lon = snap.lon if snap.lon.ndim == 1 else snap.lon[0]
    lat = snap.lat if snap.lat.ndim == 1 else snap.lat[:, 0]
    z = snap.depth if snap.depth.ndim == 1 else snap.depth[:, 0, 0]
    zmax = float(np.nanmax(snap.depth))
    pad = 0.02 * (lon[-1] - lon[0])
    la = rng.uniform(lat[0] - pad, lat[-1] + pad, n)
    lo = rng.uniform(lon[0] - pad, lon[-1] + 3 * pad, n)
    h = rng.uniform(-0.5, 1.05 * zmax, n)
    m = n // 4  # on the grid's lines and levels
    la[:m] = rng.choice(lat, m)
    lo[m:2 * m] = rng.choice(lon, m)
    h[2 * m:3 * m] = rng.choice(np.r_[z, 0.0, zmax, zmax + 1e-7, -1e-7], m)
    return la, lo, h


def scalar(interp: Interpolator, lat: float, lon: float, depth: float) -> tuple | str:
    try:
        return interp.velocity_scalar(lat, lon, depth)
    except OutOfDomainError as exc:
        return str(exc)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("grid", list(GRIDS))
def test_on_demand_gives_the_tables_answers(grid, method):
    snap = GRIDS[grid]()
    table = Interpolator(snap, method)
    lazy = Interpolator(snap, method, on_demand=True)
    q = points(snap, 6000, seed=len(grid))
    # in blocks, so that later queries reuse columns fitted by earlier ones
    want = table.velocity(*q)
    got = [np.concatenate(x) for x in zip(*(lazy.velocity(*(c[s:s + 1500] for c in q))
                                            for s in range(0, q[0].size, 1500)))]
    for w, g in zip(want, got):
        assert np.array_equal(np.isnan(w), np.isnan(g))
        assert np.nanmax(np.abs(w - g)) < 1e-12
    assert 0.1 < np.isnan(want[0]).mean() < 0.7  # invalid points of every kind are among them
    bad = np.isnan(want[0])
    for a, b in zip(table.invalid_reasons(*(c[bad] for c in q)),
                    lazy.invalid_reasons(*(c[bad] for c in q))):
        assert np.array_equal(a, b) if isinstance(a, np.ndarray) else a == b
    # one point at a time, on a fresh interpolator: the same value or the same error
    one = Interpolator(snap, method, on_demand=True)
    for p in range(0, q[0].size, 15):
        a = scalar(table, q[0][p], q[1][p], q[2][p])
        b = scalar(one, q[0][p], q[1][p], q[2][p])
        if isinstance(a, str):
            assert a == b
        else:
            assert not isinstance(b, str) and abs(a[0] - b[0]) < 1e-12 and \
                abs(a[1] - b[1]) < 1e-12, (p, a, b)


@pytest.mark.parametrize("method", ["trilinear", "nearest"])
def test_rows_computed_where_read_are_the_tables_rows(method):
    """trilinear and nearest compute each row read from its column's levels: every row of
    every column, land, gaps, short columns and the segment held above included, is the
    table's to the bit."""
    snap = z_levels()
    nz, ny, nx = snap.u.shape
    rows = ColumnCoefficients(snap, method).rows
    axis = evaluation_axis(snap.depth, method)
    nseg = axis.size - 1
    k, col = np.divmod(np.arange(nseg * ny * nx), ny * nx)
    got = linear_rows_at(snap.depth, axis, snap.u.reshape(nz, -1), snap.v.reshape(nz, -1), k,
                         col, method)
    np.testing.assert_array_equal(got, rows)


@pytest.mark.parametrize("stored", [np.float32, np.float64])
def test_trilinear_rows_made_in_their_weighed_form_are_the_tables_to_the_bit(stored):
    """trilinear's rows on demand are made straight in the form its evaluation reads, the line
    between two valid levels taken from those four values alone and every other row (held
    above, seabed, gap, land, u and v invalid apart, a line that overflows) by the table's
    rule: every row of every column is ``weighed_rows`` of the table's, sign of zero and all;
    the others' spans are asked for their columns alone."""
    snap = z_levels()
    nz, ny, nx = snap.u.shape
    u, v = snap.u.reshape(nz, -1).astype(stored), snap.v.reshape(nz, -1).astype(stored)
    u[4, 7], v[6, 9] = np.nan, np.inf          # u alone, v alone invalid
    u[2, 10], v[0, 11] = -0.0, -0.0
    if stored == np.float64:
        u[3:5, 12] = [-1e308, 1e308]              # a line whose slope overflows
        depth = snap.depth.copy()
        depth[4] = np.nextafter(depth[3], np.inf)
    else:
        depth = snap.depth
    axis = evaluation_axis(depth, "trilinear")
    k, col = np.divmod(np.arange((axis.size - 1) * ny * nx), ny * nx)
    span = spans(np.isfinite(u) & np.isfinite(v))
    asked = []

    def span_of(cols):
        asked.append(cols)
        return span
    got = weighed_linear_rows_at(depth, axis, u, v, k, col, span_of)
    want = weighed_rows(linear_rows_at(depth, axis, u, v, k, col, "trilinear", span), 2)
    np.testing.assert_array_equal(got.view(np.uint64), want.view(np.uint64))
    slow = np.concatenate(asked)
    assert 0 < slow.size < col.size / 3  # only the rows the line does not make


def every_count_of_valid_levels(rng, held, signed_zero=False):
    """A snapshot whose columns have 0 to 7 valid levels (2: linear, 3: scipy's parabola),
    some with gaps, some with the top level missing (``signed_zero``: one value -0.0)."""
    nz, ny, nx = 7, 9, 11
    depth = np.array([0.5, 3.0, 10.0, 30.0, 80.0, 200.0, 600.0])
    u, v = rng.normal(size=(nz, ny, nx)), rng.normal(size=(nz, ny, nx))
    for c in range(ny * nx):
        j, i = divmod(c, nx)
        n = c % 8
        u[n:, j, i] = np.nan
        if c % 10 == 3 and n > 3:
            u[1, j, i] = np.nan
        if c % 10 == 5 and n > 2:
            u[0, j, i] = np.nan
        if c % 10 == 7 and n > 4:
            u[2:4, j, i] = np.nan
    v[np.isnan(u)] = np.nan
    if signed_zero:
        u[2, 4, 5] = -0.0
    return Snapshot(time=T0, lon=np.arange(nx) * 0.1, lat=np.arange(ny) * 0.1, depth=depth,
                    u=u, v=v, source="SYNTHETIC", snapshot_id=0, held_above=held)


@pytest.mark.parametrize("held", [True, False])
@pytest.mark.parametrize("method", ["spline", "pchip"])
def test_hermite_fits_give_the_tables_answers_for_every_count_of_valid_levels(method, held):
    # spline and pchip on demand find each column's derivatives (interpolation.hermite) where
    # the table has scipy fit it
    rng = np.random.default_rng(3)
    snap = every_count_of_valid_levels(rng, held)
    table, lazy = Interpolator(snap, method), Interpolator(snap, method, on_demand=True)
    la, lo, z = rng.uniform(0, 0.8, 20000), rng.uniform(0, 1.0, 20000), rng.uniform(0, 650, 20000)
    (ua, va), (ub, vb) = table.velocity(la, lo, z), lazy.velocity(la, lo, z)
    assert np.array_equal(np.isnan(ua), np.isnan(ub)) and np.isfinite(ua).sum() > 10000
    np.testing.assert_allclose(ub, ua, rtol=0, atol=1e-12)
    np.testing.assert_allclose(vb, va, rtol=0, atol=1e-12)


def test_fits_are_kept_counted_in_the_budget_and_reused():
    snap = z_levels()
    budget = MemoryBudget(2 ** 26)
    lazy = Interpolator(snap, "spline", on_demand=True)
    lazy.count_in(budget, "k", snap.nbytes)
    assert lazy.fits is not None and lazy.fits.count == 0
    assert budget.bytes == lazy.nbytes + snap.nbytes
    lazy.velocity(np.array([20.2]), np.array([120.2]), np.array([30.0]))
    assert lazy.fits.count == 3  # the corners of one cell, but (1, 1): land reads nothing
    first = budget.bytes
    assert first == lazy.nbytes + snap.nbytes and first > snap.nbytes
    spent = lazy.fits.fit_s
    lazy.velocity(np.array([20.3]), np.array([120.4]), np.array([300.0]))
    assert lazy.fits.count == 3 and lazy.fits.fit_s == spent  # the same cell: nothing fitted
    lazy.velocity(*points(snap, 2000, seed=1))
    # every column that has two valid levels or more (a corner can read it inside them):
    # not the land column nor the column of one level
    two = (np.isfinite(snap.u).sum(axis=0) >= 2).sum()
    assert lazy.fits.count == two == snap.u.shape[1] * snap.u.shape[2] - 2
    assert budget.bytes == lazy.nbytes + snap.nbytes > first


@pytest.mark.parametrize("method", ["spline", "pchip"])
def test_a_column_no_corner_reads_inside_its_valid_levels_is_not_fitted(method):
    """spline and pchip on demand find derivatives only for the columns some corner reads
    between their shallowest and deepest valid levels: corners below the seabed or held above
    read none (and the answers stay the table's)."""
    snap = z_levels()
    nz = snap.depth.size
    u, v = snap.u.copy(), snap.v.copy()
    u[6:], v[6:] = np.nan, np.nan  # every column's seabed at the sixth level
    snap = Snapshot(T0, snap.lon, snap.lat, snap.depth, u, v)
    table, lazy = Interpolator(snap, method), Interpolator(snap, method, on_demand=True)
    lat, lon = np.array([20.2, 21.7]), np.array([120.2, 121.4])
    # the shallow points' corners, cells (0, 0) and (2, 2): those valid at both levels
    # around 11 m (level 3 and 4) are read inside
    corners = [(0, 0), (0, 1), (1, 0), (1, 1), (2, 2), (2, 3), (3, 2), (3, 3)]
    inside = sum(bool(np.isfinite(u[3:5, j, i]).all()) for j, i in corners)
    assert 0 < inside < len(corners)  # land among them
    for depth, fitted in ((snap.depth[7] + 1.0, 0), (snap.depth[0] / 2, 0),
                          (snap.depth[3] + 1.0, inside)):
        h = np.full(2, depth)
        (ua, va), (ub, vb) = table.velocity(lat, lon, h), lazy.velocity(lat, lon, h)
        np.testing.assert_allclose(ub, ua, rtol=0, atol=1e-12)
        np.testing.assert_allclose(vb, va, rtol=0, atol=1e-12)
        assert lazy.fits is not None and lazy.fits.count == fitted, (depth, lazy.fits.count)
    assert nz > 8


def test_resize_counts_an_entry_anew_and_evicts_others():
    budget = MemoryBudget(100)
    budget.put("a", 1, 40)
    budget.put("b", 2, 40)
    budget.resize("a", 70)  # "a" grew in use: it is kept, the least recently used goes
    assert budget.keys() == ["a"] and budget.bytes == 70 and budget.evictions == 1
    budget.resize("gone", 10)  # not held: nothing
    assert budget.bytes == 70


@pytest.fixture(scope="module")
def archive(tmp_path_factory, default_db_path):
    d = tmp_path_factory.mktemp("on-demand-arc")
    files = sorted(glob.glob(os.path.join(ROOT, "data", "cora_synthetic_*.nc")))
    ZarrArchive.ingest(str(d / "a.zarr"), files, tile=16)
    return str(d / "a.zarr")


def scattered(n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-10.0, 52.0, n), rng.uniform(99.0, 150.0, n), rng.uniform(0, 4000, n)


@pytest.mark.parametrize("method", METHODS)
def test_tiles_on_demand_answer_as_the_whole_grids_table_across_tile_edges(
        archive, default_db_path, method):
    lat, lon, depth = scattered(4000, seed=11)
    # a quarter of the points on tile edges (every 16th grid line) and their neighbours
    with open_source(archive) as arc, open_source(default_db_path) as db:
        axes = arc.grid(arc.times()[0])
        lon[:1000] = np.random.default_rng(1).choice(axes.lon[::16], 1000)
        lat[1000:2000] = np.random.default_rng(2).choice(axes.lat[15::16], 1000)
        whole = current_field(db).velocity(lat, lon, depth, method)
        tiles = tiled_field(arc, tile=arc.tile, on_demand=True)
        got = tiles.velocity(lat, lon, depth, method)
        keys = tiles.tiles.budget.keys()
    assert np.array_equal(np.isnan(whole[0]), np.isnan(got[0]))
    assert 0.2 < np.isnan(got[0]).mean() < 0.9
    assert np.nanmax(np.abs(whole[0] - got[0])) < 1e-12
    assert np.nanmax(np.abs(whole[1] - got[1])) < 1e-12
    assert any(k[-1] == "on demand" for k in keys if k[0] == "tile")


@pytest.mark.parametrize("method", ["trilinear", "nearest"])
def test_tiles_read_as_stored_for_rows_on_demand_give_the_tables_answers_to_the_bit(
        archive, method):
    """On demand, trilinear's and nearest's tiles are read as the archive stores them
    (float32: half the memory to build and scan) and their rows convert the values they take:
    the answers are the float64 table's to the bit. newton's tiles stay float64."""
    from ocean_current_core.tiles import TileSet
    lat, lon, depth = scattered(6000, seed=12)
    with open_source(archive) as arc:
        lazy = tiled_field(arc, tile=arc.tile, on_demand=True)
        table = tiled_field(arc, tile=arc.tile, on_demand=False)
        got, want = lazy.velocity(lat, lon, depth, method), table.velocity(lat, lon, depth, method)
        t = arc.times()[0]
        tiles = TileSet(arc, t, arc.tile, MemoryBudget(2 ** 27), on_demand=True)
        tok = arc.change_token(t)
        dtypes = {m: tiles.interpolator(t, tok, m, 1, 1).snapshot.u.dtype
                  for m in (method, "newton")}
    assert dtypes == {method: np.float32, "newton": np.float64}
    assert 0.2 < np.isnan(got[0]).mean() < 0.9
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


@pytest.mark.parametrize("method", ["spline", "pchip"])
def test_hermite_fits_of_tiles_read_as_stored_are_those_of_float64_tiles_to_the_bit(
        archive, method):
    """spline's and pchip's tiles on demand are read as stored too (float32, unmasked): their
    derivatives and rows convert the values they take, so the answers are those of the same
    fits on the float64, masked tile, to the bit (and the table's to 1e-12, above)."""
    lat, lon, depth = scattered(20000, seed=13)
    answered = 0
    with open_source(archive) as arc:
        t = arc.times()[0]
        axes = arc.grid(t)
        for tj, ti in ((0, 0), (1, 2), (2, 1), (1, 1), (2, 2)):
            region = TileSet(arc, t, arc.tile).region(tj, ti)
            compact, full = arc.read_region_compact(t, region), arc.read_region(t, region)
            assert compact.u.dtype == np.float32 and full.u.dtype == np.float64
            inside = (lat >= axes.lat[region.j0]) & (lat <= axes.lat[region.j1 - 1]) & \
                (lon >= axes.lon[region.i0]) & (lon <= axes.lon[region.i1 - 1])
            q = lat[inside], lon[inside], depth[inside]
            got = Interpolator(compact, method, on_demand=True).velocity(*q)
            want = Interpolator(full, method, on_demand=True).velocity(*q)
            answered += int(np.isfinite(want[0]).sum())
            np.testing.assert_array_equal(got[0], want[0])
            np.testing.assert_array_equal(got[1], want[1])
    assert answered > 200


def test_a_tile_whose_data_is_not_held_above_the_first_level_is_read_as_float64(tmp_path):
    """Data not held above its first level is read as per-column levels, whose fits on demand
    take whole columns by the table's code (not converting as they read): such a tile is read
    float64 and masked, for every method, and answers as the table."""
    import zarr
    files = sorted(glob.glob(os.path.join(ROOT, "data", "cora_synthetic_*.nc")))[:1]
    ZarrArchive.ingest(str(tmp_path / "a.zarr"), files, tile=16)
    zarr.open_group(str(tmp_path / "a.zarr"), mode="r+").attrs["held_above"] = False
    lat, lon, depth = scattered(3000, seed=14)
    with open_source(str(tmp_path / "a.zarr")) as arc:
        t = arc.times()[0]
        assert arc.read_region_compact(t, TileSet(arc, t, arc.tile).region(1, 1)).u.dtype \
            == np.float64
        for method in ("trilinear", "spline"):
            got = tiled_field(arc, tile=arc.tile, on_demand=True).velocity(lat, lon, depth,
                                                                            method)
            want = tiled_field(arc, tile=arc.tile, on_demand=False).velocity(lat, lon, depth,
                                                                              method)
            assert np.array_equal(np.isnan(got[0]), np.isnan(want[0]))
            assert np.nanmax(np.abs(got[0] - want[0])) < 1e-12


@pytest.mark.parametrize("method", ["trilinear", "nearest", "spline", "pchip"])
def test_tiles_read_as_stored_where_u_and_v_disagree_on_validity_still_answer_as_the_table(
        tmp_path, method):
    """A compact tile is not masked: where one of u, v is invalid the other is left as it is
    stored. Cells of u alone (NaN) and of v alone (inf) invalid, and a seabed: the rows read
    only levels where both are valid, so the answers and the invalid points are the table's,
    to the bit."""
    import zarr

    rng = np.random.default_rng(21)
    shape = (1, 6, 18, 20)
    u, v = rng.normal(0, 0.3, shape), rng.normal(0, 0.3, shape)
    bottom = rng.integers(0, 7, shape[2:])
    seabed = np.arange(6)[:, None, None] >= bottom[None]
    u[:, seabed] = v[:, seabed] = np.nan
    nc = write_grid(tmp_path / "g.nc", lon=np.arange(20.0), lat=40.0 + np.arange(18.0),
                    depth=np.array([0.0, 5.0, 10.0, 20.0, 50.0, 100.0]), u=u, v=v)
    ZarrArchive.ingest(str(tmp_path / "g.zarr"), [str(nc)], tile=4)
    # The ingest stores both invalid or neither; a store written by other means may not (as
    # scripts/make_big_archive.py's): u alone and v alone made invalid in place.
    stored = zarr.open_group(str(tmp_path / "g.zarr"), mode="r+")
    su, sv = stored["u"][0], stored["v"][0]
    su[rng.random(su.shape) < 0.08] = np.nan
    sv[rng.random(sv.shape) < 0.08] = np.inf
    stored["u"][0], stored["v"][0] = su, sv
    assert (np.isfinite(su) != np.isfinite(sv)).sum() > 50
    n = 5000
    lat, lon, depth = rng.uniform(40, 57, n), rng.uniform(0, 19, n), rng.uniform(0, 100, n)
    with open_source(str(tmp_path / "g.zarr")) as arc:
        got = tiled_field(arc, tile=arc.tile, on_demand=True).velocity(lat, lon, depth, method)
        want = tiled_field(arc, tile=arc.tile, on_demand=False).velocity(lat, lon, depth,
                                                                          method)
    assert 0.1 < np.isnan(got[0]).mean() < 0.9
    assert np.array_equal(np.isnan(got[0]), np.isnan(want[0]))
    exact = method in ("trilinear", "nearest")  # spline's and pchip's fits: to rounding
    tol = 0.0 if exact else 1e-12
    np.testing.assert_allclose(got[0], want[0], rtol=0, atol=tol)
    np.testing.assert_allclose(got[1], want[1], rtol=0, atol=tol)


def test_an_on_demand_tile_set_says_its_tiles_are_loaded(archive):
    # The prefetcher asks is_loaded before it reads: a tile set on demand that answered
    # "not loaded" for its own tiles had the node's parked poses wait for them for ever.
    from ocean_current_core.prefetch import Prefetcher
    from ocean_current_core.tiles import TileSet
    with open_source(archive) as arc:
        t = arc.times()[0]
        tok = arc.change_token(t)
        for lazy in (True, False):
            tiles = TileSet(arc, t, arc.tile, MemoryBudget(2 ** 27), on_demand=lazy)
            assert not tiles.is_loaded(t, tok, "spline", 1, 1)
            tiles.interpolator(t, tok, "spline", 1, 1)
            assert tiles.is_loaded(t, tok, "spline", 1, 1)
            assert not tiles.is_loaded(t, tok, "spline", 1, 1, on_demand=not lazy)
            pre = Prefetcher(tiles)
            try:
                assert pre.ready((t, tok, "spline", 1, 1), wait_s=0.0)  # no wait: loaded
            finally:
                pre.close()


def test_a_global_archive_on_demand_answers_across_its_seam(tmp_path):
    nc = global_file(tmp_path)
    ZarrArchive.ingest(str(tmp_path / "g.zarr"), [str(nc)], tile=3)
    rng = np.random.default_rng(2)
    q = rng.uniform(-10, 20, 3000), rng.uniform(-180, 540, 3000), rng.uniform(0, 200, 3000)
    with CurrentDatabase(tmp_path / "g.db", create=True) as db:
        db.ingest([str(nc)])
        want = {m: current_field(db).velocity(*q, m) for m in METHODS}
    with open_source(str(tmp_path / "g.zarr")) as src:
        field = tiled_field(src, tile=src.tile, on_demand=True)
        for m in METHODS:
            got = field.velocity(*q, m)
            assert np.isfinite(got[0]).all(), m
            assert np.abs(got[0] - want[m][0]).max() < 1e-12, m
            assert np.abs(got[1] - want[m][1]).max() < 1e-12, m


def test_the_batch_fits_on_demand_for_few_points_a_tile_and_takes_the_table_for_many(
        default_db_path):
    """A tile (here the SQLite store's one snapshot) whose points' corners, in all its tasks
    together, need fewer rows than the table has (4 a point; the table a row for every segment
    of every column) fits on demand; one with more takes the precomputed table, even in tasks
    each below that size (its tasks share one interpolator: the snapshot is read once); both
    give the library's answers."""
    from ocean_current_core.batch import tasks
    tasks.close_all()
    with open_source(default_db_path) as src:
        nz, ny, nx = src.grid(src.times()[0]).shape
        rows = ny * nx * (nz + 1)  # segments: the levels' and the one above the first
        budget = tasks._budget()
        # just short of the table's size in three tasks; twice it in tasks each short of it
        for n, task_points, lazy in ((rows // 4 - 1, rows // 12, True),
                                     (rows // 2, rows // 4 - 1, False)):
            lat, lon, depth = scattered(n, seed=4)  # some beyond the grid: no task
            pts = Points(None, lat, lon, depth, None, False)
            want = current_field(src).velocity(lat, lon, depth, "pchip")
            budget.discard(lambda k: True)
            res = run_batch(src, pts, "pchip", task_points=task_points)
            assert res.stats["tasks"] >= 2
            keys = [k for k in budget.keys() if isinstance(k, tuple) and k[0] == "table"]
            assert len(keys) == 1 and (keys[0][-1] == "on demand") == lazy, keys
            assert np.array_equal(np.isnan(res.u), np.isnan(want[0]))
            assert np.nanmax(np.abs(res.u - want[0])) < 1e-12
            assert np.nanmax(np.abs(res.v - want[1])) < 1e-12
            assert (res.stats["precompute_s"] > 0) and (res.stats["evaluate_s"] > 0)
    tasks.close_all()


def test_the_command_lines_one_point_query_fits_on_demand_and_a_stream_does_not(
        default_db_path):
    from ocean_current_core.apps.cli import _field
    from ocean_current_core.entry import open_field
    many = Namespace(db=default_db_path, time=None, time_interpolation="none",
                     method="spline", points="p.csv")
    holder, field = _field(many)  # a file of points: a stream, the table
    assert not field.inner.tables.on_demand
    holder.close()
    a = Namespace(db=default_db_path, time=None, time_interpolation="none", method="spline",
                  points=None)
    holder, field = _field(a)
    try:
        tables = field.inner.tables
        assert tables.on_demand
        u, v = field.velocity(30.0, 125.0, 10.0, "spline")
        interp = field.inner.interpolators("spline")[0][1]
        assert interp.fits is not None and 4 <= interp.fits.count <= 8
    finally:
        holder.close()
    with open_field(default_db_path, method="spline") as whole:
        assert (u, v) == pytest.approx(whole.velocity(30.0, 125.0, 10.0), abs=1e-12)
        assert whole.inner.interpolators("spline")[0][1].fits is None


def test_an_evicted_interpolator_is_freed_at_once():
    """Nothing of the budget's bookkeeping refers back to an interpolator: once evicted it
    is freed without waiting for the garbage collector (a batch goes through thousands of
    tiles: kept in reference cycles, their data held 4 GB in one run)."""
    import gc
    import weakref
    snap = z_levels()
    budget = MemoryBudget(2 ** 26)
    lazy = Interpolator(snap, "spline", on_demand=True)
    lazy.count_in(budget, "k", 0)
    lazy.velocity(np.array([20.2]), np.array([120.2]), np.array([30.0]))
    held = weakref.ref(lazy)
    gc.disable()
    try:
        del lazy
        budget.discard(lambda k: True)
        assert held() is None
    finally:
        gc.enable()


@pytest.mark.parametrize("nz", [1, 2, 50, 254, 255, 300])
def test_spans_are_the_first_and_last_valid_levels_and_their_count(nz):
    """spans (by reductions in small integers) against the definition, for every level count
    its integer widths change at: random gaps, columns all valid, none valid, one level."""
    rng = np.random.default_rng(nz)
    valid = rng.random((nz, 400)) > rng.random(400)  # each column its own fraction valid
    valid[:, :20] = False
    valid[:, 20:40] = True
    valid[:, 40:60] = False
    valid[rng.integers(0, nz, 20), np.arange(40, 60)] = True  # a single valid level
    want = np.array([[int(np.nonzero(c)[0][0]), int(np.nonzero(c)[0][-1]), int(c.sum())]
                     if c.any() else [-1, -1, 0] for c in valid.T])
    assert np.array_equal(spans(valid), want)
    assert np.array_equal(spans(valid[:, ::3]), want[::3])  # a strided view


def test_distinct_columns_are_numpys_unique():
    rng = np.random.default_rng(5)
    for n, ncol in ((0, 10), (10, 4096), (7000, 4225), (5000, 10**7)):
        cols = rng.integers(0, ncol, n)
        got = distinct(cols, ncol)
        assert got.dtype == np.unique(cols).dtype and np.array_equal(got, np.unique(cols))


def test_the_splines_derivatives_as_one_matrix_product_are_its_solve_to_rounding():
    """spline on demand finds a pattern's derivatives as ``K @ y`` (hermite.spline_operator,
    the not-a-knot construction applied to the identity once per set of knots): the solve's
    answers to rounding, for 3 knots (scipy's parabola) to a GLORYS-like 50."""
    from ocean_current_core.interpolation.hermite import _spline_slopes, spline_operator
    rng = np.random.default_rng(8)
    glorys = np.array([0.494, 1.54, 2.65, 3.82, 5.08, 6.44, 7.93, 9.57, 11.4, 13.5, 15.8, 18.5,
                       21.6, 25.2, 29.4, 34.4, 40.3, 47.4, 55.8, 65.8, 77.9, 92.3, 109.7, 130.7,
                       155.9, 186.1, 222.5, 266.0, 318.1, 380.2, 453.9, 541.1, 643.6, 763.3,
                       902.3, 1062.4, 1245.3, 1452.3, 1684.3, 1941.9, 2225.1, 2533.3, 2865.7,
                       3220.8, 3597.0, 3992.5, 4405.2, 4833.3, 5274.8, 5727.9])
    for z in (glorys[:3], glorys[:4], glorys[3:17], glorys):
        y = rng.normal(scale=0.3, size=(z.size, 500))
        want = _spline_slopes(z, y)
        got = spline_operator(z) @ y
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max() + 1e-15)
        assert spline_operator(z.copy()) is spline_operator(z)  # found once per set of knots


@pytest.mark.parametrize("method", ["spline", "pchip"])
def test_hermite_values_made_without_rows_are_the_rows_evaluation_to_the_bit(method):
    """spline and pchip on demand evaluate their corners straight from the coefficients
    (fits.hermite_values), without rows, pairs or copies: the answers of evaluating the rows
    the fits give (take, the path before), to the bit, for columns of every count of valid
    levels, with gaps and the top level missing."""
    rng = np.random.default_rng(4)
    snap = every_count_of_valid_levels(rng, True, signed_zero=True)
    la, lo, z = rng.uniform(0, 0.8, 20000), rng.uniform(0, 1.0, 20000), rng.uniform(0, 650, 20000)
    fused = Interpolator(snap, method, on_demand=True)
    assert fused.fits.hermite_made_here
    rows = Interpolator(snap, method, on_demand=True)
    rows.fits.hermite_made_here = False  # the rows' path: take, pairs, Horner over the rows
    (ua, va), (ub, vb) = fused.velocity(la, lo, z), rows.velocity(la, lo, z)
    assert np.isfinite(ua).sum() > 10000
    for a, b in ((ua, ub), (va, vb)):
        np.testing.assert_array_equal(a.view(np.uint64), b.view(np.uint64))


def test_the_splines_products_run_blas_on_one_thread_and_give_the_rest_back():
    """spline's derivative products run with BLAS on the calling thread alone (BLAS's own
    threads would take the cores a batch's decoder needs, and the products' last bits depend
    on their number): the same derivatives to the bit whatever the caller's BLAS threads,
    and the caller's setting as it was after."""
    from threadpoolctl import ThreadpoolController

    from ocean_current_core.interpolation import hermite
    seen = []
    real = hermite.one_blas_thread

    def watched():
        limit = real()
        seen.append(limit)
        return limit

    rng = np.random.default_rng(9)
    z = np.cumsum(rng.uniform(0.5, 40.0, 40))
    y = rng.normal(size=(40, 3000))
    answers = []
    for threads in (1, 2):
        with ThreadpoolController().limit(limits=threads, user_api="blas"):
            with pytest.MonkeyPatch.context() as mp:
                mp.setattr(hermite, "one_blas_thread", watched)
                answers.append(hermite.slopes("spline", z, y))
            assert {i["num_threads"] for i in ThreadpoolController().info()
                    if i["user_api"] == "blas"} == {threads}
    assert len(seen) == 2
    np.testing.assert_array_equal(answers[0].view(np.uint64), answers[1].view(np.uint64))
