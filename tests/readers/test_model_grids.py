"""Model grids as they come: ROMS/CROCO C-grids on s-levels, curvilinear horizontal search,
per-column depth axes for every method. Expected values are computed here from the raw files
with netCDF4 and from ROMS's formulas, never from the implementation."""

from __future__ import annotations

import hashlib
import math
import os
import subprocess
import sys

import netCDF4
import numpy as np
import pytest

from ocean_current_core.readers import ReaderOptions
from ocean_current_core import CurrentDatabase
from ocean_current_core.curvilinear import CurvilinearGrid
from ocean_current_core.errors import InputFileError, OutOfDomainError
from ocean_current_core.interpolation import METHODS, Interpolator
from ocean_current_core.readers import open_current_file
from ocean_current_core.snapshot import Snapshot

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CLI = [sys.executable, "-m", "ocean_current_core.apps.cli"]
T0 = "2020-01-01T00:00:00Z"


def raw(var, index=Ellipsis):
    """Values unpacked in float64 (packed value * scale_factor + add_offset), with no masking
    (the masks say what is valid; netCDF4's own unpacking of float32 attributes is float32)."""
    var.set_auto_maskandscale(False)
    a = np.asarray(var[index], dtype=np.float64)
    return a * float(getattr(var, "scale_factor", 1.0)) + float(getattr(var, "add_offset", 0.0))


def expected_rho(u, v, mask_u, mask_v, angle, j, i):
    """(east, north) at rho (j, i) from the C-grid, written out point by point: u-point i lies
    between rho i and i + 1, so rho i's u neighbours are u[i - 1] and u[i] (those present and
    unmasked), likewise v along eta; then rotated by angle."""
    def side(a, m, pts):
        vals = [a[p] for p in pts if 0 <= p[0] < a.shape[0] and 0 <= p[1] < a.shape[1]
                and m[p] > 0.5]
        return sum(vals) / len(vals) if vals else math.nan
    ur = side(u, mask_u, [(j, i - 1), (j, i)])
    vr = side(v, mask_v, [(j - 1, i), (j, i)])
    a = angle[j, i]
    return ur * math.cos(a) - vr * math.sin(a), ur * math.sin(a) + vr * math.cos(a)


def vt2_depths(ds, grd, step):
    """Depths below the surface of every rho level (bottom level first), Vtransform 2:
    z = zeta + (zeta + h) (hc s + h C) / (hc + h); depth = zeta - z."""
    h = raw((grd or ds)["h"])
    zeta = raw(ds["zeta"], step)
    s = raw(ds["s_rho"])
    cs = raw(ds["Cs_r"]) if "Cs_r" in ds.variables else raw(ds["Cs_rho"])
    hc = float(raw(ds["hc"])) if "hc" in ds.variables else float(ds.getncattr("hc"))
    z = zeta + (zeta + h) * (hc * s[:, None, None] + h * cs[:, None, None]) / (hc + h)
    return zeta - z


@pytest.mark.slow
@pytest.mark.parametrize("case", ["nordic", "croco"])
def test_at_rho_points_and_levels_every_method_gives_the_rotated_c_grid_average(real, case):
    if case == "nordic":
        path, grid, origin, step = real("Nordic_subset_day1.nc"), None, None, 0
    else:  # CROCO's first record is all zeros: its second
        path, grid, origin, step = real("croco_his.nc"), real("croco_grd.nc"), \
            "2000-01-01", 1
    f = open_current_file(path, options=ReaderOptions(grid=grid, time_origin=origin))
    east, north = f.read_step(step)
    snap = Snapshot(f.times[step], f.lon, f.lat, f.step_depth(step), east, north,
                    held_above=f.held_above)
    f.close()
    ds = netCDF4.Dataset(path)
    grd = netCDF4.Dataset(grid) if grid else None
    g = grd or ds
    u, v = raw(ds["u"], step), raw(ds["v"], step)
    mask_u, mask_v, mask_rho = raw(g["mask_u"]), raw(g["mask_v"]), raw(g["mask_rho"])
    angle, lon, lat = raw(g["angle"]), raw(g["lon_rho"]), raw(g["lat_rho"])
    depths = vt2_depths(ds, grd, step)
    nz, ny, nx = depths.shape
    interps = {m: Interpolator(snap, m) for m in METHODS}
    checked = 0
    for j in range(0, ny, 3):
        for i in range(0, nx, 3):
            for k in range(nz):
                e, n = expected_rho(u[k], v[k], mask_u, mask_v, angle, j, i)
                if mask_rho[j, i] < 0.5 or math.isnan(e):
                    continue
                for m, it in interps.items():
                    got = it.velocity(lat[j, i], lon[j, i], depths[k, j, i])
                    one = it.velocity_scalar(lat[j, i], lon[j, i], depths[k, j, i])
                    assert abs(got[0] - e) < 1e-9 and abs(got[1] - n) < 1e-9, (m, j, i, k)
                    assert abs(one[0] - e) < 1e-9 and abs(one[1] - n) < 1e-9, (m, j, i, k)
                checked += 1
    assert checked > 100
    ds.close()
    if grd:
        grd.close()


def test_land_is_invalid_by_the_masks_not_by_fill_values(real):
    f = open_current_file(real("Nordic_subset_day1.nc"))
    east, _ = f.read_step(0)
    ds = netCDF4.Dataset(real("Nordic_subset_day1.nc"))
    land = raw(ds["mask_rho"]) < 0.5
    assert land.any() and np.all(np.isnan(east[:, land]))
    assert np.isfinite(east[:, ~land]).any()
    # the raw land value is 0.341 m/s (an unusable int16 _FillValue of 1e37)
    assert np.allclose(raw(ds["u"], 0)[:, raw(ds["mask_u"]) < 0.5], 0.3410598, atol=1e-6)
    ds.close()
    f.close()


