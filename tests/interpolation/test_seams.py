"""The seams of issue 9 are real: a second grid implementation (2-D coordinates) and a second
source (synthetic, serving regions) give the same answers through the same field and methods;
a grid is validated once, when it is built; one memory budget bounds a long run."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from test_interpolation import LAT, LON, make_snapshot, random_points

from ocean_current_core import GridError, MemoryBudget, Region, Snapshot, current_field
from ocean_current_core.errors import OutOfDomainError, TimeSelectionError
from ocean_current_core.field import TimeVaryingCurrent
from ocean_current_core.grid import EDGE_TOL_DEG, RegularGrid
from ocean_current_core.interpolation import METHODS, Interpolator
from ocean_current_core.source import CurrentSource, GridAxes
from ocean_current_core.times import epoch_seconds, iso_from_epoch, resolve_snapshot


def smooth(x, y, z):
    return 0.3 * np.sin(np.radians(6 * x)) * np.cos(np.radians(5 * y)) * np.exp(-z / 800.0)


class TwoDGrid:
    """A grid given as 2-D longitude/latitude arrays (that happen to be regular): it finds
    cells by searching its own 2-D arrays, not through RegularGrid."""

    def __init__(self, lon2d: np.ndarray, lat2d: np.ndarray) -> None:
        self.lon2d, self.lat2d = lon2d, lat2d
        self.ny, self.nx = lon2d.shape
        self.periodic = False

    def _find(self, lat, lon):
        row, col = self.lon2d[0], self.lat2d[:, 0]
        ok = (lon >= row[0] - EDGE_TOL_DEG) & (lon <= row[-1] + EDGE_TOL_DEG) & \
            (lat >= col[0] - EDGE_TOL_DEG) & (lat <= col[-1] + EDGE_TOL_DEG)
        lon, lat = np.clip(lon, row[0], row[-1]), np.clip(lat, col[0], col[-1])
        i = np.clip(np.searchsorted(row, lon, side="right") - 1, 0, self.nx - 2)
        j = np.clip(np.searchsorted(col, lat, side="right") - 1, 0, self.ny - 2)
        fx = (lon - self.lon2d[j, i]) / (self.lon2d[j, i + 1] - self.lon2d[j, i])
        fy = (lat - self.lat2d[j, i]) / (self.lat2d[j + 1, i] - self.lat2d[j, i])
        return i, j, fx, fy, ok

    def locate(self, lat, lon):
        return self._find(np.asarray(lat), np.asarray(lon))

    def locate_scalar(self, lat, lon):
        i, j, fx, fy, ok = self._find(np.array([lat]), np.array([lon]))
        if not ok[0]:
            raise OutOfDomainError(f"({lat}, {lon}) is outside the 2-D grid")
        return int(i[0]), int(j[0]), float(fx[0]), float(fy[0])

    def east(self, i):
        return np.minimum(i + 1, self.nx - 1)

    def corner_positions(self, i, j):
        i1, j1 = self.east(i), np.minimum(j + 1, self.ny - 1)
        return [(self.lat2d[a, b], self.lon2d[a, b]) for a, b in ((j, i), (j, i1), (j1, i),
                                                                  (j1, i1))]

    def corner_positions_scalar(self, i, j):
        return [(float(a[0]), float(b[0])) for a, b in self.corner_positions(np.array([i]),
                                                                             np.array([j]))]


@pytest.mark.parametrize("method", METHODS)
def test_a_grid_written_with_2d_coordinates_gives_the_regular_answers(method):
    mask = np.zeros((12, LAT.size, LON.size), bool)
    mask[6:, 1:3, 2:4] = True  # a seabed
    snap = make_snapshot(smooth, mask=mask)
    lon2d, lat2d = np.meshgrid(snap.lon, snap.lat)
    regular = Interpolator(snap, method)
    other = Interpolator(snap, method, grid=TwoDGrid(lon2d, lat2d))
    assert type(other.grid) is TwoDGrid
    lat, lon, z = random_points(3000, np.random.default_rng(4))
    ur, vr = regular.velocity(lat, lon, z)
    uo, vo = other.velocity(lat, lon, z)
    np.testing.assert_allclose(uo, ur, rtol=0, atol=1e-12, equal_nan=True)
    np.testing.assert_allclose(vo, vr, rtol=0, atol=1e-12, equal_nan=True)
    for k in range(0, 3000, 150):
        try:
            expected = regular.velocity_scalar(lat[k], lon[k], z[k])
        except OutOfDomainError:
            with pytest.raises(OutOfDomainError):
                other.velocity_scalar(lat[k], lon[k], z[k])
            continue
        assert other.velocity_scalar(lat[k], lon[k], z[k]) == pytest.approx(expected,
                                                                             abs=1e-12)


class RegionSource:
    """A synthetic source that only serves regions, and records what it was asked for."""

    tile = None  # read whole (the protocol's way of saying how a source is served)

    def __init__(self, snapshots: list[Snapshot]) -> None:
        self._snaps = {s.time: s for s in snapshots}
        self.reads: list[tuple[str, Region]] = []
        self.budget = MemoryBudget(64 * 2 ** 20)

    @property
    def name(self) -> str:
        return "synthetic://regions"

    def times(self):
        return sorted(self._snaps)

    def resolve_time(self, time):
        return resolve_snapshot(self.times(), time, self.name)

    def bracket(self, instant):
        from ocean_current_core.times import bracket
        t = self.times()
        return bracket(t, [epoch_seconds(x) for x in t], instant, self.name)

    def change_token(self, time):
        return self._snaps[time].snapshot_id

    def grid(self, time):
        s = self._snaps[time]
        return GridAxes(s.lon, s.lat, s.depth)

    def read_region(self, time, region):
        self.reads.append((time, region))
        return self._snaps[time].cut(region)

    def snapshot(self, time=None):
        s = self._snaps[self.resolve_time(time)]
        return self.read_region(s.time, Region.whole(s.lat.size, s.lon.size))


def two_days():
    a = make_snapshot(smooth)
    b = make_snapshot(lambda x, y, z: 2.0 * smooth(x, y, z))
    from dataclasses import replace
    return [replace(a, time="2020-01-15T00:00:00Z", snapshot_id=1),
            replace(b, time="2020-01-16T00:00:00Z", snapshot_id=2)]


@pytest.mark.parametrize("method", METHODS)
def test_a_source_that_serves_regions_gives_the_whole_grids_answers(method):
    source = RegionSource(two_days())
    assert isinstance(source, CurrentSource)
    axes = source.grid("2020-01-15T00:00:00Z")
    box = (20.6, 21.4, 120.6, 121.4)
    region = axes.region_of_box(*box)
    assert region != axes.whole
    whole = current_field(source, "2020-01-15T12:00:00Z", time_interpolation="linear")
    tile = current_field(source, "2020-01-15T12:00:00Z", time_interpolation="linear",
                         region=region)
    rng = np.random.default_rng(9)
    n = 2000
    lat, lon = rng.uniform(box[0], box[1], n), rng.uniform(box[2], box[3], n)
    z = rng.uniform(0, 1200, n)
    source.reads.clear()
    ut, vt = tile.velocity(lat, lon, z, method)
    assert {r for _, r in source.reads} == {region}  # only the tile was read
    uw, vw = whole.velocity(lat, lon, z, method)
    np.testing.assert_allclose(ut, uw, rtol=0, atol=1e-12, equal_nan=True)
    np.testing.assert_allclose(vt, vw, rtol=0, atol=1e-12, equal_nan=True)
    assert np.isfinite(uw).all()
    # Halfway between the two days, the blend of the two.
    one = current_field(source, "2020-01-15")
    two = current_field(source, "2020-01-16")
    u1 = one.velocity(lat[:50], lon[:50], z[:50], method)[0]
    u2 = two.velocity(lat[:50], lon[:50], z[:50], method)[0]
    np.testing.assert_allclose(ut[:50], 0.5 * (u1 + u2), rtol=0, atol=1e-12)


@pytest.mark.parametrize("bad,match", [
    (dict(lat=LAT[::-1].copy()), "latitude axis must be strictly ascending"),
    (dict(lon=np.r_[LON[:3], LON[2], LON[4:]]), "longitude axis must be strictly ascending"),
    (dict(lon=np.r_[LON[:-1], np.nan]), "longitude axis has values that are not finite"),
])
def test_a_grid_is_validated_when_it_is_built_not_at_query_time(bad, match):
    snap = make_snapshot(smooth)
    from dataclasses import replace
    with pytest.raises(GridError, match=match):
        Interpolator(replace(snap, **bad), "spline")


def test_a_shape_mismatch_is_a_grid_error_not_an_index_error():
    snap = make_snapshot(smooth)
    from dataclasses import replace
    with pytest.raises(GridError, match=r"u has shape \(12, 5, 5\), the grid needs "
                                        r"\(12, 5, 6\) \(depth, lat, lon\)"):
        Interpolator(replace(snap, u=snap.u[:, :, :-1], v=snap.v[:, :, :-1]), "trilinear")
    with pytest.raises(GridError, match="spans 360 degrees|360 or more"):
        RegularGrid(np.arange(0.0, 361.0, 10.0), LAT)


def daily(n: int, shape=(12, 40, 40)) -> list[Snapshot]:
    nz, ny, nx = shape
    lon = 120.0 + 0.1 * np.arange(nx)
    lat = 20.0 + 0.1 * np.arange(ny)
    depth = np.linspace(0.0, 500.0, nz)
    rng = np.random.default_rng(0)
    base = rng.normal(0.0, 0.2, shape)
    t0 = epoch_seconds("2021-01-01T00:00:00Z")
    return [Snapshot(iso_from_epoch(t0 + 86400.0 * k), lon, lat, depth, base + 0.001 * k,
                     -base, snapshot_id=k + 1) for k in range(n)]


@pytest.mark.slow
def test_a_run_over_120_snapshots_stays_within_the_memory_budget():
    snaps = daily(120)
    source = RegionSource(snaps)
    one_table = Interpolator(snaps[0], "spline").nbytes
    budget = MemoryBudget(8 * one_table)  # room for 8 snapshots' tables, not 120
    source.budget = budget
    current = TimeVaryingCurrent(source, "linear", budget=budget)
    t0 = epoch_seconds(snaps[0].time)
    tracemalloc.start()
    try:
        base, _ = tracemalloc.get_traced_memory()
        peak_seen = 0
        for hour in range(0, 119 * 24, 6):  # every 6 h across 119 days
            current.velocity(21.5, 121.7, 120.0, t0 + 3600.0 * hour, "spline")
            assert budget.bytes <= budget.max_bytes
            peak_seen = max(peak_seen, tracemalloc.get_traced_memory()[0] - base)
    finally:
        tracemalloc.stop()
    stats = budget.stats()
    assert stats["evictions"] >= 100 and stats["over_budget"] == 0
    # What the run holds beyond the budget: the two snapshots of its bracket and the one being
    # built, never the 120 it passed.
    assert peak_seen <= budget.max_bytes + 4 * one_table, (peak_seen, budget.max_bytes)


def test_outside_the_snapshots_is_still_refused_with_several():
    source = RegionSource(two_days())
    current = TimeVaryingCurrent(source, "linear")
    with pytest.raises(TimeSelectionError, match="outside the snapshots"):
        current.velocity(22.0, 122.0, 10.0, epoch_seconds("2020-01-17T00:00:00Z"), "spline")


def test_the_budget_evicts_the_least_recently_used_first():
    b = MemoryBudget(100)
    b.put("a", 1, 40)
    b.put("b", 2, 40)
    assert b.get("a") == 1          # a is now the most recent
    b.put("c", 3, 40)               # over budget: b (least recent) goes
    assert b.keys() == ["a", "c"] and b.get("b") is None
    b.put("d", 4, 150)              # bigger than the whole budget: kept alone, counted
    assert b.keys() == ["d"] and b.stats()["over_budget"] == 1
    with pytest.raises(ValueError):
        MemoryBudget(0)
