"""The interpolation methods against fields whose exact answer is known, against independent
implementations (scipy), and as properties (hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import CubicSpline, PchipInterpolator, RegularGridInterpolator

from ocean_current_core.readers import ReaderOptions
from ocean_current_core.errors import InvalidQueryError, OutOfDomainError
from ocean_current_core.interpolation import METHODS, Interpolator
from ocean_current_core.snapshot import Snapshot

LON = np.array([120.0, 120.5, 121.0, 121.5, 122.0, 123.0])
LAT = np.array([20.0, 20.5, 21.0, 22.0, 22.5])
DEPTH = np.array([2.5, 5.0, 7.5, 10.0, 20.0, 50.0, 100.0, 300.0, 1000.0, 3000.0, 4000.0, 5500.0])


def make_snapshot(fu, fv=None, lon=LON, lat=LAT, depth=DEPTH, mask=None) -> Snapshot:
    z, y, x = np.meshgrid(depth, lat, lon, indexing="ij")
    u = fu(x, y, z).astype(float)
    v = (fv or (lambda x, y, z: -2.0 * fu(x, y, z)))(x, y, z).astype(float)
    if mask is not None:
        u[mask] = np.nan
        v[mask] = np.nan
    return Snapshot("2020-01-15T00:00:00Z", lon, lat, depth, u, v, snapshot_id=1)


def random_points(n, rng, zmin=DEPTH[0], zmax=DEPTH[-1]):
    return (rng.uniform(LAT[0], LAT[-1], n), rng.uniform(LON[0], LON[-1], n),
            rng.uniform(zmin, zmax, n))


def linear(x, y, z):
    return 0.3 + 0.02 * (x - 120) - 0.05 * (y - 20) + 1e-4 * z


@pytest.mark.parametrize("method", [m for m in METHODS if m != "nearest"])
def test_linear_field_is_reproduced_exactly(method):
    snap = make_snapshot(linear)
    it = Interpolator(snap, method)
    lat, lon, z = random_points(2000, np.random.default_rng(1))
    u, v = it.velocity(lat, lon, z)
    assert np.max(np.abs(u - linear(lon, lat, z))) < 1e-12
    assert np.max(np.abs(v + 2 * linear(lon, lat, z))) < 1e-12


def cubic(x, y, z):
    s = z / 1000.0
    return 0.8 - 0.9 * s + 0.35 * s ** 2 - 0.04 * s ** 3 + 0 * x


def test_cubic_profile_exact_for_spline_and_newton_between_10_and_3500():
    snap = make_snapshot(cubic)
    lat, lon, z = random_points(3000, np.random.default_rng(2))
    u, _ = Interpolator(snap, "spline").velocity(lat, lon, z)
    assert np.max(np.abs(u - cubic(lon, lat, z))) < 1e-12
    u, _ = Interpolator(snap, "newton").velocity(lat, lon, z)
    mid = (z > 10.0) & (z < 3500.0)
    assert np.max(np.abs(u[mid] - cubic(lon, lat, z)[mid])) < 1e-12
    # Outside 10..3500 m Newton is linear in depth, as the paper says: not exact for a cubic.
    deep = z > 3500.0
    lin = Interpolator(snap, "trilinear").velocity(lat[deep], lon[deep], z[deep])[0]
    assert np.max(np.abs(u[deep] - lin)) < 1e-12
    assert np.max(np.abs(u[deep] - cubic(lon, lat, z)[deep])) > 1e-4


def test_values_above_the_top_level_are_held():
    snap = make_snapshot(cubic)
    for method in METHODS:
        it = Interpolator(snap, method)
        top = it.velocity_scalar(21.0, 121.0, DEPTH[0])
        assert it.velocity_scalar(21.0, 121.0, 0.0) == pytest.approx(top, abs=1e-12)
        assert it.velocity_scalar(21.0, 121.0, 1.0) == pytest.approx(top, abs=1e-12)


def test_nearest_snaps_at_cell_midpoints():
    snap = make_snapshot(lambda x, y, z: 1000 * x + 10 * y + z / 1000.0)
    it = Interpolator(snap, "nearest")
    eps = 1e-6
    # Just west of the lon midpoint 120.25 -> node 120.0; just east -> 120.5.
    assert it.velocity_scalar(20.0, 120.25 - eps, 20.0)[0] == pytest.approx(1000 * 120 + 200 + 0.02)
    assert it.velocity_scalar(20.0, 120.25 + eps, 20.0)[0] == \
        pytest.approx(1000 * 120.5 + 200 + 0.02)
    # Depth: 50..100 midpoint 75: just above -> 50, just below -> 100.
    assert it.velocity_scalar(20.0, 120.0, 75.0 - eps)[0] == pytest.approx(120000 + 200 + 0.05)
    assert it.velocity_scalar(20.0, 120.0, 75.0 + eps)[0] == pytest.approx(120000 + 200 + 0.1)
    # The vector path agrees.
    u, _ = it.velocity(np.array([20.0, 20.0]), np.array([120.25 - eps, 120.25 + eps]),
                       np.array([20.0, 20.0]))
    assert u.tolist() == pytest.approx([120200.02, 120700.02])


def test_nearest_skips_columns_invalid_at_depth():
    mask = np.zeros((DEPTH.size, LAT.size, LON.size), bool)
    mask[DEPTH > 100, 0, 0] = True  # the column at (20, 120) ends at 100 m
    snap = make_snapshot(lambda x, y, z: x + 0 * z, mask=mask)
    it = Interpolator(snap, "nearest")
    assert it.velocity_scalar(20.0, 120.1, 50.0)[0] == 120.0
    assert it.velocity_scalar(20.0, 120.1, 500.0)[0] == 120.5


def test_seabed_coast_and_renormalised_weights():
    mask = np.zeros((DEPTH.size, LAT.size, LON.size), bool)
    mask[:, 0, 0] = True                   # land at the corner (20, 120)
    mask[DEPTH > 300, 0, 1] = True         # seabed at 300 m at (20, 120.5)
    snap = make_snapshot(lambda x, y, z: 1.0 + 0 * x, mask=mask)
    for method in METHODS:
        it = Interpolator(snap, method)
        # Only valid corners count, and their weights are renormalised: a constant stays.
        assert it.velocity_scalar(20.2, 120.2, 50.0)[0] == pytest.approx(1.0, abs=1e-12)
        # Below 300 m the column at 120.5 is invalid; the two northern ones remain.
        assert it.velocity_scalar(20.2, 120.2, 1000.0)[0] == pytest.approx(1.0, abs=1e-12)
        u, v = it.velocity(np.array([20.0]), np.array([120.0]), np.array([50.0]))
        if method == "nearest":  # the nearest valid column of the 4
            assert it.velocity_scalar(20.0, 120.0, 50.0)[0] == 1.0 and u[0] == 1.0
            continue
        with pytest.raises(OutOfDomainError, match="no valid"):
            it.velocity_scalar(20.0, 120.0, 50.0)  # exactly on the land node: no weight left
        assert np.isnan(u[0]) and np.isnan(v[0])


@pytest.mark.parametrize("nvalid,degree", [(2, 1), (3, 2)])
def test_short_columns_are_linear_or_quadratic(nvalid, degree):
    depth = np.array([0.0, 100.0, 200.0, 300.0, 400.0])
    mask = np.zeros((5, LAT.size, LON.size), bool)
    mask[nvalid:] = True
    poly = (lambda x, y, z: 1 + z / 100) if degree == 1 else \
        (lambda x, y, z: 1 + (z / 100) ** 2 + 0 * x)
    snap = make_snapshot(poly, depth=depth, mask=mask)
    zq = np.linspace(0, depth[nvalid - 1], 17)
    for method in ("newton", "spline"):
        it = Interpolator(snap, method)
        u, _ = it.velocity(np.full(17, 21.0), np.full(17, 121.0), zq)
        assert np.max(np.abs(u - poly(0, 0, zq))) < 1e-12
        assert np.isnan(it.velocity(np.array([21.0]), np.array([121.0]),
                                    np.array([depth[nvalid - 1] + 1]))[0][0])


def test_out_of_domain_names_the_bound():
    it = Interpolator(make_snapshot(linear), "spline")
    with pytest.raises(OutOfDomainError, match=r"longitude 119\.0 is outside the data \(west "
                                               r"bound 120\.0\)"):
        it.velocity_scalar(21.0, 119.0, 10.0)
    with pytest.raises(OutOfDomainError, match=r"latitude 23\.0 is outside the data \(north"):
        it.velocity_scalar(23.0, 121.0, 10.0)
    with pytest.raises(OutOfDomainError, match="below the deepest level 5500.0 m"):
        it.velocity_scalar(21.0, 121.0, 6000.0)
    with pytest.raises(OutOfDomainError, match="above the sea surface"):
        it.velocity_scalar(21.0, 121.0, -1.0)
    u, v = it.velocity([21.0, 19.0, 21.0, 21.0], [121.0, 121.0, 124.0, 121.0],
                       [10.0, 10.0, 10.0, 6000.0])
    assert np.isfinite(u[0]) and np.isnan(u[1:]).all() and np.isnan(v[1:]).all()


def test_longitude_conventions():
    lon = np.array([178.0, 179.0, 180.0, 181.0, 182.0])
    snap = make_snapshot(lambda x, y, z: x + 0 * z, lon=lon)
    it = Interpolator(snap, "trilinear")
    assert it.velocity_scalar(21.0, -179.5, 10.0)[0] == pytest.approx(180.5)
    assert it.velocity_scalar(21.0, 180.5, 10.0)[0] == pytest.approx(180.5)
    assert it.velocity(np.array([21.0]), np.array([-179.5]), np.array([10.0]))[0][0] == \
        pytest.approx(180.5)


@pytest.mark.parametrize("method", METHODS)
def test_scalar_and_vector_paths_agree(method):
    rng = np.random.default_rng(3)
    mask = rng.random((DEPTH.size, LAT.size, LON.size)) < 0.15
    snap = make_snapshot(lambda x, y, z: np.sin(x) * np.cos(y) * np.exp(-z / 800),
                         mask=mask)
    it = Interpolator(snap, method)
    lat, lon, z = random_points(500, rng, zmin=0.0)
    u, v = it.velocity(lat, lon, z)
    for k in range(lat.size):
        try:
            su, sv = it.velocity_scalar(lat[k], lon[k], z[k])
        except OutOfDomainError:
            assert np.isnan(u[k]) and np.isnan(v[k])
            continue
        assert su == pytest.approx(u[k], abs=1e-12) and sv == pytest.approx(v[k], abs=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_nodes_are_reproduced(method):
    snap = make_snapshot(lambda x, y, z: np.sin(3 * x) * np.cos(2 * y) * np.exp(-z / 500))
    it = Interpolator(snap, method)
    z, y, x = np.meshgrid(DEPTH, LAT, LON, indexing="ij")
    u, v = it.velocity(y.ravel(), x.ravel(), z.ravel())
    assert np.max(np.abs(u - snap.u.ravel())) < 1e-9
    assert np.max(np.abs(v - snap.v.ravel())) < 1e-9


# ------------------------------------------------------------------ independent cross-checks
def independent_spline(snap, lat, lon, h, kind="spline"):
    """Per point: a fresh fit of the 4 surrounding columns, then renormalised bilinear."""
    out = []
    for la, lo, z in zip(lat, lon, h):
        i = min(max(np.searchsorted(snap.lon, lo, "right") - 1, 0), snap.lon.size - 2)
        j = min(max(np.searchsorted(snap.lat, la, "right") - 1, 0), snap.lat.size - 2)
        fx = (lo - snap.lon[i]) / (snap.lon[i + 1] - snap.lon[i])
        fy = (la - snap.lat[j]) / (snap.lat[j + 1] - snap.lat[j])
        num = den = 0.0
        for di, dj, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)),
                          (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
            col = snap.u[:, j + dj, i + di]
            ok = np.isfinite(col)
            zs, ys = snap.depth[ok], col[ok]
            if zs.size == 0 or z > zs[-1] or w == 0:
                continue
            zz = max(z, zs[0])
            if zs.size == 1:
                val = ys[0]
            elif kind == "spline":
                val = CubicSpline(zs, ys, bc_type="not-a-knot")(zz) if zs.size > 2 else \
                    np.polyval(np.polyfit(zs, ys, zs.size - 1), zz)
            else:
                val = PchipInterpolator(zs, ys)(zz)
            num += w * val
            den += w
        out.append(num / den if den > 0 else np.nan)
    return np.array(out)


@pytest.mark.parametrize("name,opts", [
    pytest.param("GLORYS_coarse_test_data.nc", {}, id="glorys-coarse"),
    pytest.param("cmems_glo12_anfc_daily_french_coast_uovo.nc", {}, id="cmems"),
    pytest.param("gt4d011.cdf", {"u_var": "U", "v_var": "V"}, id="gfdl"),
])
def test_against_scipy_on_real_files(tmp_path, real, name, opts):
    from ocean_current_core import CurrentDatabase
    db = CurrentDatabase(tmp_path / "r.db", create=True)
    db.ingest([real(name)], options=ReaderOptions(**opts))
    snap = db.snapshot(db.times()[0])
    rng = np.random.default_rng(7)
    # trilinear == RegularGridInterpolator(linear) where all 8 cell corners are valid.
    rgi = RegularGridInterpolator((snap.depth, snap.lat, snap.lon), snap.u, method="linear",
                                  bounds_error=False)
    n = 40000
    lat = rng.uniform(snap.lat[0], snap.lat[-1], n)
    lon = rng.uniform(snap.lon[0], snap.lon[-1], n)
    z = rng.uniform(snap.depth[0], snap.depth[-1], n)
    ref = rgi(np.column_stack([z, lat, lon]))
    u, _ = Interpolator(snap, "trilinear").velocity(lat, lon, z)
    both = np.isfinite(ref)
    assert both.sum() > 100
    assert np.max(np.abs(u[both] - ref[both])) < 1e-6
    # spline and pchip against a fresh scipy fit per point, seabed and coasts included.
    pick = np.concatenate([np.nonzero(np.isfinite(u))[0][:250], np.arange(50)])
    lat, lon, z = lat[pick], lon[pick], z[pick]  # mostly ocean points, some anywhere
    for kind in ("spline", "pchip"):
        u, _ = Interpolator(snap, kind).velocity(lat, lon, z)
        ref = independent_spline(snap, lat, lon, z, kind)
        assert np.array_equal(np.isnan(u), np.isnan(ref))
        ok = np.isfinite(ref)
        assert ok.sum() > 20
        assert np.max(np.abs(u[ok] - ref[ok])) < 1e-6


# ------------------------------------------------------------------ properties
PROP_SNAP = make_snapshot(lambda x, y, z: np.sin(2 * x) * np.cos(3 * y) * np.exp(-z / 700)
                          + 0.1 * np.cos(z / 90.0),
                          mask=np.random.default_rng(9).random((DEPTH.size, LAT.size,
                                                                LON.size)) < 0.1)
PROP = {m: Interpolator(PROP_SNAP, m) for m in METHODS}
lat_st = st.floats(LAT[0], LAT[-1])
lon_st = st.floats(LON[0], LON[-1])
depth_st = st.floats(0.0, DEPTH[-1])


@settings(max_examples=300, deadline=None)
@given(lat_st, lon_st, st.floats(DEPTH[0], DEPTH[-1]))
def test_trilinear_and_pchip_stay_within_the_values_they_combine(lat, lon, z):
    for m in ("trilinear", "pchip"):
        u, _ = PROP[m].velocity(np.array([lat]), np.array([lon]), np.array([z]))
        if np.isfinite(u[0]):
            assert _within_bracketing_levels(lat, lon, z, u[0])


def _within_bracketing_levels(lat, lon, z, value):
    """Is value within the valid levels just above and below z of the 4 corner columns?"""
    i = min(max(np.searchsorted(LON, lon, "right") - 1, 0), LON.size - 2)
    j = min(max(np.searchsorted(LAT, lat, "right") - 1, 0), LAT.size - 2)
    vals = []
    for dj in (0, 1):
        for di in (0, 1):
            col = PROP_SNAP.u[:, j + dj, i + di]
            ok = np.isfinite(col)
            zs, ys = DEPTH[ok], col[ok]
            if zs.size and z <= zs[-1]:
                kk = min(max(np.searchsorted(zs, max(z, zs[0]), "left") - 1, 0),
                         max(zs.size - 2, 0))
                vals += list(ys[kk:kk + 2])
    return min(vals) - 1e-12 <= value <= max(vals) + 1e-12


@settings(max_examples=200, deadline=None)
@given(st.integers(1, LON.size - 2), lat_st, st.floats(DEPTH[0], 4000.0),
       st.sampled_from(["trilinear", "newton", "spline", "pchip"]))
def test_continuous_across_cell_edges(i, lat, z, method):
    it = PROP[method]
    edge = LON[i]
    eps = 1e-9
    a, _ = it.velocity(np.array([lat]), np.array([edge - eps]), np.array([z]))
    b, _ = it.velocity(np.array([lat]), np.array([edge + eps]), np.array([z]))
    if np.isfinite(a[0]) and np.isfinite(b[0]):
        assert abs(a[0] - b[0]) < 1e-6


@settings(max_examples=200, deadline=None)
@given(st.sampled_from([np.nan, np.inf, -np.inf]), st.integers(0, 2),
       st.sampled_from(list(METHODS)))
def test_nan_and_inf_are_refused_or_invalid(bad, which, method):
    q = [21.0, 121.0, 50.0]
    q[which] = bad
    u, v = PROP[method].velocity(np.array([q[0]]), np.array([q[1]]), np.array([q[2]]))
    assert np.isnan(u[0]) and np.isnan(v[0])
    with pytest.raises(InvalidQueryError, match="not finite"):
        PROP[method].velocity_scalar(*q)


@pytest.mark.parametrize("method", METHODS)
def test_a_global_grid_wraps_east_of_its_last_longitude(method):
    lon = np.arange(0.0, 360.0, 10.0)  # 0 .. 350: the cell 350 -> 360 closes the circle
    snap = make_snapshot(lambda x, y, z: np.cos(np.radians(x)) + 0 * z, lon=lon)
    it = Interpolator(snap, method)
    assert it.periodic
    for q in (355.0, -5.0, 359.999, 0.0, 725.0):
        u, _ = it.velocity_scalar(21.0, q, 50.0)
        uu, _ = it.velocity(np.array([21.0]), np.array([q]), np.array([50.0]))
        west = np.floor((q % 360.0) / 10.0) * 10.0
        frac = ((q % 360.0) - west) / 10.0
        cw, ce = np.cos(np.radians(west)), np.cos(np.radians(west + 10.0))
        if method == "nearest":
            # On the equator-ish row the nearest of the 4 is the nearer longitude (a tie goes
            # to the western corner, the first of the four).
            expected = cw if frac <= 0.5 else ce
        else:
            expected = (1 - frac) * cw + frac * ce
        assert u == pytest.approx(expected, abs=1e-12), q
        assert uu[0] == pytest.approx(u, abs=1e-12), q
    # A regional grid does not wrap.
    assert not Interpolator(make_snapshot(linear), method).periodic


def test_columns_with_many_levels_and_gaps_group_exactly():
    depth = np.linspace(0.0, 5500.0, 70)  # more levels than fit a 64-bit mask
    mask = np.zeros((70, LAT.size, LON.size), bool)
    mask[65:, 0, 0] = True          # two columns that differ only below level 64
    mask[66:, 0, 1] = True
    snap = make_snapshot(cubic, depth=depth, mask=mask)
    it = Interpolator(snap, "spline")
    z = np.linspace(0.0, depth[64], 50)
    u, _ = it.velocity(np.full(50, LAT[0]), np.full(50, LON[0]), z)
    assert np.max(np.abs(u - cubic(0, 0, z))) < 1e-9
    assert np.isnan(it.velocity(np.array([LAT[0]]), np.array([LON[0]]),
                                np.array([depth[65]]))[0][0])
    assert np.isfinite(it.velocity(np.array([LAT[0]]), np.array([LON[1]]),
                                   np.array([depth[65]]))[0][0])