def test_top_level_held_only_when_it_is_the_models_top(real):
    nordic = open_current_file(real("Nordic_subset_day1.nc"))
    croco = open_current_file(real("croco_his.nc"), options=ReaderOptions(
        grid=real("croco_grd.nc"), time_origin="2000-01-01"))
    assert nordic.held_above and not croco.held_above
    for f, step in ((nordic, 0), (croco, 1)):
        e, n = f.read_step(step)
        d = f.step_depth(step)
        snap = Snapshot(f.times[step], f.lon, f.lat, d, e, n, held_above=f.held_above)
        ok = np.isfinite(e[0])
        j, i = np.argwhere(ok)[len(np.argwhere(ok)) // 2]
        it = Interpolator(snap, "trilinear")
        above = 0.5 * d[0, j, i]
        if f.held_above:
            assert it.velocity_scalar(f.lat[j, i], f.lon[j, i], above) == \
                pytest.approx(it.velocity_scalar(f.lat[j, i], f.lon[j, i], d[0, j, i]),
                              abs=1e-9)
        else:
            with pytest.raises(OutOfDomainError):
                it.velocity_scalar(f.lat[j, i], f.lon[j, i], above)
            assert np.isnan(it.velocity(f.lat[j, i], f.lon[j, i], above)[0])
        f.close()


# -- synthetic ROMS files -----------------------------------------------------------------
def roms_file(path, *, angle_deg=0.0, ny=6, nx=7, nz=4, vtransform=2, u_len=None,
              v_len=None, with_angle=True, u_value=1.0, v_value=0.0, hc=20.0, time_units=
              "seconds since 2020-01-01 00:00:00", h=None, zeta=0.25, lon0=10.0, lat0=60.0):
    """A small ROMS history file: a grid whose xi axis points ``angle_deg`` from east."""
    a = math.radians(angle_deg)
    jj, ii = np.mgrid[0:ny, 0:nx].astype(float)
    x = ii * math.cos(a) - jj * math.sin(a)  # km east
    y = ii * math.sin(a) + jj * math.cos(a)  # km north
    lat = lat0 + y / 111.0
    lon = lon0 + x / (111.0 * np.cos(np.radians(lat0)))
    ds = netCDF4.Dataset(path, "w")
    nu = nx - 1 if u_len is None else u_len
    nv = ny - 1 if v_len is None else v_len
    for name, n in (("ocean_time", 1), ("s_rho", nz), ("s_w", nz + 1), ("eta_rho", ny),
                    ("xi_rho", nx), ("eta_u", ny), ("xi_u", nu), ("eta_v", nv), ("xi_v", nx)):
        ds.createDimension(name, n)
    t = ds.createVariable("ocean_time", "f8", ("ocean_time",))
    t.units = time_units
    t[:] = [0.0]
    for name, vals in (("lon_rho", lon), ("lat_rho", lat)):
        ds.createVariable(name, "f8", ("eta_rho", "xi_rho"))[:] = vals
    if with_angle:
        ds.createVariable("angle", "f8", ("eta_rho", "xi_rho"))[:] = np.full((ny, nx), a)
    hh = np.full((ny, nx), 100.0) + 10 * ii if h is None else h
    ds.createVariable("h", "f8", ("eta_rho", "xi_rho"))[:] = hh
    ds.createVariable("zeta", "f8", ("ocean_time", "eta_rho", "xi_rho"))[:] = \
        np.full((1, ny, nx), zeta)
    s = (np.arange(1, nz + 1) - nz - 0.5) / nz
    ds.createVariable("s_rho", "f8", ("s_rho",))[:] = s
    ds.createVariable("Cs_r", "f8", ("s_rho",))[:] = -(s ** 2)
    ds.createVariable("hc", "f8", ())[...] = hc
    ds.createVariable("Vtransform", "i4", ())[...] = vtransform
    for name, dims, shape in (("mask_rho", ("eta_rho", "xi_rho"), (ny, nx)),
                              ("mask_u", ("eta_u", "xi_u"), (ny, nu)),
                              ("mask_v", ("eta_v", "xi_v"), (nv, nx))):
        ds.createVariable(name, "f8", dims)[:] = np.ones(shape)
    for name, dims, shape, val in (("u", ("eta_u", "xi_u"), (ny, nu), u_value),
                                   ("v", ("eta_v", "xi_v"), (nv, nx), v_value)):
        var = ds.createVariable(name, "f4", ("ocean_time", "s_rho") + dims)
        var.units = "meter second-1"
        var[:] = np.full((1, nz) + shape, val)
    ds.close()
    return str(path)


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 90.0, 180.0])
def test_a_current_along_xi_comes_out_at_the_grids_angle(tmp_path, angle_deg):
    path = roms_file(tmp_path / "r.nc", angle_deg=angle_deg)
    f = open_current_file(path)
    e, n = f.read_step(0)
    snap = Snapshot(f.times[0], f.lon, f.lat, f.step_depth(0), e, n, held_above=f.held_above)
    a = math.radians(angle_deg)
    assert np.allclose(e, math.cos(a), atol=1e-6) and np.allclose(n, math.sin(a), atol=1e-6)
    jm, im = 2, 3
    for m in METHODS:
        got = Interpolator(snap, m).velocity_scalar(f.lat[jm, im] + 0.001, f.lon[jm, im],
                                                     30.0)
        assert math.degrees(math.atan2(got[1], got[0])) % 360 == pytest.approx(
            angle_deg % 360, abs=1e-3)
    f.close()


@pytest.mark.parametrize("vtransform", [1, 2])
def test_s_level_depths_follow_romss_formulas(tmp_path, vtransform):
    h = np.array([[50.0, 400.0, 3000.0]] * 3)
    path = roms_file(tmp_path / "r.nc", ny=3, nx=3, nz=5, vtransform=vtransform, h=h,
                     zeta=0.7, hc=20.0)
    got = open_current_file(path).step_depth(0)
    nz, hc, zeta = 5, 20.0, 0.7
    for k in range(nz):  # k = 0 is the bottom level in the file, the deepest depth
        s = (k + 1 - nz - 0.5) / nz
        c = -(s ** 2)
        for col, hh in enumerate((50.0, 400.0, 3000.0)):
            if vtransform == 1:
                z0 = hc * s + (hh - hc) * c
                z = z0 + zeta * (1 + z0 / hh)
            else:
                z = zeta + (zeta + hh) * (hc * s + hh * c) / (hc + hh)
            assert got[nz - 1 - k, 1, col] == pytest.approx(zeta - z, abs=1e-9)


def test_both_c_grid_lengths_and_the_edge_rule(tmp_path):
    full = open_current_file(roms_file(tmp_path / "a.nc", u_value=0.5))
    same = open_current_file(roms_file(tmp_path / "b.nc", u_len=7, v_len=6, u_value=0.5))
    for f in (full, same):
        e, _ = f.read_step(0)
        # every rho point has at least one u neighbour: the edge uses the one it has
        assert np.allclose(e, 0.5, atol=1e-6)
        f.close()
    # u growing along xi (u-point k holds k): rho i is the mean of u-points i-1 and i; rho 0
    # has only u-point 0; on a full grid the last rho point only u-point L-2, on a same-index
    # subset both L-2 and L-1
    for u_len in (6, 7):
        path = roms_file(tmp_path / f"g{u_len}.nc", u_len=u_len)
        with netCDF4.Dataset(path, "a") as ds:
            ds["u"][:] = np.broadcast_to(np.arange(u_len, dtype=float), ds["u"].shape)
        f = open_current_file(path)
        e = f.read_step(0)[0][0, 2]
        want = [0.0] + [i - 0.5 for i in range(1, 7)]
        if u_len == 6:
            want[6] = 5.0
        assert np.allclose(e, want, atol=1e-6), (u_len, e)
        f.close()


def test_without_angle_it_is_computed_from_the_positions(tmp_path):
    f = open_current_file(roms_file(tmp_path / "na.nc", angle_deg=30.0, with_angle=False))
    e, n = f.read_step(0)
    a = math.radians(30.0)
    assert np.allclose(e, math.cos(a), atol=2e-3) and np.allclose(n, math.sin(a), atol=2e-3)
    f.close()


def digest(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest() if os.path.exists(path) else None


def one_line(proc, pattern):
    import re
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    errs = [x for x in proc.stderr.splitlines() if "error:" in x]
    assert len(errs) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert re.search(pattern, errs[0]), errs[0]


@pytest.mark.slow
def test_bad_model_input_is_refused_in_one_line_and_the_database_is_unchanged(tmp_path, real):
    db = tmp_path / "c.db"
    good = roms_file(tmp_path / "good.nc")
    subprocess.run([*CLI, "ingest", "--db", str(db), good], check=True, capture_output=True,
                   cwd=ROOT)
    before = digest(db)
    grid_bad_h = roms_file(tmp_path / "grd.nc", h=np.full((6, 7), 900.0))
    grid_bad_shape = roms_file(tmp_path / "grd2.nc", ny=5)
    cases = [
        ([roms_file(tmp_path / "s.nc", u_len=4)], "u.* is \\(6, 4\\) horizontally.*bad|"
         "s.nc: 'u' is \\(6, 4\\) horizontally"),
        ([roms_file(tmp_path / "n.nc", nx=1, u_len=1, with_angle=False)],
         "n.nc: no angle, and one rho point along xi"),
        ([good, "--grid", grid_bad_h], "good.nc: the grid file .*grd.nc does not match: h is"),
        ([good, "--grid", grid_bad_shape], "good.nc: the grid file .*grd2.nc does not match"),
        ([roms_file(tmp_path / "t.nc", time_units="second")],
         "t.nc: time 'ocean_time' has units 'second' and no reference date.*--time-origin"),
        ([good, "--time-origin", "2001-01-01"], "good.nc: --time-origin given, but time"),
        ([real("croco_his.nc")], "croco_his.nc: time 'time' has units 'second'"),
        ([real("Nordic_subset_day1.nc"), "--grid", real("croco_grd.nc")],
         "Nordic_subset_day1.nc: the grid file .*croco_grd.nc does not match"),
        ([roms_file(tmp_path / "w.nc", angle_deg=30.0, with_angle=True).replace(
            "w.nc", "w.nc")], None),
    ]
    # an angle that disagrees with the positions
    wrong = roms_file(tmp_path / "wrong.nc", angle_deg=30.0)
    with netCDF4.Dataset(wrong, "a") as ds:
        ds["angle"][:] = np.zeros((6, 7))
    cases[-1] = ([wrong], "wrong.nc: angle 0.0000 rad at rho point .* disagrees")
    cases.append(([projected_file(tmp_path / "gm.nc", mapping={
        "grid_mapping_name": "no_such_projection"})],
        "gm.nc: grid_mapping 'crs' \\(no_such_projection\\) is not a projection pyproj knows"))
    cases.append(([projected_file(tmp_path / "far.nc", shift_lat=1.0)],
                  "far.nc: lat/lon and the projection of x/y by 'crs' disagree"))
    for args, pattern in cases:
        proc = subprocess.run([*CLI, "ingest", "--db", str(db), "--replace", *args],
                              capture_output=True, text=True, cwd=ROOT, timeout=120)
        one_line(proc, pattern)
        assert digest(db) == before, args


def test_the_store_keeps_curvilinear_s_level_snapshots_exactly(real, tmp_path):
    db = CurrentDatabase(tmp_path / "n.db", create=True)
    db.ingest([real(f"Nordic_subset_day{d}.nc") for d in (1, 2, 3)])
    croco = CurrentDatabase(tmp_path / "c.db", create=True)  # one grid per store (issue 20)
    croco.ingest([real("croco_his.nc")],
                 options=ReaderOptions(grid=real("croco_grd.nc"), time_origin="2000-01-01"))
    f = open_current_file(real("Nordic_subset_day2.nc"))
    snap = db.snapshot("2016-02-03T12:00:00Z")
    e, n = f.read_step(0)
    np.testing.assert_array_equal(snap.u, e)
    np.testing.assert_array_equal(snap.depth, f.step_depth(0))
    np.testing.assert_array_equal(snap.lon, f.lon)
    assert snap.curvilinear and snap.column_depths and snap.held_above
    assert not croco.snapshot("2000-01-04T00:00:00Z").held_above
    croco.close()
    grid = db.grid("2016-02-03T12:00:00Z")
    assert grid.lon.shape == (21, 31) and grid.depth.shape == (35, 21, 31)
    db.close()


def smooth_snapshot(lon, lat, depth, seed=3):
    rng = np.random.default_rng(seed)
    nz = depth.shape[0]
    ny, nx = (lat.shape if lat.ndim == 2 else (lat.size, lon.size))
    zz = depth if depth.ndim == 3 else depth[:, None, None] * np.ones((1, ny, nx))
    jj, ii = np.mgrid[0:ny, 0:nx]
    u = 0.3 * np.sin(0.3 * ii + 0.2 * jj)[None] * np.exp(-zz / 800.0) + 0.05 * \
        rng.standard_normal((nz, ny, nx))
    v = 0.2 * np.cos(0.25 * ii - 0.1 * jj)[None] * np.exp(-zz / 500.0)
    u[6:, 2, 3] = np.nan  # a short column
    v[6:, 2, 3] = np.nan
    u[:, 4, 4] = v[:, 4, 4] = np.nan  # land
    return u, v


def test_regular_grid_in_2d_and_per_column_depths_give_the_regular_answers(tmp_path):
    lon = np.linspace(10, 12, 9)
    lat = np.linspace(60, 61, 7)
    depth = np.array([1.0, 5, 12, 30, 60, 100, 200, 400, 800, 1500, 3000, 4000])
    u, v = smooth_snapshot(lon, lat, depth)
    L, A = np.meshgrid(lon, lat)
    regular = Snapshot(T0, lon, lat, depth, u, v)
    curvi = Snapshot(T0, L, A, depth, u, v)
    columns = Snapshot(T0, L, A, np.broadcast_to(depth[:, None, None], u.shape).copy(), u, v)
    rng = np.random.default_rng(0)
    n = 20000
    q = (rng.uniform(59.99, 61.01, n), rng.uniform(9.99, 12.01, n), rng.uniform(-0.1, 4100, n))
    for m in METHODS:
        want = Interpolator(regular, m).velocity(*q)
        for other in (curvi, columns):
            it = Interpolator(other, m)
            got = it.velocity(*q)
            assert np.array_equal(np.isnan(got[0]), np.isnan(want[0])), m
            assert np.nanmax(np.abs(got[0] - want[0])) < 1e-12, m
            assert np.nanmax(np.abs(got[1] - want[1])) < 1e-12, m
            for p in range(0, 400):
                try:
                    one = it.velocity_scalar(q[0][p], q[1][p], q[2][p])
                except OutOfDomainError:
                    assert np.isnan(want[0][p]), (m, p)
                    continue
                assert abs(one[0] - want[0][p]) < 1e-12 and abs(one[1] - want[1][p]) < 1e-12


def test_curvilinear_search_finds_the_cell_or_says_outside():
    a = math.radians(30)
    jj, ii = np.mgrid[0:20, 0:30].astype(float)
    x, y = ii * math.cos(a) - jj * math.sin(a), ii * math.sin(a) + jj * math.cos(a)
    g = CurvilinearGrid(10 + 0.05 * x, 60 + 0.025 * y)
    rng = np.random.default_rng(1)
    fi, fj = rng.uniform(0, 29, 5000), rng.uniform(0, 19, 5000)
    xs, ys = fi * math.cos(a) - fj * math.sin(a), fi * math.sin(a) + fj * math.cos(a)
    i, j, fx, fy, ok = g.locate(60 + 0.025 * ys, 10 + 0.05 * xs)
    assert ok.all()
    assert np.allclose(i + fx, fi, atol=1e-9) and np.allclose(j + fy, fj, atol=1e-9)
    for p in range(200):  # one vehicle moving: the walk from the last cell
        got = g.locate_scalar(60 + 0.025 * ys[p], 10 + 0.05 * xs[p])
        assert got[0] + got[2] == pytest.approx(fi[p], abs=1e-9)
    assert not g.locate(np.array([59.0]), np.array([10.0]))[4][0]
    with pytest.raises(OutOfDomainError, match="outside the data's curvilinear grid"):
        g.locate_scalar(59.0, 10.0)



def test_tapered_cells_are_searched_on_their_own_side_of_the_bilinear_fold():
    """A fan of cells, 0.2 wide at row 0 and 1.2 at row 1: in row 0 the bilinear map's second
    point lies in reach (fy = -0.2), and the stable-form root is not the cell's for many
    points (computed here); both the arrays' and the one-point search still find every point
    (it lies at known grid coordinates: the fan is bilinear in them)."""
    def pos(fi, fj):
        return 10 + 0.01 * (fi - 10) * (0.2 + fj), 60 + 0.01 * fj
    jj, ii = np.mgrid[0:12, 0:21].astype(float)
    g = CurvilinearGrid(*pos(ii, jj))
    rng = np.random.default_rng(3)
    fi, fj = rng.uniform(0, 20, 20000), rng.uniform(0, 11, 20000)
    lon, lat = pos(fi, fj)
    ti, tj = np.floor(fi), np.floor(fj)
    # The stable-form root C/q in each point's own cell, written out from the corners (the
    # latitudes are linear in fj: only fy enters y, so A = gy d, B = gy b - d Y, C = -b Y).
    x0, x1 = pos(ti, tj)[0], pos(ti + 1, tj)[0]
    x2, x3 = pos(ti, tj + 1)[0], pos(ti + 1, tj + 1)[0]
    b, d, gy = x1 - x0, x0 - x1 - x2 + x3, 0.01
    Y = lat - pos(ti, tj)[1]
    qb, qc = gy * b - d * Y, -b * Y
    q = -0.5 * (qb + np.copysign(np.sqrt(np.maximum(qb * qb - 4 * gy * d * qc, 0)), qb))
    assert np.mean(np.abs(qc / q - (fj - tj)) > 1e-6) > 0.02
    i, j, fx, fy, ok = g.locate(lat, lon)
    assert ok.all()
    assert np.allclose(i + fx, fi, atol=1e-9) and np.allclose(j + fy, fj, atol=1e-9)
    for p in range(2000):
        got = g.locate_scalar(lat[p], lon[p])
        assert got[0] + got[2] == pytest.approx(fi[p], abs=1e-9)
        assert got[1] + got[3] == pytest.approx(fj[p], abs=1e-9)


@pytest.mark.slow
def test_batches_on_irregular_per_column_levels_match_each_columns_own_fit():
    """Columns whose levels share no pattern (so that the first guess of a segment is often
    wrong and the search must move), land columns and shallow ones, more points than a block
    (the sorted path): each point against the four corner columns' own fits computed here
    (numpy's interp, scipy's CubicSpline and PchipInterpolator), held above the top level,
    nothing below the bottom, the weights renormalised."""
    from scipy.interpolate import CubicSpline, PchipInterpolator
    a = math.radians(25)
    ny, nx, nz = 14, 17, 9
    jj, ii = np.mgrid[0:ny, 0:nx].astype(float)

    def pos(fi, fj):
        x, y = fi * math.cos(a) - fj * math.sin(a), fi * math.sin(a) + fj * math.cos(a)
        return 5 + 0.02 * x, 58 + 0.01 * y
    lon, lat = pos(ii, jj)
    rng = np.random.default_rng(11)
    bottom = rng.uniform(15, 400, (ny, nx))
    top = rng.uniform(0.3, 4.0, (ny, nx))
    frac = np.cumsum(rng.uniform(0.05, 1.0, (nz - 1, ny, nx)) ** 3, axis=0)
    frac = np.concatenate([np.zeros((1, ny, nx)), frac / frac[-1]])
    depth = top + (bottom - top) * frac
    u = np.sin(depth / 37.0) + 0.1 * ii
    v = np.cos(depth / 53.0) - 0.05 * jj
    land = rng.uniform(size=(ny, nx)) < 0.08
    u[:, land] = np.nan
    v[:, land] = np.nan
    snap = Snapshot(T0, lon, lat, depth, u, v)
    n = 20000
    fi, fj = rng.uniform(0, nx - 1, n), rng.uniform(0, ny - 1, n)
    qlon, qlat = pos(fi, fj)
    h = rng.uniform(0.0, 420.0, n)
    ti = np.minimum(np.floor(fi), nx - 2).astype(int)
    tj = np.minimum(np.floor(fj), ny - 2).astype(int)
    fits = {"trilinear": lambda z, y: (lambda t: np.interp(t, z, y)),
            "spline": CubicSpline, "pchip": PchipInterpolator}
    for method, fit in fits.items():
        # Each point's four corners in turn (the sums in the same order for every point), each
        # column's own fit made once and evaluated at all the points that use that corner.
        num, den = np.zeros((2, n)), np.zeros(n)
        for di, dj, w in ((0, 0, (1 - fi + ti) * (1 - fj + tj)),
                          (1, 0, (fi - ti) * (1 - fj + tj)),
                          (0, 1, (1 - fi + ti) * (fj - tj)),
                          (1, 1, (fi - ti) * (fj - tj))):
            cj, ci = tj + dj, ti + di
            for col in set(zip(cj.tolist(), ci.tolist())):
                z = depth[:, col[0], col[1]]
                use = (cj == col[0]) & (ci == col[1]) & (h <= z[-1]) & (w > 0)
                if land[col] or not use.any():
                    continue
                at = np.maximum(h[use], z[0])  # held above the model's top level
                num[0, use] += w[use] * fit(z, u[:, col[0], col[1]])(at)
                num[1, use] += w[use] * fit(z, v[:, col[0], col[1]])(at)
                den[use] += w[use]
        want = np.full((2, n), np.nan)
        want[:, den > 0] = num[:, den > 0] / den[den > 0]
        it = Interpolator(snap, method)
        got = it.velocity(qlat, qlon, h)
        assert np.array_equal(np.isnan(got[0]), np.isnan(want[0])), method
        assert np.nanmax(np.abs(got[0] - want[0])) < 1e-9, method
        assert np.nanmax(np.abs(got[1] - want[1])) < 1e-9, method
        for p in range(300):
            try:
                one = it.velocity_scalar(qlat[p], qlon[p], h[p])
            except OutOfDomainError:
                assert np.isnan(want[0, p]), (method, p)
                continue
            assert one[0] == pytest.approx(want[0, p], abs=1e-9), (method, p)
            assert one[1] == pytest.approx(want[1, p], abs=1e-9), (method, p)

# -- projected CF grids ------------------------------------------------------------------
PS = {"grid_mapping_name": "polar_stereographic", "straight_vertical_longitude_from_pole": -45.0,
      "latitude_of_projection_origin": 90.0, "standard_parallel": 70.0, "false_easting": 0.0,
      "false_northing": 0.0, "semi_major_axis": 6378137.0,
      "inverse_flattening": 298.257223563}


def time_and_depth(ds, time_name, time_units, depth_name, depths, depth_dtype="f8"):
    """The time (one step at 0) and depth coordinates of a small CF test file."""
    t = ds.createVariable(time_name, "f8", (time_name,))
    t.units = time_units
    t[:] = [0.0]
    d = ds.createVariable(depth_name, depth_dtype, (depth_name,))
    d.units, d.positive = "m", "down"
    d[:] = depths


def projected_file(path, *, mapping=PS, shift_lat=0.0, components="x", with_latlon=True):
    import pyproj
    xs = np.arange(-300.0, 301.0, 50.0)  # km
    ys = np.arange(-2200.0, -1799.0, 50.0)
    ds = netCDF4.Dataset(path, "w")
    for n, a in (("time", [0.0]), ("depth", [0.0, 10.0, 50.0]), ("y", ys), ("x", xs)):
        ds.createDimension(n, len(a))
    time_and_depth(ds, "time", "hours since 2020-01-01", "depth", [0.0, 10.0, 50.0])
    for n, a, std in (("x", xs, "projection_x_coordinate"), ("y", ys, "projection_y_coordinate")):
        var = ds.createVariable(n, "f8", (n,))
        var.units, var.standard_name = "km", std
        var[:] = a
    gm = ds.createVariable("crs", "i4", ())
    for k, val in mapping.items():
        gm.setncattr(k, val)
    if with_latlon:
        X, Y = np.meshgrid(xs * 1000, ys * 1000)
        crs = pyproj.CRS.from_cf(PS)
        lon, lat = pyproj.Transformer.from_crs(crs, crs.geodetic_crs,
                                               always_xy=True).transform(X, Y)
        for n, a, u in (("lat", lat + shift_lat, "degrees_north"), ("lon", lon, "degrees_east")):
            var = ds.createVariable(n, "f8", ("y", "x"))
            var.units = u
            var[:] = a
    names = ("x_sea_water_velocity", "y_sea_water_velocity") if components == "x" else \
        ("eastward_sea_water_velocity", "northward_sea_water_velocity")
    for n, std, val in (("ux", names[0], 1.0), ("vy", names[1], 0.0)):
        var = ds.createVariable(n, "f4", ("time", "depth", "y", "x"))
        var.standard_name, var.units, var.grid_mapping = std, "m s-1", "crs"
        if with_latlon:
            var.coordinates = "lat lon"
        var[:] = np.full((1, 3, len(ys), len(xs)), val)
    ds.close()
    return str(path)


def test_projected_grid_components_along_x_are_rotated_by_the_local_grid_angle(tmp_path):
    for with_latlon in (True, False):
        f = open_current_file(projected_file(tmp_path / f"p{with_latlon}.nc",
                                             with_latlon=with_latlon))
        e, n = f.read_step(0)
        theta = np.radians(f.lon - (-45.0))  # north polar stereographic: x along (cos, -sin)
        assert np.allclose(e[0], np.cos(theta), atol=1e-6)
        assert np.allclose(n[0], -np.sin(theta), atol=1e-6)
        snap = Snapshot(f.times[0], f.lon, f.lat, f.depth, e, n)
        for m in METHODS:
            lat, lon = f.lat[4, 6] + 0.01, f.lon[4, 6] + 0.02
            got = Interpolator(snap, m).velocity_scalar(lat, lon, 5.0)
            th = math.radians(lon + 45.0)
            assert got == pytest.approx((math.cos(th), -math.sin(th)), abs=2e-3), m
        f.close()


@pytest.mark.slow
def test_projected_grid_refusals(tmp_path):
    with pytest.raises(InputFileError, match="bad.nc: grid_mapping 'crs' \\(no_such_projection\\) "
                       "is not a projection pyproj knows"):
        open_current_file(projected_file(tmp_path / "bad.nc", mapping={
            "grid_mapping_name": "no_such_projection"}))
    with pytest.raises(InputFileError, match="off.nc: lat/lon and the projection of x/y by 'crs' "
                       "disagree at point .* more than a cell"):
        open_current_file(projected_file(tmp_path / "off.nc", shift_lat=1.0))
    # within a cell: accepted, and the file's own positions are the ones used
    f = open_current_file(projected_file(tmp_path / "near.nc", shift_lat=0.05))
    assert f.lat.max() > 0.04 + open_current_file(projected_file(
        tmp_path / "near0.nc")).lat.max()


def curvilinear_cf_file(path, components):
    a = math.radians(30.0)
    jj, ii = np.mgrid[0:12, 0:15].astype(float)
    lat = 40.0 + 0.05 * (ii * math.sin(a) + jj * math.cos(a))
    lon = 5.0 + 0.05 * (ii * math.cos(a) - jj * math.sin(a)) / math.cos(math.radians(40.0))
    ds = netCDF4.Dataset(path, "w")
    for n, k in (("time_counter", 1), ("deptht", 2), ("y", 12), ("x", 15)):
        ds.createDimension(n, k)
    time_and_depth(ds, "time_counter", "seconds since 2020-01-01", "deptht", [1.0, 20.0], "f4")
    for n, arr, u in (("nav_lat", lat, "degrees_north"), ("nav_lon", lon, "degrees_east")):
        var = ds.createVariable(n, "f8", ("y", "x"))
        var.units = u
        var[:] = arr
    for n, std, val in zip(("uo", "vo"), components, (0.3, -0.1)):
        var = ds.createVariable(n, "f4", ("time_counter", "deptht", "y", "x"))
        var.standard_name, var.units, var.coordinates = std, "m/s", "nav_lat nav_lon"
        var[:] = np.full((1, 2, 12, 15), val)
    ds.close()
    return str(path)


@pytest.mark.slow
def test_curvilinear_cf_grid_with_east_north_or_grid_relative_components(tmp_path):
    a = math.radians(30.0)
    for comps, want in ((("eastward_sea_water_velocity", "northward_sea_water_velocity"),
                         (0.3, -0.1)),
                        (("x_sea_water_velocity", "y_sea_water_velocity"),
                         (0.3 * math.cos(a) + 0.1 * math.sin(a),
                          0.3 * math.sin(a) - 0.1 * math.cos(a)))):
        path = curvilinear_cf_file(tmp_path / f"{comps[0]}.nc", comps)
        db = tmp_path / f"{comps[0]}.db"
        subprocess.run([*CLI, "ingest", "--db", str(db), path], check=True,
                       capture_output=True, cwd=ROOT)
        out = subprocess.run([*CLI, "query", "--db", str(db), "--lat", "40.3", "--lon", "5.2",
                              "--depth", "10", "--json"], capture_output=True, text=True,
                             cwd=ROOT, check=True).stdout
        import json
        got = json.loads(out)
        got = got[0] if isinstance(got, list) else got
        assert got["u"] == pytest.approx(want[0], abs=2e-3)
        assert got["v"] == pytest.approx(want[1], abs=2e-3)


@pytest.mark.slow
def test_the_archive_holds_model_grids_and_its_tiles_answer_as_the_whole(real, tmp_path):
    from ocean_current_core.archive import ZarrArchive
    from ocean_current_core.field import current_field
    from ocean_current_core.tiles import tiled_field
    cases = [([real(f"Nordic_subset_day{d}.nc") for d in (1, 2, 3)], {}, 8,
              "2016-02-03T12:00:00Z", (66.6, 68.1, 12.2, 15.8, 300.0)),
             ([real("croco_his.nc")], {"grid": real("croco_grd.nc"),
                                       "time_origin": "2000-01-01"}, 16,
              "2000-01-04T00:00:00Z", (-38.0, -26.0, 8.0, 22.0, 5000.0))]
    rng = np.random.default_rng(5)
    for k, (files, opts, tile, t, box) in enumerate(cases):
        db = CurrentDatabase(tmp_path / f"{k}.db", create=True)
        db.ingest(files, options=ReaderOptions(**opts))
        path = str(tmp_path / f"{k}.zarr")
        ZarrArchive.ingest(path, files, tile=tile, options=ReaderOptions(**opts))
        arc = ZarrArchive(path)
        assert arc.format_version == 2 and arc.columns
        n = 20000
        q = (rng.uniform(box[0], box[1], n), rng.uniform(box[2], box[3], n),
             rng.uniform(0, box[4], n))
        whole, tiled = current_field(db, t), tiled_field(arc, t, tile=arc.tile)
        for m in METHODS:
            a, b = whole.velocity(*q, m), tiled.velocity(*q, m)
            assert np.array_equal(np.isnan(a[0]), np.isnan(b[0])) and np.isfinite(a[0]).sum() > 100
            assert np.nanmax(np.abs(a[0] - b[0])) < 1e-12 and np.nanmax(np.abs(a[1] - b[1])) < 1e-12
        np.testing.assert_array_equal(arc.grid(t).depth, db.grid(t).depth)
        db.close()


@pytest.mark.slow
def test_validate_and_report_work_on_a_curvilinear_s_level_database(real, tmp_path):
    import json
    db = tmp_path / "n.db"
    subprocess.run([*CLI, "ingest", "--db", str(db), real("Nordic_subset_day1.nc")],
                   check=True, capture_output=True, cwd=ROOT)
    out = subprocess.run([*CLI, "validate", "--db", str(db), "--json"], capture_output=True,
                         text=True, cwd=ROOT, timeout=300)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)
    assert result["grid"]["layout"] == "curvilinear" and "s-levels" in result["grid"]["levels"]
    for m in METHODS:
        entry = result["methods"][m]
        assert entry["node_max_error"] < 1e-9 and entry["node_invalid"] == 0
        for kind in ("horizontal", "vertical"):
            assert entry[kind]["n_points"] > 1000 and entry[kind]["rmse_u"] < 0.2
    for store in (db, tmp_path / "n.zarr"):
        if store != db:
            subprocess.run([*CLI, "ingest", "--db", str(store), real("Nordic_subset_day1.nc")],
                           check=True, capture_output=True, cwd=ROOT)
        for command in ("info", "months"):
            proc = subprocess.run([*CLI, command, "--db", str(store)], capture_output=True,
                                  text=True, cwd=ROOT, timeout=120)
            assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
            assert "31x21x35" in proc.stdout, proc.stdout
            if command == "info":
                assert "(i x j x level, curvilinear, s-levels)" in proc.stdout
    rep = tmp_path / "rep"
    proc = subprocess.run([*CLI, "report", "--db", str(db), "--out", str(rep),
                           "--float-cycles", "1"], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    for name in ("profile.png", "quiver.png", "holdout.png", "float_3d.png", "index.html"):
        assert (rep / name).stat().st_size > 1000, name
    page = (rep / "index.html").read_text()
    assert "MET Norway" in page and "curvilinear" in page and "s-levels" in page
    assert "GFDL" not in page  # "momentum" in the ROMS attributes is not "mom"


def test_a_rotated_pole_grid_is_read_through_its_grid_mapping(tmp_path):
    path = str(tmp_path / "rot.nc")
    rl, ra = np.arange(-5.0, 5.01, 0.5), np.arange(-4.0, 4.01, 0.5)
    ds = netCDF4.Dataset(path, "w")
    for n, a in (("time", [0.0]), ("depth", [0.0, 10.0]), ("rlat", ra), ("rlon", rl)):
        ds.createDimension(n, len(a))
    time_and_depth(ds, "time", "hours since 2020-01-01", "depth", [0.0, 10.0])
    for n, a, std in (("rlon", rl, "grid_longitude"), ("rlat", ra, "grid_latitude")):
        var = ds.createVariable(n, "f8", (n,))
        var.units, var.standard_name = "degrees", std
        var[:] = a
    gm = ds.createVariable("rotated_pole", "i4", ())
    gm.grid_mapping_name = "rotated_latitude_longitude"
    gm.grid_north_pole_latitude = 40.0
    gm.grid_north_pole_longitude = -170.0
    for n, std, val in (("u", "x_sea_water_velocity", 0.6), ("v", "y_sea_water_velocity", 0.8)):
        var = ds.createVariable(n, "f4", ("time", "depth", "rlat", "rlon"))
        var.standard_name, var.units, var.grid_mapping = std, "m s-1", "rotated_pole"
        var[:] = np.full((1, 2, ra.size, rl.size), val)
    ds.close()
    f = open_current_file(path)
    e, n = f.read_step(0)
    assert f.lat.min() > 40 and f.lat.max() < 60  # rotated pole at 40 N: centre near 50 N, 10 E
    assert np.allclose(np.hypot(e, n), 1.0, atol=1e-6)  # a rotation keeps the speed
    # at the rotated grid's centre the rotated axes are east/north (the pole's meridian)
    j, i = np.argmin(np.abs(ra)), np.argmin(np.abs(rl))
    assert (e[0, j, i], n[0, j, i]) == pytest.approx((0.6, 0.8), abs=1e-4)
    f.close()


@pytest.mark.slow
def test_the_model_grid_benchmark_runs_on_the_nordic_grid_and_a_synthetic_one(real, tmp_path):
    """Figures are not asserted (speed lives in the README); the protocol must run and give
    every figure, on a real and a synthetic model grid."""
    from benchmarks.bench_grids import bench_snapshot, synthetic
    db = CurrentDatabase(tmp_path / "n.db", create=True)
    db.ingest([real("Nordic_subset_day1.nc")])
    results = [bench_snapshot(db.snapshot(), "nordic", batch_sizes=(2000,)),
               bench_snapshot(synthetic(40, curvilinear=True), "synthetic", batch_sizes=(2000,))]
    for r in results:
        for m in ("trilinear", "spline"):
            e = r["methods"][m]
            assert e["vehicle_median_us"] > 0 and e["batch_2000_points_per_s"] > 0
    assert results[1]["layout"] == "curvilinear" and results[1]["levels"] == "s-levels"
    db.close()


def test_the_like_for_like_benchmark_alternates_both_grids_and_gives_every_ratio():
    from benchmarks.bench_grids import interleaved, interleaved_table, synthetic
    rows = interleaved(synthetic(40, curvilinear=False), synthetic(40, curvilinear=True),
                       batch_sizes=(500, 3000), reps=(3, 2))
    assert [(r["method"], r["points"], r["calls"]) for r in rows] == \
        [("trilinear", 500, 3), ("trilinear", 3000, 2), ("spline", 500, 3), ("spline", 3000, 2)]
    for r in rows:
        assert r["ratio"] == pytest.approx(r["regular_points_per_s"] /
                                           r["curvilinear_points_per_s"])
    assert interleaved_table(rows).count("\n") == len(rows) + 1


def test_a_z_level_snapshot_not_held_above_is_invalid_above_its_shallowest_level():
    lon, lat = np.linspace(10, 11, 4), np.linspace(60, 61, 3)
    depth = np.array([100.0, 200.0, 300.0])
    u = np.ones((3, 3, 4))
    for held in (True, False):
        snap = Snapshot(T0, lon, lat, depth, u, 0.5 * u, held_above=held)
        for m in METHODS:
            it = Interpolator(snap, m)
            got = it.velocity(60.5, 10.5, np.array([50.0, 150.0]))[0]
            assert got[1] == pytest.approx(1.0)
            assert (got[0] == pytest.approx(1.0)) if held else np.isnan(got[0]), (m, held)
